"""``mavlink_bridge``: forwards each fresh landing-site pose to the autopilot as LANDING_TARGET.

A thin rclpy layer over :mod:`helipad_pose.mavlink_target` and pymavlink. It subscribes to the
node's ``landing_pad/pose`` (vehicle body frame, FLU), fills LANDING_TARGET the way the chosen
autopilot reads it (``profile``), and keeps the link healthy: HEARTBEAT at 1 Hz as an onboard
controller, the autopilot's heartbeat tracked, reconnection with backoff, optional MAVLink 2
signing and TIMESYNC answers. It never sends a pose older than ``max_age_s``, never repeats a
pose to fill a rate, and sends at most ``max_rate_hz``.
"""

from __future__ import annotations

import hashlib
import math
import os
import threading
import time
from collections import deque
from pathlib import Path
from typing import Any

os.environ.setdefault('MAVLINK20', '1')  # before pymavlink is imported: MAVLink 2 framing

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from pymavlink import mavutil  # noqa: E402
from rcl_interfaces.msg import SetParametersResult  # noqa: E402
from rclpy.node import Node  # noqa: E402

from ..core.mavlink_target import VehicleState, landing_target_fields  # noqa: E402
from ..core.params import BRIDGE_PARAMS, checked_values, marker_from_values  # noqa: E402
from .common import declare_parameters, spin_node, stamp_to_seconds  # noqa: E402

MSG_ID_ATTITUDE_QUATERNION = 31
MSG_ID_LOCAL_POSITION_NED = 32


def load_signing_key(key: str, key_file: str) -> bytes | None:
    """The 32-byte signing secret from a parameter or a file, or None when neither is set.

    Raises:
        ValueError: for an unreadable file or an empty secret in it.
    """
    text: str | bytes = key
    if key_file:
        try:
            raw = Path(key_file).read_bytes()
        except OSError as err:
            raise ValueError(f'cannot read signing key file {key_file}: {err.strerror}') from err
        if len(raw) == 32:
            return raw
        text = raw.decode('utf-8', errors='replace').strip()
        if not text:
            raise ValueError(f'signing key file {key_file} is empty')
    if not text:
        return None
    text = str(text).strip()
    try:
        if len(text) == 64:
            return bytes.fromhex(text)
    except ValueError:
        pass
    return hashlib.sha256(text.encode()).digest()


class _Link:
    """One pymavlink connection, opened and reopened with backoff by the owner's thread."""

    def __init__(self) -> None:
        self.conn = None
        self.lock = threading.Lock()
        self.backoff = 0.5
        self.next_try = 0.0
        self.reconnects = 0
        self.last_error = ''


