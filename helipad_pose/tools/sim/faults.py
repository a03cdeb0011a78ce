# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Faults in the closed loop: what goes wrong on a vehicle in the last 20 m, injected in flight.

Each fault (``helipad-pose sim --fault NAME``, :data:`FAULTS`) installs itself into a
:class:`~.flight.FlightPlan` through the flight's seams (hooks at heights and events, the
camera's frame source, the relay, more node parameters) and adds what it did, and what the
node, the bridge and the autopilot did about it, to the flight's record
(``FlightResult.fault``, ``report.json`` and ``summary.txt``):

=====================  ==========================================================================
``kill-bridge``        the bridge SIGKILLed at ``at`` m and started again ``restart_after_s``
                       later (:mod:`.process_faults`)
``kill-node``          the same for the node
``lossy-link``         ``loss`` of the datagrams between bridge and autopilot dropped, each held
                       ``delay_s`` (uniform; late ones overtaken by later ones)
``camera-freeze``      ``drop_ratio`` of the frames lost from the LAND switch on; at each of
                       ``freeze_at`` the driver repeats its last picture for ``freeze_for_s``
``clock-offset``       the camera stamps ``clock_offset_s`` off the truth; the node is given
                       ``stamp_offset_s``
``second-pad``         another pad at ``second_pad`` (north, east m, yaw deg)
``calibration-switch`` the camera starts at 1280x720 and switches to 640x480 at ``at`` m
``starved-cpu``        ``busy_loops`` busy processes from the LAND switch on, the speed-up held
``autopilot-reboot``   SITL killed and started again in the hover before the descent
=====================  ==========================================================================

Times in the record are flight-clock seconds since the LAND switch.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import re
from typing import Any

import numpy as np

from .report import FlightResult
from .world import pad_in_body_frd, World


FAULTS = ('kill-bridge', 'kill-node', 'lossy-link', 'camera-freeze', 'clock-offset',
          'second-pad', 'calibration-switch', 'starved-cpu', 'autopilot-reboot')


@dataclass
class FaultOptions:
    """One fault and its settings (metres, seconds, flight clock; see the module table)."""

    name: str
    at: float = 8.0
    restart_after_s: float = 1.0
    loss: float = 0.2
    delay_s: tuple[float, float] = (0.05, 0.15)
    drop_ratio: float = 0.5
    freeze_at: tuple[float | str, ...] = ('land', 8.0)    # 'land': at the LAND switch
    freeze_for_s: float = 1.0
    clock_offset_s: float = -0.5
    stamp_offset_s: float = 0.0
    second_pad: tuple[float, float, float] = (6.0, -9.0, -20.0)
    busy_loops: int = 2
    seed: int = 0

    def check(self) -> None:
        """Raise ValueError for settings that cannot make the fault."""
        if self.name not in FAULTS:
            raise ValueError(f'fault must be one of {", ".join(FAULTS)}, got {self.name!r}')
        if not 0.5 <= self.at <= 100.0:
            raise ValueError('the fault height must be within 0.5..100 m')
        if not 0.0 <= self.loss < 1.0 or not 0.0 <= self.drop_ratio < 1.0:
            raise ValueError('loss and drop ratio must be within [0, 1)')
        lo, hi = self.delay_s
        if not 0.0 <= lo <= hi <= 5.0:
            raise ValueError('the link delay must be 0 <= low <= high <= 5 s')
        if self.restart_after_s < 0 or self.freeze_for_s <= 0 or self.busy_loops < 1:
            raise ValueError('restart delay >= 0, freeze > 0 s and at least one busy loop')
        if abs(self.clock_offset_s) > 10 or abs(self.stamp_offset_s) > 10:
            raise ValueError('clock offsets must be within 10 s')
        if any(h != 'land' and not (isinstance(h, (int, float)) and h > 0)
               for h in self.freeze_at):
            raise ValueError("freeze heights must be 'land' or heights > 0 m")

    def make(self) -> 'Fault':
        """Return the fault these options describe."""
        self.check()
        from . import camera_faults, process_faults
        kinds = {**process_faults.KINDS, **camera_faults.KINDS}
        return kinds[self.name](self)


