# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The bridge's link thread: the MAVLink connection and what comes in on it.

Opens the link and reopens it with backoff, sends the 1 Hz HEARTBEAT of an onboard controller,
locks onto one autopilot, feeds its LOCAL_POSITION_NED and attitude into the vehicle state,
asks for them (``px4_local_ned``) and for SYSTEM_TIME (``request_link_stream_hz``), answers
TIMESYNC, and follows the link's health (:mod:`.link_health`): messages lost on the way, and
an autopilot that rebooted (its vehicle state then starts again). :class:`BridgeLink` is the
half of :class:`~helipad_pose.ros.bridge.MavlinkBridge` that runs on that thread; the node's
half (poses, parameters, diagnostics) runs on the executor. What both touch is listed where
the node defines it, with how it is kept safe.
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
import threading
import time
from typing import Any


os.environ.setdefault('MAVLINK20', '1')  # before pymavlink is imported: MAVLink 2 framing

from pymavlink import mavutil  # noqa: E402

from .mavlink_link import (open_connection, PeerUdpServer, raw_header,  # noqa: E402
                           verify_signature_first)
from ..core.autopilot import VehicleState  # noqa: E402


MSG_ID_SYSTEM_TIME = 2
MSG_ID_ATTITUDE_QUATERNION = 31
MSG_ID_LOCAL_POSITION_NED = 32
#: MAVLink's component id of an autopilot (MAV_COMP_ID_AUTOPILOT1).
AUTOPILOT_COMPONENT = 1
#: The streams are asked for again at most this often (s): an autopilot that ignores the
#: request is not flooded with it.
STREAM_RETRY_S = 5.0