class MavlinkBridge(Node):
    """The MAVLink bridge node (see the module docstring and the README)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('mavlink_bridge', **kwargs)
        self._values = self._validate(declare_parameters(self, BRIDGE_PARAMS))
        self.add_on_set_parameters_callback(self._on_set_parameters)

        self.vehicle = VehicleState()
        self.link = _Link()
        self.autopilot: tuple[int, int] | None = None   # (system, component) heard
        self.last_heartbeat: float | None = None
        self.counts = {k: 0 for k in ('sent', 'stale', 'rate_limited', 'no_vehicle_state',
                                      'rejected', 'bad_inbound', 'link_errors')}
        self.last_drop = ''
        self._last_sent_wall = 0.0
        self._last_sent_stamp: float | None = None
        self._latencies: deque[float] = deque(maxlen=200)
        self._sent_times: deque[float] = deque(maxlen=400)
        self._requested_streams = False

        self.create_subscription(PoseStamped, 'landing_pad/pose', self._on_pose, 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(1.0, self._publish_diagnostics)
        self._running = True
        self._thread = threading.Thread(target=self._run_link, name='mavlink_link', daemon=True)
        self._thread.start()

    # Parameters -----------------------------------------------------------------------------

    @staticmethod
    def _validate(values: dict) -> dict:
        """The values checked against the table and each other; raises ValueError."""
        v = checked_values(BRIDGE_PARAMS, values)
        marker_from_values(v)   # the same H the node is configured with: consistent sizes
        if not str(v['connection']).strip():
            raise ValueError('connection must not be empty')
        load_signing_key(v['signing.key'], v['signing.key_file'])
        return v

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        ours = [p for p in params if p.name in BRIDGE_PARAMS]
        if not ours:
            return SetParametersResult(successful=True)
        values = dict(self._values)
        for p in ours:
            values[p.name] = p.value
        try:
            values = self._validate(values)
        except ValueError as err:
            return SetParametersResult(successful=False, reason=str(err))
        relink = any(values[k] != self._values[k] for k in (
            'connection', 'baud', 'source_system', 'source_component', 'signing.key',
            'signing.key_file', 'signing.link_id'))
        self._values = values
        if relink:
            self._close_link('parameters changed')
        return SetParametersResult(successful=True)

    # Link -----------------------------------------------------------------------------------

    def _open_link(self) -> None:
        v = self._values
        conn = mavutil.mavlink_connection(
            v['connection'], baud=v['baud'], source_system=v['source_system'],
            source_component=v['source_component'], dialect='common', autoreconnect=False)
        key = load_signing_key(v['signing.key'], v['signing.key_file'])
        if key is not None:
            conn.setup_signing(key, sign_outgoing=True,
                               allow_unsigned_callback=lambda mav, msg_id: False,
                               link_id=v['signing.link_id'])
        with self.link.lock:
            self.link.conn = conn
        self._requested_streams = False
        self.get_logger().info(f'MAVLink link open on {v["connection"]}'
                               + (' (signed)' if key is not None else ''))

    def _close_link(self, reason: str) -> None:
        with self.link.lock:
            conn, self.link.conn = self.link.conn, None
        if conn is not None:
            try:
                conn.close()
            except Exception:  # noqa: BLE001 - closing a broken link may fail any way
                pass
            self.get_logger().warning(f'MAVLink link closed: {reason}')

    def _link_failed(self, err: Exception) -> None:
        self.counts['link_errors'] += 1
        self.link.last_error = f'{type(err).__name__}: {err}'
        self._close_link(self.link.last_error)
        self.link.next_try = time.monotonic() + self.link.backoff
        self.link.backoff = min(self.link.backoff * 2, 10.0)

    def _run_link(self) -> None:
        next_heartbeat = 0.0
        while self._running:
            now = time.monotonic()
            if self.link.conn is None:
                if now < self.link.next_try:
                    time.sleep(0.05)
                    continue
                try:
                    self._open_link()
                    self.link.backoff = 0.5
                    self.link.reconnects += 1
                except Exception as err:  # noqa: BLE001 - no route, port in use, no device
                    self.counts['link_errors'] += 1
                    self.link.last_error = f'{type(err).__name__}: {err}'
                    self.get_logger().error(
                        f'cannot open MAVLink link {self._values["connection"]}: '
                        f'{self.link.last_error}; retrying in {self.link.backoff:.1f} s',
                        throttle_duration_sec=5.0)
                    self.link.next_try = now + self.link.backoff
                    self.link.backoff = min(self.link.backoff * 2, 10.0)
                    continue
            try:
                if now >= next_heartbeat:
                    self._send_heartbeat()
                    next_heartbeat = now + 1.0
                got = self._receive_some()
            except Exception as err:  # noqa: BLE001 - unplugged serial, socket errors
                self._link_failed(err)
                continue
            if not got:
                time.sleep(0.002)

    def _send_heartbeat(self) -> None:
        with self.link.lock:
            conn = self.link.conn
            if conn is None:
                return
            conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER,
                                    mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0,
                                    mavutil.mavlink.MAV_STATE_ACTIVE)

    def _receive_some(self) -> bool:
        got = False
        for _ in range(50):
            with self.link.lock:
                conn = self.link.conn
                if conn is None:
                    return got
                msg = conn.recv_msg()
            if msg is None:
                return got
            got = True
            self._handle_inbound(msg)
        return got

    def _handle_inbound(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == 'BAD_DATA':
            self.counts['bad_inbound'] += 1
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        want = self._values['target_system']
        if kind == 'HEARTBEAT':
            if msg.type in (mavutil.mavlink.MAV_TYPE_GCS,
                            mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER) or \
                    msg.autopilot == mavutil.mavlink.MAV_AUTOPILOT_INVALID:
                return  # not an autopilot
            if want and src[0] != want:
                return
            if self.autopilot is None or self.autopilot[0] != src[0]:
                self.get_logger().info(f'autopilot heard: system {src[0]} component {src[1]}')
            self.autopilot = src
            self.last_heartbeat = time.monotonic()
            self._request_streams()
            return
        if self.autopilot is None or src[0] != self.autopilot[0]:
            return
        receipt = time.time()
        try:
            if kind == 'LOCAL_POSITION_NED':
                self.vehicle.add_local_position(msg.time_boot_ms, msg.x, msg.y, msg.z, receipt)
            elif kind == 'ATTITUDE_QUATERNION':
                self.vehicle.add_attitude_quaternion(msg.time_boot_ms,
                                                     [msg.q1, msg.q2, msg.q3, msg.q4], receipt)
            elif kind == 'ATTITUDE':
                self.vehicle.add_attitude(msg.time_boot_ms, msg.roll, msg.pitch, msg.yaw,
                                          receipt)
            elif kind == 'TIMESYNC' and self._values['timesync'] and msg.tc1 == 0:
                with self.link.lock:
                    if self.link.conn is not None:
                        self.link.conn.mav.timesync_send(time.time_ns(), msg.ts1)
        except (ValueError, TypeError, AttributeError):
            self.counts['bad_inbound'] += 1

    def _request_streams(self) -> None:
        if self._requested_streams or self._values['profile'] != 'px4_local_ned':
            return
        interval_us = 1e6 / self._values['request_vehicle_state_hz']
        with self.link.lock:
            conn = self.link.conn
            if conn is None:
                return
            for msg_id in (MSG_ID_LOCAL_POSITION_NED, MSG_ID_ATTITUDE_QUATERNION):
                conn.mav.command_long_send(
                    self.autopilot[0], self.autopilot[1],
                    mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us,
                    0, 0, 0, 0, 0)
        self._requested_streams = True

    def link_up(self) -> bool:
        """True while the link is open and the autopilot's heartbeat is fresh."""
        return (self.link.conn is not None and self.last_heartbeat is not None
                and time.monotonic() - self.last_heartbeat < self._values['heartbeat_timeout_s'])

    # Poses ----------------------------------------------------------------------------------

    def _drop(self, key: str, reason: str) -> None:
        self.counts[key] += 1
        self.last_drop = reason
        self.get_logger().debug(reason)

    def _on_pose(self, msg: PoseStamped) -> None:
        v = self._values
        stamp = stamp_to_seconds(msg.header.stamp)
        now = self.get_clock().now().nanoseconds * 1e-9
        age = now - stamp
        if age > v['max_age_s']:
            self._drop('stale', f'pose {age * 1e3:.0f} ms old (max_age_s {v["max_age_s"]})')
            return
        if age < -0.5:
            self._drop('stale', f'pose stamped {-age:.2f} s in the future (clock mismatch?)')
            return
        if self._last_sent_stamp is not None and stamp <= self._last_sent_stamp:
            self._drop('stale', 'pose not newer than the last one sent')
            return
        wall = time.monotonic()
        if wall - self._last_sent_wall < 1.0 / v['max_rate_hz']:
            self._drop('rate_limited', f'rate limit {v["max_rate_hz"]} Hz')
            return
        p, o = msg.pose.position, msg.pose.orientation
        vehicle = None
        if v['profile'] == 'px4_local_ned':
            vehicle = self.vehicle.at(stamp)
            if vehicle is None:
                self._drop('no_vehicle_state', 'no vehicle position/attitude at the image time')
                return
        try:
            fields = landing_target_fields(
                v['profile'], [p.x, p.y, p.z], [o.x, o.y, o.z, o.w], int(round(stamp * 1e6)),
                (v['marker.width'], v['marker.height']), v['target_num'], vehicle)
        except ValueError as err:
            self._drop('rejected', f'pose not sendable: {err}')
            return
        with self.link.lock:
            conn = self.link.conn
            if conn is None:
                self._drop('rejected', 'MAVLink link is down')
                return
            try:
                conn.mav.landing_target_send(**fields)
            except Exception as err:  # noqa: BLE001 - the link thread reconnects
                self.counts['link_errors'] += 1
                self.last_drop = f'send failed: {err}'
                return
        self._last_sent_wall = wall
        self._last_sent_stamp = stamp
        self.counts['sent'] += 1
        self._sent_times.append(wall)
        self._latencies.append((self.get_clock().now().nanoseconds * 1e-9 - stamp) * 1e3)

    # Diagnostics ----------------------------------------------------------------------------

    def _publish_diagnostics(self) -> None:
        st = DiagnosticStatus()
        st.name = f'{self.get_name()}: MAVLink link'
        st.hardware_id = str(self._values['connection'])
        hb_age = (time.monotonic() - self.last_heartbeat) if self.last_heartbeat else math.inf
        if self.link.conn is None:
            st.level, st.message = DiagnosticStatus.ERROR, f'link down: {self.link.last_error}'
        elif not self.link_up():
            st.level, st.message = DiagnosticStatus.WARN, 'no autopilot heartbeat'
        else:
            st.level, st.message = DiagnosticStatus.OK, f'linked to system {self.autopilot[0]}'
        now = time.monotonic()
        rate = sum(1 for t in self._sent_times if now - t < 5.0) / 5.0
        lat = sorted(self._latencies)
        median = lat[len(lat) // 2] if lat else math.nan
        st.values = [KeyValue(key=k, value=str(val)) for k, val in (
            ('profile', self._values['profile']),
            ('autopilot heartbeat age (s)', f'{hb_age:.2f}'),
            ('sent', self.counts['sent']), ('send rate (Hz)', f'{rate:.2f}'),
            ('dropped stale', self.counts['stale']),
            ('dropped rate limit', self.counts['rate_limited']),
            ('dropped no vehicle state', self.counts['no_vehicle_state']),
            ('rejected', self.counts['rejected']),
            ('bad inbound messages', self.counts['bad_inbound']),
            ('link errors', self.counts['link_errors']),
            ('reconnects', self.link.reconnects),
            ('last drop', self.last_drop),
            ('pipeline latency median (ms), image to send: set PLND_LAG', f'{median:.1f}'),
        )]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.diag_pub.publish(arr)

    def destroy_node(self) -> None:
        self._running = False
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._close_link('shutting down')
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run helipad_pose mavlink_bridge``."""
    spin_node(MavlinkBridge, 'mavlink_bridge', args)


if __name__ == '__main__':
    main()
