# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""``mavlink_bridge``: forwards each fresh landing-site pose to the autopilot as LANDING_TARGET.

A thin rclpy layer over :mod:`helipad_pose.core.autopilot` and pymavlink. It subscribes to the
node's ``landing_pad/pose`` (vehicle body frame, FLU), fills LANDING_TARGET the way the chosen
autopilot reads it (``profile``), and keeps the link healthy: HEARTBEAT at 1 Hz as an onboard
controller, the autopilot's heartbeat tracked, reconnection with backoff, optional MAVLink 2
signing and TIMESYNC answers. It never sends a pose older than ``max_age_s`` or stamped in
the future, never repeats a pose to fill a rate, sends at most ``max_rate_hz``, and never sends
a message that carries a non-finite number. It listens to one autopilot: ``target_system``, or
with 0 the first autopilot heard, locked for the node's life (others are counted and ignored).

Two threads: the executor (pose callback, diagnostics timer, parameter callback) and the link
thread (open/reopen, heartbeats, inbound messages). What both touch is listed where it is
defined, with how it is kept safe.

One clock for times that meet: image stamps, pose ages, vehicle-state receipts (what the
autopilot's clock is fitted against) and TIMESYNC answers are all the node's clock (ROS time:
``/clock`` under ``use_sim_time``). Link health (heartbeat timeout, backoff, rate limit) is on
the monotonic clock.
"""

from __future__ import annotations

from collections import deque
import os
import threading
import time
from typing import Any


os.environ.setdefault('MAVLINK20', '1')  # before pymavlink is imported: MAVLink 2 framing

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from rcl_interfaces.msg import SetParametersResult  # noqa: E402
from rclpy.node import Node  # noqa: E402

from .bridge_link import BridgeLink, Link, load_signing_key  # noqa: E402
from .common import (BRIDGE_PROFILE_NAME, declare_parameters, spin_node,  # noqa: E402
                     updated_values)
from .link_health import LinkHealth  # noqa: E402
from .mavlink_link import PeerUdpServer  # noqa: E402
from .stamps import stamp_to_ns  # noqa: E402
from ..core.autopilot import landing_target_fields, VehicleState  # noqa: E402
from ..core.params import BRIDGE_PARAMS, checked_values, marker_from_values  # noqa: E402


#: A pose stamped further than this in the future (image stamp minus our clock, seconds) is
#: refused: it is a clock fault, and sending it would make every fresh pose after it look old.
FUTURE_TOLERANCE_S = 0.05
#: Diagnostics call the link lossy when it lost more than this share of the autopilot's
#: messages over the last 10 s.
LOSSY_RATIO = 0.05
COUNTS = ('sent', 'stale', 'future', 'rate_limited', 'no_vehicle_state', 'rejected',
          'bad_inbound', 'bad_vehicle_state', 'other_autopilots', 'link_errors')


class MavlinkBridge(BridgeLink, Node):
    """The MAVLink bridge node (see the module docstring and the README)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__('mavlink_bridge', **kwargs)
        self._values = self._validate(declare_parameters(self, BRIDGE_PARAMS))
        self.add_on_set_parameters_callback(self._on_set_parameters)

        # Appended by the link thread, queried by the pose callback: VehicleState holds its
        # own lock around every deque (see its docstring).
        self.vehicle = VehicleState()
        self.link = Link()
        # Written by the link thread only (replaced under link.lock on a relock); the executor
        # reads whole references, each once per use.
        self.autopilot: tuple[int, int] | None = None   # (system, component) locked onto
        self.last_heartbeat: float | None = None        # monotonic, of the locked autopilot
        self._requested_streams = False   # the autopilot was asked for its streams
        self._streams_at = 0.0            # ... then (monotonic), and SYSTEM_TIME last heard
        self._stream_heard = 0.0
        # Written by the link thread (records); the executor reads counters and the loss.
        self.health = LinkHealth(silence_s=self._values['heartbeat_timeout_s'])
        # The executor never writes the link thread's state: the parameter callback posts a
        # request here (under the lock) and the link thread applies it before it opens the
        # link or handles the next message (_apply_requests), so no half-done reset can be
        # overwritten or act on the old target_system.
        self._requests_lock = threading.Lock()
        self._requests: set[str] = set()   # 'relock', 'streams'
        # Incremented from both threads (link errors from either, the rest from one or the
        # other): `+=` on a dict item is a read-modify-write, so every increment and the
        # diagnostics snapshot go through _count/_counts under _stats_lock.
        self._stats_lock = threading.Lock()
        self._counts = dict.fromkeys(COUNTS, 0)
        self.last_drop = ''
        # Executor only: the pose callback and the diagnostics timer are in the node's default
        # mutually exclusive callback group, so they never run at the same time.
        self._last_sent_wall = 0.0
        self._last_sent_ns: int | None = None
        self._latencies: deque[float] = deque(maxlen=200)
        self._sent_times: deque[float] = deque(maxlen=400)
        self._stale_ages: deque[tuple[float, float]] = deque(maxlen=400)   # (wall, age s)

        self.create_subscription(PoseStamped, 'landing_pad/pose', self._on_pose, 10)
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', 10)
        self.create_timer(1.0, self._publish_diagnostics)
        self._running = True
        self._thread = threading.Thread(target=self._run_link, name='mavlink_link', daemon=True)
        self._thread.start()

    # Counters -------------------------------------------------------------------------------

    def _count(self, key: str) -> None:
        with self._stats_lock:
            self._counts[key] += 1

    @property
    def counts(self) -> dict[str, int]:
        """Return a snapshot of the counters (sent, dropped by reason, refused inbound, errors)."""
        with self._stats_lock:
            return dict(self._counts)

    # Parameters -----------------------------------------------------------------------------

    @staticmethod
    def _validate(values: dict) -> dict:
        """Return the values checked against the table and each other; raises ValueError."""
        v = checked_values(BRIDGE_PARAMS, values)
        marker_from_values(v)   # the same H the node is configured with: consistent sizes
        if not str(v['connection']).strip():
            raise ValueError('connection must not be empty')
        load_signing_key(v['signing.key'], v['signing.key_file'])
        return v

    def _on_set_parameters(self, params: list) -> SetParametersResult:
        values = updated_values(BRIDGE_PARAMS, self._values, params)
        if values is None:
            return SetParametersResult(successful=True)   # e.g. use_sim_time: not ours
        try:
            values = self._validate(values)
        except ValueError as err:
            return SetParametersResult(successful=False, reason=str(err))
        old, self._values = self._values, values   # in force before the link thread relocks
        self.health.silence_s = values['heartbeat_timeout_s']   # one float, read per message
        relink = any(values[k] != old[k] for k in (
            'connection', 'baud', 'source_system', 'source_component', 'signing.key',
            'signing.key_file', 'signing.link_id', 'target_system'))
        streams = ('profile', 'request_vehicle_state_hz', 'request_link_stream_hz')
        if any(values[k] != old[k] for k in streams):
            self._post('streams')
        if values['target_system'] != old['target_system']:
            self._post('relock')
        if relink:
            self._close_link('parameters changed')
        return SetParametersResult(successful=True)

    def _post(self, request: str) -> None:
        """Ask the link thread to apply ``request`` ('relock' or 'streams'), executor side."""
        with self._requests_lock:
            self._requests.add(request)

    # Poses (executor) -----------------------------------------------------------------------

    def _drop(self, key: str, reason: str) -> None:
        self._count(key)
        self.last_drop = reason
        self.get_logger().debug(reason)

    def _on_pose(self, msg: PoseStamped) -> None:
        v = self._values
        # Integer nanoseconds from the header to time_usec: float seconds since 1970 would
        # keep only ~0.2 µs and round differently from the stamp's own microseconds.
        stamp_ns = stamp_to_ns(msg.header.stamp)
        age_s = (self.get_clock().now().nanoseconds - stamp_ns) * 1e-9
        if age_s > v['max_age_s']:
            self._drop('stale', f'pose {age_s * 1e3:.0f} ms old (max_age_s {v["max_age_s"]})')
            self._stale_ages.append((time.monotonic(), age_s))
            return
        if age_s < -FUTURE_TOLERANCE_S:
            # Refused, and not remembered: one bad stamp must not block the fresh poses.
            self._drop('future', f'pose stamped {-age_s:.3f} s in the future (clock fault?)')
            return
        if self._last_sent_ns is not None and stamp_ns <= self._last_sent_ns:
            self._drop('stale', 'pose not newer than the last one sent')
            return
        wall = time.monotonic()
        if wall - self._last_sent_wall < 1.0 / v['max_rate_hz']:
            self._drop('rate_limited', f'rate limit {v["max_rate_hz"]} Hz')
            return
        p, o = msg.pose.position, msg.pose.orientation
        state = self.vehicle
        try:
            vehicle = None
            if v['profile'] == 'px4_local_ned':
                vehicle = state.at(stamp_ns * 1e-9)
                if vehicle is None:
                    self._drop('no_vehicle_state',
                               'no vehicle position/attitude at the image time')
                    return
            fields = landing_target_fields(
                v['profile'], [p.x, p.y, p.z], [o.x, o.y, o.z, o.w], stamp_ns // 1000,
                (v['marker.width'], v['marker.height']), v['target_num'], vehicle)
        except ValueError as err:
            self._drop('rejected', f'pose not sendable: {err}')
            return
        with self.link.lock:
            conn = self.link.conn
            if conn is None or (isinstance(conn, PeerUdpServer) and conn.peer is None):
                self._drop('rejected', 'MAVLink link is down (or no autopilot heard on udpin)')
                return
            if vehicle is not None and state is not self.vehicle:
                self._drop('no_vehicle_state', 'relocked onto another autopilot meanwhile')
                return
            try:
                conn.mav.landing_target_send(**fields)
            except Exception as err:  # noqa: BLE001 - the link thread reconnects
                self._count('link_errors')
                self.last_drop = f'send failed: {err}'
                return
        self._last_sent_wall = wall
        self._last_sent_ns = stamp_ns
        self._count('sent')
        self._sent_times.append(wall)
        self._latencies.append((self.get_clock().now().nanoseconds - stamp_ns) * 1e-6)

    # Diagnostics (executor) -----------------------------------------------------------------

    def _link_status(self, now: float, autopilot: tuple[int, int] | None,
                     last_heartbeat: float | None) -> tuple[bytes, str]:
        """Return the link's level and message, from down to healthy.

        A heartbeat that does not come while the autopilot's other messages do is a lossy
        link, not a silent one; silence after loss is named as such, and only a link that
        lost nothing and went silent on udpout: hints at PX4's lock onto one address.
        """
        conn = self.link.conn
        if conn is None:
            return DiagnosticStatus.ERROR, f'link down: {self.link.last_error}'
        loss = self.health.loss_ratio(now)
        lossy = f'{loss:.0%} of its messages lost on the link (last 10 s)'
        timeout = self._values['heartbeat_timeout_s']
        if self.link_up() and autopilot is not None:
            if loss > LOSSY_RATIO:
                return DiagnosticStatus.WARN, f'linked to system {autopilot[0]}; {lossy}'
            return DiagnosticStatus.OK, f'linked to system {autopilot[0]}'
        heard = self.health.last_heard
        if autopilot is not None and heard is not None and now - heard < timeout and \
                heard >= self.link.opened_at:
            age = now - (last_heartbeat or self.link.opened_at)
            return DiagnosticStatus.WARN, (f'no autopilot heartbeat for {age:.1f} s but its '
                                           f'other messages arrive: {lossy}')
        silent = now - max(self.link.opened_at, heard or 0.0, last_heartbeat or 0.0)
        if silent < timeout:
            return DiagnosticStatus.WARN, 'link open, waiting for the autopilot heartbeat'
        if isinstance(conn, PeerUdpServer) and conn.peer is None:
            return DiagnosticStatus.ERROR, (f'listening, nothing heard from an autopilot for '
                                            f'{silent:.0f} s')
        if loss > LOSSY_RATIO:
            return DiagnosticStatus.ERROR, (f'nothing heard from the autopilot for '
                                            f'{silent:.0f} s, after {lossy}')
        hint = (' (PX4 answers only the first address it heard on a UDP link: a restarted '
                'bridge on udpout: has a new port; use udpin:)'
                if str(self._values['connection']).startswith('udpout:') else '')
        return DiagnosticStatus.ERROR, (f'sending but nothing heard from the autopilot for '
                                        f'{silent:.0f} s{hint}')

    def _pose_status(self, now: float) -> str | None:
        """Say so when every pose of the last 5 s was refused as too old (none sent)."""
        ages = [a for t, a in self._stale_ages if now - t < 5.0]
        if len(ages) < 5 or any(now - t < 5.0 for t in self._sent_times):
            return None
        return (f'every pose of the last 5 s refused as too old: {min(ages):.2f}-'
                f'{max(ages):.2f} s (max_age_s {self._values["max_age_s"]}): a camera clock '
                "offset or a late pipeline? (the node's image stamp lag tells)")

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        st = DiagnosticStatus()
        st.name = f'{self.get_name()}: MAVLink link'
        st.hardware_id = str(self._values['connection'])
        # The link thread may relock meanwhile: one read of each of its references.
        autopilot, last_heartbeat = self.autopilot, self.last_heartbeat
        st.level, st.message = self._link_status(now, autopilot, last_heartbeat)
        poses = self._pose_status(now)
        if poses is not None and st.level == DiagnosticStatus.OK:
            st.level, st.message = DiagnosticStatus.WARN, poses
        hb_age = (now - last_heartbeat) if last_heartbeat else float('inf')
        rate = sum(1 for t in self._sent_times if now - t < 5.0) / 5.0
        lat = sorted(self._latencies)
        median = lat[len(lat) // 2] if lat else float('nan')
        counts = self.counts
        conn = self.link.conn
        signing = getattr(getattr(conn, 'mav', None), 'signing', None)
        refused = signing.reject_count if signing is not None and signing.secret_key else 0
        peer = conn.peer if isinstance(conn, PeerUdpServer) else None
        st.values = [KeyValue(key=k, value=str(val)) for k, val in (
            ('profile', self._values['profile']),
            ('autopilot', 'none yet' if autopilot is None else
             f'system {autopilot[0]} component {autopilot[1]}'
             + (f' at {peer[0]}:{peer[1]}' if peer else '')),
            ('autopilot heartbeat age (s)', f'{hb_age:.2f}'),
            ('autopilot messages lost (last 10 s)', self._loss_text(now)),
            ('autopilot messages out of order', self.health.reordered),
            ('autopilot reboots', self.health.reboots),
            ('sent', counts['sent']), ('send rate (Hz)', f'{rate:.2f}'),
            ('dropped stale', counts['stale']),
            ('dropped future stamp', counts['future']),
            ('dropped rate limit', counts['rate_limited']),
            ('dropped no vehicle state', counts['no_vehicle_state']),
            ('rejected', counts['rejected']),
            ('bad inbound messages', counts['bad_inbound']),
            ('vehicle-state samples refused', counts['bad_vehicle_state']),
            ('other autopilots ignored', counts['other_autopilots']),
            ('signatures refused', refused),
            ('link errors', counts['link_errors']),
            ('reconnects', self.link.reconnects),
            ('last drop', self.last_drop),
            ('pipeline latency median (ms), image to send: set PLND_LAG', f'{median:.1f}'),
        )]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self.diag_pub.publish(arr)

    def _loss_text(self, now: float) -> str:
        got, lost = self.health.loss(now)
        return f'{lost} of {got + lost} ({lost / (got + lost):.0%})' if got + lost else '-'

    def destroy_node(self) -> None:
        self._running = False
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._close_link('shutting down')
        super().destroy_node()


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run helipad_pose mavlink_bridge``."""
    spin_node(MavlinkBridge, 'mavlink_bridge', args, BRIDGE_PROFILE_NAME)


if __name__ == '__main__':
    main()