def load_signing_key(key: str, key_file: str) -> bytes | None:
    """Return the 32-byte signing secret from a parameter or a file, or None when neither is set.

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


class Link:
    """One pymavlink connection, opened and reopened with backoff by the link thread.

    ``conn`` is replaced only under ``lock``, and every use of the connection (send, receive)
    holds ``lock``: pymavlink's objects are not thread-safe, the pose callback sends while the
    link thread receives. Reading ``conn is None`` without the lock is a single reference read.
    """

    def __init__(self) -> None:
        self.conn: Any = None
        self.lock = threading.Lock()
        self.backoff = 0.5
        self.next_try = 0.0
        self.opened_at = 0.0
        self.reconnects = 0
        self.last_error = ''


class BridgeLink:
    """The link-thread half of the MAVLink bridge node (a mixin of ``MavlinkBridge``).

    Uses the node's ``_values`` (its parameters), ``link`` (:class:`Link`), ``vehicle``,
    ``autopilot``, ``last_heartbeat``, ``_requested_streams``, ``_requests`` /
    ``_requests_lock``, ``_running``, ``_count`` and its logger and clock.
    """

    def _apply_requests(self) -> None:
        """Apply the executor's posted requests (link thread, before opening or a message)."""
        with self._requests_lock:
            requests, self._requests = self._requests, set()
        if 'relock' in requests:
            # Lock onto the new target_system, with none of the old vehicle's state. Under
            # link.lock: a pose composed with the old state is then not sent (_on_pose).
            with self.link.lock:
                self.autopilot = self.last_heartbeat = None
                self.vehicle = VehicleState()
            self.health.reset()
        if requests:
            self._requested_streams = False

    def _open_link(self) -> None:
        self._apply_requests()
        v = self._values
        conn = open_connection(v['connection'], v['baud'], v['source_system'],
                               v['source_component'])
        key = load_signing_key(v['signing.key'], v['signing.key_file'])
        if key is not None:
            conn.setup_signing(key, sign_outgoing=True,
                               allow_unsigned_callback=lambda mav, msg_id: False,
                               link_id=v['signing.link_id'])
            verify_signature_first(conn)
        with self.link.lock:
            self.link.conn = conn
            self.link.opened_at = time.monotonic()
            self.link.reconnects += 1
            self.link.backoff = 0.5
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

    def _link_failed(self, err: Exception, opening: bool = False) -> None:
        self._count('link_errors')
        self.link.last_error = f'{type(err).__name__}: {err}'
        if opening:
            self.get_logger().error(
                f'cannot open MAVLink link {self._values["connection"]}: '
                f'{self.link.last_error}; retrying in {self.link.backoff:.1f} s',
                throttle_duration_sec=5.0)
        else:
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
                    next_heartbeat = 0.0
                except Exception as err:  # noqa: BLE001 - no route, port in use, no device
                    self._link_failed(err, opening=True)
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
            if getattr(conn, 'portdead', False):
                # pymavlink's serial write swallows the error of a vanished device.
                raise OSError(f'serial device {self._values["connection"]} is gone')

    def _receive_some(self) -> bool:
        got = False
        for _ in range(50):
            with self.link.lock:
                conn = self.link.conn
                if conn is None:
                    return got
                msg = conn.recv_msg()
                source = conn.last_source if isinstance(conn, PeerUdpServer) else None
            if msg is None:
                return got
            got = True
            self._handle_inbound(msg, conn, source)
        return got

    def _handle_inbound(self, msg: Any, conn: Any, source: tuple[str, int] | None) -> None:
        """Handle one inbound message (link thread); ``source`` is its UDP address on udpin."""
        self._apply_requests()
        kind = msg.get_type()
        if kind == 'BAD_DATA':
            self._count('bad_inbound')
            return
        if kind.startswith('UNKNOWN_'):
            # Not in the common dialect (ArduPilot's AHRS2, SIMSTATE...), but numbered by the
            # same sender: left out, its sequence numbers would look like loss.
            header = raw_header(msg)
            if header is not None and header[1:] == self.autopilot and (
                    source is None or source == conn.peer):
                self.health.heard(header[0], None, time.monotonic())
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if kind == 'HEARTBEAT':
            if msg.type in (mavutil.mavlink.MAV_TYPE_GCS,
                            mavutil.mavlink.MAV_TYPE_ONBOARD_CONTROLLER) or \
                    msg.autopilot == mavutil.mavlink.MAV_AUTOPILOT_INVALID:
                return  # not an autopilot
            if self._accept_autopilot(src, conn, source):
                self._heartbeat()       # first: after a silence it resynchronises the sequence
                self._heard(msg)
            return
        if self.autopilot is None and src[1] == AUTOPILOT_COMPONENT:
            # The stream asked for goes on after the bridge restarts: an autopilot's message
            # locks (and on udpin gives its address) without waiting for its next heartbeat.
            if self._accept_autopilot(src, conn, source):
                self._request_streams()
        if src != self.autopilot or (source is not None and source != conn.peer):
            return      # not from the autopilot we listen to
        self._heard(msg)
        receipt_ns = self.get_clock().now().nanoseconds   # the clock of the image stamps
        if receipt_ns <= 0:
            return      # use_sim_time before the first /clock: no time to align anything to
        receipt = receipt_ns * 1e-9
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
                # PX4 maps time_usec (the image stamp) to its own time through the offset it
                # measures from these answers: they must be on the stamps' clock, ours.
                with self.link.lock:
                    if self.link.conn is not None:
                        self.link.conn.mav.timesync_send(receipt_ns, msg.ts1)
        except ValueError as err:   # a NaN position, a zero quaternion: refused, counted
            self._count('bad_vehicle_state')
            self.get_logger().warning(f'vehicle state refused: {err}',
                                      throttle_duration_sec=5.0)

    def _accept_autopilot(self, src: tuple[int, int], conn: Any,
                          source: tuple[str, int] | None) -> bool:
        """Tell whether an autopilot heartbeat is the one we listen to; locks onto the first one.

        With ``target_system`` 0 the first autopilot heard is locked onto for the node's life
        (or until ``target_system`` changes): with two systems on the link, following the last
        heartbeat would compose poses with the wrong vehicle's state. On udpin the autopilot's
        address becomes the link's only peer; another address takes over only once the
        current one has been silent for ``heartbeat_timeout_s`` (the autopilot restarted).
        """
        want = self._values['target_system']
        if self.autopilot is None and (not want or src[0] == want):
            self.autopilot = src
            how = 'target_system' if want else 'target_system 0: the first autopilot heard'
            self.get_logger().info(f'locked onto autopilot system {src[0]} component {src[1]} '
                                   f'({how}); others are ignored')
        if src != self.autopilot:
            self._count('other_autopilots')
            listening = (f'system {want}' if self.autopilot is None else
                         f'system {self.autopilot[0]} component {self.autopilot[1]}')
            self.get_logger().warning(
                f'ignoring autopilot system {src[0]} component {src[1]}: listening to '
                f'{listening}', throttle_duration_sec=10.0)
            return False
        if isinstance(conn, PeerUdpServer) and source != conn.peer:
            silent = (self.last_heartbeat is None or time.monotonic() - self.last_heartbeat
                      > self._values['heartbeat_timeout_s'])
            if conn.peer is not None and not silent:
                self._count('other_autopilots')
                return False
            conn.peer = source
            self.get_logger().info(f'answering the autopilot at {source[0]}:{source[1]}')
        return True

    def _heard(self, msg: Any) -> None:
        """Record a message of the autopilot locked onto (its sequence number, boot time)."""
        now = time.monotonic()
        if msg.get_type() == 'SYSTEM_TIME':
            self._stream_heard = now
        if self.health.heard(msg.get_seq(), getattr(msg, 'time_boot_ms', None), now):
            self._rebooted()

    def _heartbeat(self) -> None:
        """Take a heartbeat of the autopilot locked onto; ask again for streams that are gone.

        After a silence, or when the SYSTEM_TIME asked for stopped coming while heartbeats
        come: an autopilot that rebooted (quicker than the heartbeat timeout, too) has
        forgotten the streams, and the new ones' boot time then tells the reboot.
        """
        now = time.monotonic()
        if self.last_heartbeat is not None and \
                now - self.last_heartbeat > self._values['heartbeat_timeout_s']:
            self.get_logger().info(f'autopilot heard again after {now - self.last_heartbeat:.1f}'
                                   ' s of silence; its streams are asked for again')
            self._requested_streams = False
            self.health.resync()
        elif self._requested_streams and self._stream_stopped(now):
            if self._stream_heard:
                self.get_logger().info('the SYSTEM_TIME asked for no longer comes (the '
                                       'autopilot rebooted?); its streams are asked for again')
                self.health.resync()
            else:
                # Never came: an autopilot (or a router) that does not send it, no reboot.
                self.get_logger().info('the SYSTEM_TIME asked for does not come; asked again '
                                       f'every {STREAM_RETRY_S:g} s', once=True)
            self._requested_streams = False
        self.last_heartbeat = now
        self._request_streams()

    def _stream_stopped(self, now: float) -> bool:
        """Tell whether SYSTEM_TIME, asked for, has not come for several of its periods."""
        hz = self._values['request_link_stream_hz']
        if hz <= 0 or now - self._streams_at < STREAM_RETRY_S:
            return False
        return now - max(self._stream_heard, self._streams_at) > max(1.5, 5.0 / hz)

    def _rebooted(self) -> None:
        """Start the vehicle state again and ask for the streams: the boot clock went back."""
        with self.link.lock:     # a pose composed with the old state is not sent (_on_pose)
            self.vehicle = VehicleState()
        self._requested_streams = False
        self.get_logger().warning(
            f'autopilot system {self.autopilot[0]} rebooted (its boot clock went back): the '
            'vehicle state starts again, nothing is composed with the old clock')
        self._request_streams()

    def _request_streams(self) -> None:
        """Ask the autopilot for SYSTEM_TIME (and, px4_local_ned, the vehicle state), once."""
        v = self._values
        if self._requested_streams:
            return
        streams = []
        if v['request_link_stream_hz'] > 0:
            streams.append((MSG_ID_SYSTEM_TIME, 1e6 / v['request_link_stream_hz']))
        if v['profile'] == 'px4_local_ned':
            interval_us = 1e6 / v['request_vehicle_state_hz']
            streams += [(MSG_ID_LOCAL_POSITION_NED, interval_us),
                        (MSG_ID_ATTITUDE_QUATERNION, interval_us)]
        with self.link.lock:
            conn = self.link.conn
            if conn is None:
                return
            for msg_id, interval_us in streams:
                conn.mav.command_long_send(
                    self.autopilot[0], self.autopilot[1],
                    mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us,
                    0, 0, 0, 0, 0)
        self._requested_streams = True
        self._streams_at = time.monotonic()

    def link_up(self) -> bool:
        """Tell whether the link is open and the autopilot's heartbeat on it is fresh.

        A heartbeat heard before the link was reopened does not count.
        """
        last = self.last_heartbeat
        return (self.link.conn is not None and last is not None
                and last >= self.link.opened_at
                and time.monotonic() - last < self._values['heartbeat_timeout_s'])