class Fault:
    """A fault: installs itself into a plan, then adds its record (``FlightResult.fault``).

    Subclasses implement :meth:`install` and :meth:`summary`; :meth:`note` keeps the
    fault's own events (flight clock) for the record.

    Attributes:
        max_speedup: the fastest the simulator may run during the flight (None: as asked).
            A process that restarts takes wall time: faster than real time, the flight clock
            would count it longer than a vehicle would.
    """

    max_speedup: float | None = None

    def __init__(self, options: FaultOptions) -> None:
        self.options = options
        self.events: list[tuple[float, str]] = []
        self.window = (-math.inf, math.inf)

    def install(self, plan: Any) -> None:
        """Install the fault into the plan (hooks, frame source, relay, node parameters)."""
        raise NotImplementedError

    def summary(self, flight: Any, result: FlightResult, land_t0: float) -> dict:
        """Return what the fault did and what came of it (JSON-serialisable)."""
        raise NotImplementedError

    def note(self, time_s: float, what: str) -> None:
        self.events.append((float(time_s), what))

    def record(self, flight: Any, result: FlightResult, land_t0: float) -> None:
        """Fill ``result.fault`` (the plan's ``records`` call it once everything stopped).

        ``self.window`` is the descent (LAND switch to touchdown, flight clock) the summary's
        diagnostics are read over.
        """
        self.window = (land_t0, land_t0 + result.time_to_land_s)
        summary = self.summary(flight, result, land_t0)
        result.fault = {'name': self.options.name,
                        'events': [[round(t - land_t0, 3), what]
                                   for t, what in sorted(self.events)], **summary}
        result.notes += fault_lines(result.fault)


def fault_lines(fault: dict) -> list[str]:
    """Return the record's fault as summary lines."""
    events = '; '.join(f'{t:.2f} s {what}' for t, what in fault['events'])
    lines = [f'fault {fault["name"]}: {events}']
    lines += [f'  {k}: {v}' for k, v in fault.items() if k not in ('name', 'events')]
    return lines


# What the record reads -----------------------------------------------------------------------

def targets_between(flight: Any, t0: float, t1: float = math.inf) -> list[tuple[int, Any]]:
    """Return the LANDING_TARGETs that reached the autopilot within [t0, t1) (flight clock)."""
    targets = list(flight.relay.targets) if flight.relay is not None else []
    return [(a, m) for a, m in targets if t0 <= a * 1e-9 < t1]


def frames_by_usec(flight: Any) -> dict[int, Any]:
    """Index the camera's frames by the time_usec their targets carry."""
    return {f.output_ns // 1000: f for f in flight.camera.frames()} if flight.camera else {}


def target_errors(flight: Any, world: World, pads: list | None = None) -> list[tuple[Any, list]]:
    """Return (frame, [|target - pad| for each pad]) per LANDING_TARGET, metres.

    The target's body-FRD vector against each pad's true one at the instant its stamp claims
    (``ardupilot_body_frd``; None distances for a profile without positions).
    """
    frames = frames_by_usec(flight)
    pads = pads if pads is not None else [world.pad]
    out = []
    for _, m in targets_between(flight, -math.inf):
        f = frames.get(m.time_usec)
        if f is None:
            continue
        if not m.position_valid:
            out.append((f, [None] * len(pads)))
            continue
        got = np.array([m.x, m.y, m.z])
        out.append((f, [float(np.linalg.norm(got - pad_in_body_frd(f.pose, pad.at(f.time_s))))
                        for pad in pads]))
    return out


def reports(flight: Any, source: str, window: tuple[float, float] = (-math.inf, math.inf)
            ) -> list[Any]:
    """Return the diagnostics of ``source`` ('node', 'bridge') stamped within ``window``.

    (The sender's clock, the flight clock under ``use_sim_time``; seconds.)
    """
    lo, hi = window
    return [r for r in (flight.ros.reports(source) if flight.ros is not None else [])
            if lo <= r.stamp_ns * 1e-9 <= hi]


def level_messages(flight: Any, source: str,
                   window: tuple[float, float] = (-math.inf, math.inf)) -> dict[str, int]:
    """Return how often each kind of WARN/ERROR message of ``source`` came within ``window``.

    Messages that differ only in their numbers are one kind: its first message (the first
    100 characters) counts them all.
    """
    counts: dict[str, int] = {}
    first: dict[str, str] = {}
    for r in reports(flight, source, window):
        if r.level >= 1:
            text = ('ERROR: ' if r.level >= 2 else 'WARN: ') + r.message[:100]
            key = first.setdefault(re.sub(r'\d+(\.\d+)?', '#', text), text)
            counts[key] = counts.get(key, 0) + 1
    return counts


def last_values(flight: Any, source: str, keys: tuple[str, ...],
                window: tuple[float, float] = (-math.inf, math.inf)) -> dict[str, str]:
    """Return the given values of the last diagnostics of ``source`` that had them."""
    for r in reversed(reports(flight, source, window)):
        if all(k in r.values for k in keys):
            return {k: r.values[k] for k in keys}
    return {}


def max_value(flight: Any, source: str, key: str,
              window: tuple[float, float] = (-math.inf, math.inf)) -> float | None:
    """Return the largest finite value of ``key`` over the diagnostics of ``source``."""
    vals = []
    for r in reports(flight, source, window):
        try:
            v = float(r.values.get(key, 'nan'))
        except ValueError:
            continue
        if math.isfinite(v):
            vals.append(v)
    return max(vals) if vals else None


def touchdown_to(result: FlightResult, north: float, east: float) -> float:
    """Return the touchdown's horizontal distance to a point (world NED, m)."""
    t = result.touchdown
    return round(math.hypot(t['north'] - north, t['east'] - east), 3)
