# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The companion link of a flight, carried through a transparent UDP relay that times targets.

The autopilot's companion port and the bridge never talk directly: every datagram passes
:class:`LandingTargetTap`, which records each LANDING_TARGET with its arrival time on the flight
clock (the whole camera-to-autopilot delay is measured there), asks :attr:`passes` whether to
forward it and :attr:`delay` how late (everything at once, by default; a lossy, late or
stalled link is a ``passes`` and a ``delay`` of its own).
"""

from __future__ import annotations

import heapq
import itertools
import select
import socket
import threading
import time
from typing import Any, Callable

from ..processes import free_udp_port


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
        delay: ``delay(direction, datagram) -> seconds`` of the flight clock a passed datagram
            is held before it is forwarded (datagrams held for different times overtake each
            other, as on a real link). A LANDING_TARGET is timed when it is forwarded.
        dropped_targets: the LANDING_TARGETs ``passes`` dropped, (time ns, message).
    """

    def __init__(self, autopilot_port: int = 0) -> None:
        from pymavlink.dialects.v20 import common as mavlink2

        self.sitl_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sitl_sock.bind(('127.0.0.1', autopilot_port))
        self.sitl_port = self.sitl_sock.getsockname()[1]
        self.bridge_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.bridge_sock.bind(('127.0.0.1', 0))
        self.bridge_port = free_udp_port()        # the bridge binds it (udpin)
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = True
        self.targets: list[tuple[int, Any]] = []   # (arrival ns on clock, LANDING_TARGET)
        self.dropped_targets: list[tuple[int, Any]] = []
        self.clock: Callable[[], int] = time.time_ns
        self.passes: Callable[[str, bytes], bool] = lambda direction, data: True
        self.delay: Callable[[str, bytes], float] = lambda direction, data: 0.0
        self._held: list[tuple[int, int, str, bytes]] = []   # (due ns, order, direction, data)
        self._order = itertools.count()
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
            # Held datagrams are due on the flight clock: poll often while any are held.
            wait = 0.001 if self._held else 0.1
            ready, _, _ = select.select([self.sitl_sock, self.bridge_sock], [], [], wait)
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65535)
                except OSError:
                    continue
                if sock is self.sitl_sock:
                    self._sitl_addr = addr
                    self._receive(TO_BRIDGE, data)
                else:
                    self._receive(TO_AUTOPILOT, data)
            now = self.clock()
            while self._held and self._held[0][0] <= now:
                _, _, direction, data = heapq.heappop(self._held)
                self._forward(direction, data, now)

    def _receive(self, direction: str, data: bytes) -> None:
        now = self.clock()
        if not self.passes(direction, data):
            if direction == TO_AUTOPILOT:   # never reaches the autopilot: not timed either
                self.dropped_targets += [(now, m) for m in self._targets_in(data)]
            return
        delay_s = float(self.delay(direction, data))
        if delay_s > 0:
            heapq.heappush(self._held, (now + int(delay_s * 1e9), next(self._order),
                                        direction, data))
        else:
            self._forward(direction, data, now)

    def _targets_in(self, data: bytes) -> list[Any]:
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a bad datagram is passed on unparsed
            msgs = []
        return [m for m in msgs if m.get_type() == 'LANDING_TARGET']

    def _forward(self, direction: str, data: bytes, now: int) -> None:
        if direction == TO_BRIDGE:
            try:
                self.bridge_sock.sendto(data, ('127.0.0.1', self.bridge_port))
            except OSError:
                pass  # the bridge is not listening yet
            return
        self.targets += [(now, m) for m in self._targets_in(data)]
        if self._sitl_addr is not None:
            try:
                self.sitl_sock.sendto(data, self._sitl_addr)
            except OSError:
                pass  # the autopilot restarted: its next datagram gives its new address

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sitl_sock.close()
        self.bridge_sock.close()
