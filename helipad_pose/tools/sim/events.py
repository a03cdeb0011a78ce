# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""What happens at chosen moments of a flight: triggers on the descent, and the actions on them.

A :class:`HeightTrigger` fires once, on the first true pose at or below its height after the
descent started (the flight script arms it at the LAND switch). :class:`Occlusion` (the
``--hide-at`` option) uses one per camera frame to hide the H for a while; :class:`FlightHooks`
runs actions on the flight's own loop, with the running flight in hand (its processes, its
relay, its camera), at a height, at a named event (:data:`EVENTS`) or at an instant of the
flight clock during the descent (an action's follow-up, e.g. a restart a second after a kill).
"""

from __future__ import annotations

import threading
from typing import Any, Callable

from .world import VehiclePose


#: The events of every flight, in order: take-off height reached, the hover before the
#: descent (the camera running), the LAND switch, touchdown.
EVENTS = ('airborne', 'hover', 'land', 'touchdown')


class HeightTrigger:
    """Fires once, on the first pose at or below ``height`` metres after :meth:`arm`.

    Thread-safe: the camera thread and the flight loop may both ask.
    """

    def __init__(self, height: float) -> None:
        self.height = float(height)
        self.fired: VehiclePose | None = None   # the pose it fired on
        self._armed_at: float | None = None
        self._lock = threading.Lock()

    def arm(self, time_s: float) -> None:
        """Watch poses later than ``time_s`` (the flight clock) from now on."""
        with self._lock:
            self._armed_at = time_s

    def check(self, pose: VehiclePose) -> bool:
        """Tell whether this pose fires the trigger (True once, then False)."""
        with self._lock:
            if self.fired is not None or self._armed_at is None:
                return False
            if pose.time_s > self._armed_at and pose.height <= self.height:
                self.fired = pose
                return True
            return False


class Occlusion:
    """The H left out of the camera's frames for ``duration`` s from a height on the descent.

    Called with each frame's pose (a :class:`~.camera.RenderedView`'s ``hidden``); ``window``
    is the (start, end) flight-clock seconds once it began.
    """

    def __init__(self, height: float, duration: float) -> None:
        self.trigger = HeightTrigger(height)
        self.duration = float(duration)

    @property
    def window(self) -> tuple[float, float] | None:
        fired = self.trigger.fired
        return None if fired is None else (fired.time_s, fired.time_s + self.duration)

    def __call__(self, pose: VehiclePose) -> bool:
        self.trigger.check(pose)
        w = self.window
        return w is not None and w[0] <= pose.time_s < w[1]


Action = Callable[[Any, VehiclePose], None]


class FlightHooks:
    """Actions at heights on the descent and at the flight's events.

    Each action is called as ``action(flight, pose)`` on the flight script's thread, with the
    running :class:`~.flight.Flight` and the true pose that triggered it.
    """

    def __init__(self) -> None:
        self._at_height: list[tuple[HeightTrigger, Action]] = []
        self._at_time: list[tuple[float, Action]] = []
        self._on: dict[str, list[Action]] = {e: [] for e in EVENTS}

    def at_height(self, height: float, action: Action) -> HeightTrigger:
        """Run ``action`` once when the descent reaches ``height`` m; its trigger."""
        trigger = HeightTrigger(height)
        self._at_height.append((trigger, action))
        return trigger

    def at_time(self, time_s: float, action: Action) -> None:
        """Run ``action`` once at the first pose of the descent at or after ``time_s``.

        (The flight clock, seconds; an action may schedule its own follow-up.)
        """
        self._at_time.append((float(time_s), action))

    def on(self, event: str, action: Action) -> None:
        """Run ``action`` at ``event`` (one of :data:`EVENTS`)."""
        if event not in self._on:
            raise ValueError(f'event must be one of {", ".join(EVENTS)}, got {event!r}')
        self._on[event].append(action)

    def fire(self, event: str, flight: Any, pose: VehiclePose) -> None:
        """Run the actions of ``event``; at ``land`` the height triggers are armed."""
        if event == 'land':
            for trigger, _ in self._at_height:
                trigger.arm(pose.time_s)
        for action in self._on[event]:
            action(flight, pose)

    def poll(self, flight: Any, pose: VehiclePose | None) -> None:
        """Run the height and time actions this pose reaches (the flight loop calls it)."""
        if pose is None:
            return
        for trigger, action in self._at_height:
            if trigger.check(pose):
                action(flight, pose)
        due = [item for item in self._at_time if pose.time_s >= item[0]]
        self._at_time = [item for item in self._at_time if pose.time_s < item[0]]
        for _, action in due:
            action(flight, pose)
