# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""What the flight script asks of an autopilot: the driver interface.

A driver starts its simulator, carries the companion link through the flight's relay, hands
out the vehicle's true pose on the flight clock, flies the phases (take-off, the moment before
the descent, the descent in its precision-landing mode) and adds its own figures to the
record. :mod:`.ardupilot` (ArduCopter SITL) and :mod:`.px4` (PX4 SITL with SIH) are the two.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
import time
from typing import Any, Callable

from .relay import LandingTargetTap
from .report import FlightResult, TrackPoint
from .world import VehiclePose, World
from ...core.errors import HelipadError


Check = Callable[[], None]


class SimError(HelipadError):
    """The simulation could not be run or did not complete (the reason says which step)."""


def wait_until(cond: Callable[[], Any], what: str, timeout_s: float, check: Check,
               every: Callable[[], None] | None = None, every_s: float = 2.0,
               poll_s: float = 0.02) -> Any:
    """Wait (bounded) for ``cond`` to return something true; that value.

    ``check`` runs on every poll (it raises when a process died or the flight's deadline
    passed); ``every`` is re-sent every ``every_s`` seconds (a command the autopilot may have
    missed).

    Raises:
        SimError: not within ``timeout_s`` wall seconds.
    """
    end = time.monotonic() + timeout_s
    next_send = 0.0
    while True:
        value = cond()
        if value:
            return value
        now = time.monotonic()
        if now > end:
            raise SimError(f'timed out after {timeout_s:.0f} s waiting for {what}')
        check()
        if every is not None and now >= next_send:
            every()
            next_send = now + every_s
        time.sleep(poll_s)


class Autopilot(ABC):
    """One simulated autopilot, driven through a flight.

    Attributes:
        name: as the report names it.
        sim_time: the flight clock is the simulator's, not the wall clock: the node and the
            bridge run with ``use_sim_time`` and the flight publishes ``/clock``.
        poll_s: how often the flight loop asks :meth:`landed` (wall seconds).
    """

    name = 'autopilot'
    sim_time = False
    poll_s = 0.02

    def open_relay(self) -> LandingTargetTap:
        """Make the relay that will carry the companion link (before :meth:`start`)."""
        return LandingTargetTap()

    @abstractmethod
    def start(self, out: Path, procs: Any, relay: LandingTargetTap | None) -> None:
        """Start the simulator in ``out`` (its processes in ``procs``), linked to ``relay``."""

    def connect(self, on_clock: Callable[[int], None] | None, check: Check) -> None:
        """Open the control and truth links once the companion side runs; wait for readiness.

        ``on_clock`` receives the simulator clock (ns) for ``/clock`` when :attr:`sim_time`.
        """

    @abstractmethod
    def truth(self) -> VehiclePose | None:
        """Return the newest true state (None before the first)."""

    def now_ns(self) -> int:
        """Return the flight clock now, nanoseconds (the relay times targets on it)."""
        return time.time_ns()

    @abstractmethod
    def take_off(self, altitude: float, check: Check) -> None:
        """Arm and climb to ``altitude`` m above the take-off point; return in the hover."""

    def prepare_descent(self, camera: Any | None, check: Check) -> None:
        """Get ready for the descent with the camera running (None: the baseline)."""

    def follow(self, world: World, seconds: float, check: Check) -> None:
        """Fly along with the moving pad for ``seconds`` of the flight clock before LAND.

        Raises:
            SimError: this autopilot's driver cannot.
        """
        raise SimError(f'{self.name}: following the pad before the descent is not supported')

    @abstractmethod
    def land(self, check: Check) -> None:
        """Switch to the precision-landing mode (the flight's LAND event follows)."""

    @abstractmethod
    def landed(self) -> bool:
        """Tell whether the flight is over: on the ground and at rest, or disarmed."""

    def while_descending(self, camera: Any | None) -> None:
        """Act on every poll of the descent (adapt to the load, sample the autopilot)."""

    @abstractmethod
    def track(self) -> list[TrackPoint]:
        """Return the true track kept so far, oldest first."""

    def messages(self) -> list[tuple[float, float, str]]:
        """Return the autopilot's messages so far: (flight clock s, height m, text)."""
        return []

    def setup(self) -> str:
        """Describe what the driver set up beyond the common flight, one line."""
        return ''

    def finish(self, result: FlightResult, world: World, land_t0: float) -> None:
        """Add the autopilot's own figures (``extras``, ``notes``) once everything stopped."""

    def hold_speedup(self) -> None:
        """Keep the simulator's speed from now on (a driver that follows the load stops)."""

    def reboot(self, procs: Any, check: Check) -> float:
        """Reboot the autopilot in flight; the moment it went down (flight clock, s).

        Raises:
            SimError: this autopilot's driver cannot.
        """
        raise SimError(f'{self.name}: rebooting the autopilot in flight is not supported')

    def disconnect(self) -> None:
        """Close the links (also after a failure), before the flight's ROS side closes."""

    @abstractmethod
    def close(self) -> None:
        """Stop the simulator, after the companions stopped (also after a failure; bounded)."""
