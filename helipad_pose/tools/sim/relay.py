# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The companion link of a flight, carried through a transparent UDP relay that times targets.

The autopilot's companion port and the bridge never talk directly: every datagram passes
:class:`LandingTargetTap`, which records each LANDING_TARGET with its arrival time on the flight
clock (the whole camera-to-autopilot delay is measured there) and asks :attr:`passes` whether
to forward it (everything, by default; a lossy or stalled link is a ``passes`` of its own).
"""

from __future__ import annotations

import select
import socket
import threading
import time
from typing import Any, Callable


#: Directions a datagram can travel through the relay.
TO_BRIDGE, TO_AUTOPILOT = 'to_bridge', 'to_autopilot'


class LandingTargetTap:
    """A transparent UDP relay between an autopilot's companion port and the bridge.

    The autopilot sends to ``autopilot_port`` (ArduCopter SITL: ``--serial1
    udpclient:127.0.0.1:PORT`` on any free port; PX4: its onboard link's remote port, which
    the relay then holds in the bridge's place); the relay forwards to the bridge's
    ``udpin:127.0.0.1:bridge_port`` and the bridge's answers back to the address the autopilot
    sent from. Each LANDING_TARGET from the bridge is recorded with its arrival time on
    ``clock`` (nanoseconds; the flight clock once the flight sets it) before it is passed on.

    Args:
        autopilot_port: the UDP port on 127.0.0.1 the autopilot sends to (0: any free one).

    Attributes:
        passes: ``passes(direction, datagram) -> bool`` (:data:`TO_BRIDGE` or
            :data:`TO_AUTOPILOT`): False drops the datagram. Called on the relay's thread.
    """

    def __init__(self, autopilot_port: int = 0) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self.sitl_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sitl_sock.bind(('127.0.0.1', autopilot_port))
        self.sitl_port = self.sitl_sock.getsockname()[1]
        self.bridge_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.bridge_sock.bind(('127.0.0.1', 0))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(('127.0.0.1', 0))
            self.bridge_port = s.getsockname()[1]
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self.targets: list[tuple[int, Any]] = []   # (arrival ns on clock, LANDING_TARGET)
        self.clock: Callable[[], int] = time.time_ns
        self.passes: Callable[[str, bytes], bool] = lambda direction, data: True
        self._sitl_addr = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name='landing_target_tap', daemon=True)
        self._thread.start()

    @property
    def bridge_connection(self) -> str:
        """Return the bridge's connection string (``udpin:`` on the relay's bridge side)."""
        return f'udpin:127.0.0.1:{self.bridge_port}'

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.sitl_sock, self.bridge_sock], [], [], 0.1)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self.sitl_sock:
                    self._sitl_addr = addr
                    self._from_autopilot(data)
                else:
                    self._from_bridge(data)

    def _from_autopilot(self, data: bytes) -> None:
        if not self.passes(TO_BRIDGE, data):
            return
        try:
            self.bridge_sock.sendto(data, ('127.0.0.1', self.bridge_port))
        except OSError:
            pass  # the bridge is not listening yet

    def _from_bridge(self, data: bytes) -> None:
        now = self.clock()
        if not self.passes(TO_AUTOPILOT, data):
            return   # dropped: it never reaches the autopilot, so it is not timed either
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a bad datagram is passed on unparsed
            msgs = []
        for m in msgs:
            if m.get_type() == 'LANDING_TARGET':
                self.targets.append((now, m))
        if self._sitl_addr is not None:
            self.sitl_sock.sendto(data, self._sitl_addr)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sitl_sock.close()
        self.bridge_sock.close()
