# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Faulty cameras for the flights: frame sources that wrap the rendered view.

Each is a :class:`~.camera.FrameSource` (``source(pose) -> Frame | None`` with a ``camera``)
around a :class:`~.camera.RenderedView`, built by the plan's ``frame_source`` when the camera
starts; what they do is on the flight clock, from triggers the flight arms at the LAND switch
(:meth:`arm`):

- :class:`DropsAndFreezes`: a driver that loses frames at random and, at chosen heights,
  freezes: it sends its last picture again under new stamps for a while;
- :class:`OffsetClock`: a driver stamping with a clock of its own, behind or ahead;
- :class:`SecondPad`: another pad in the world, drawn where it lies;
- :class:`ResolutionSwitch`: the driver changes resolution (and its camera_info) at a height.
"""

from __future__ import annotations

from dataclasses import replace
import math
import threading
from typing import Any

import numpy as np

from .camera import Frame, RenderedView, wide_camera
from .events import HeightTrigger
from .faults import (Fault, last_values, level_messages, max_value, target_errors,
                     targets_between, touchdown_to)
from .report import FlightResult
from .world import camera_view, Pad, VehiclePose
from ..second_pad import with_second_pad
from ...core.camera import Camera


#: A freeze that starts at the LAND switch (the vehicle pitching toward the pad).
AT_LAND = math.inf


class _Wrapper:
    """A frame source around a rendered view, with triggers armed at the LAND switch."""

    def __init__(self, view: RenderedView) -> None:
        self.view = view
        self.triggers: list[HeightTrigger] = []
        self.armed_at: float | None = None

    @property
    def camera(self) -> Camera:
        return self.view.camera

    def arm(self, time_s: float) -> None:
        """Start the fault's clock: the LAND switch at ``time_s`` (flight clock)."""
        self.armed_at = time_s
        for trigger in self.triggers:
            trigger.arm(time_s)


class DropsAndFreezes(_Wrapper):
    """Frames lost at random from the LAND switch on, and freezes at heights.

    Args:
        view: the rendered world.
        drop_ratio: the share of frames lost (never published), from the LAND switch on.
        freezes: (height m, duration s) of each freeze: from the first frame at or below the
            height on the descent (:data:`AT_LAND`: at the switch), the last picture sent is
            sent again, with new stamps, for the duration (flight clock).
        seed: of the losses.
    """

    def __init__(self, view: RenderedView, drop_ratio: float = 0.5,
                 freezes: tuple[tuple[float, float], ...] = ((8.0, 1.0),), seed: int = 0):
        super().__init__(view)
        if not 0.0 <= drop_ratio < 1.0:
            raise ValueError('drop_ratio must be within [0, 1)')
        self.drop_ratio = drop_ratio
        self.durations = [float(d) for _, d in freezes]
        self.triggers = [HeightTrigger(h) for h, _ in freezes]
        self.windows: list[tuple[float, float]] = []   # (start, end) of each freeze begun
        self._rng = np.random.default_rng(seed)
        self._last: tuple[Frame, int] | None = None     # the last picture sent, its stamp
        self._lock = threading.Lock()

    def _frozen(self, pose: VehiclePose) -> bool:
        for trigger, duration in zip(self.triggers, self.durations):
            if trigger.check(pose):
                self.windows.append((pose.time_s, pose.time_s + duration))
        return any(a <= pose.time_s < b for a, b in self.windows)

    def __call__(self, pose: VehiclePose) -> Frame | None:
        with self._lock:
            if self._frozen(pose) and self._last is not None:
                frame, taken = self._last
                return replace(frame, taken_ns=taken)       # the very same bytes again
            if self.armed_at is not None and self._rng.random() < self.drop_ratio:
                return None
        frame = self.view(pose)
        with self._lock:
            self._last = (frame, pose.stamp_ns)
        return frame


class OffsetClock(_Wrapper):
    """A driver whose stamps are ``offset_s`` off the true instant (negative: behind)."""

    def __init__(self, view: RenderedView, offset_s: float) -> None:
        super().__init__(view)
        self.offset_ns = int(round(offset_s * 1e9))

    def __call__(self, pose: VehiclePose) -> Frame:
        return replace(self.view(pose), stamp_offset_ns=self.offset_ns)


class SecondPad(_Wrapper):
    """Another pad of the same look, where ``pad`` lies (static), in every picture."""

    def __init__(self, view: RenderedView, pad: Pad) -> None:
        super().__init__(view)
        self.pad = pad

    def __call__(self, pose: VehiclePose) -> Frame:
        frame = self.view(pose)
        R, t = camera_view(pose, self.pad, self.view.extrinsics)
        image = with_second_pad(frame.image, self.camera, R, t, self.view.world.scene,
                                self.view.imaging, seed=self.view.seed + 1)
        return frame if image is frame.image else replace(frame, image=image)


class ResolutionSwitch(_Wrapper):
    """The driver starts at ``before`` (w, h) and switches to the view's size at a height.

    Both at the view's horizontal field of view; each picture carries its calibration.
    """

    def __init__(self, view: RenderedView, height: float, before: tuple[int, int] = (1280, 720),
                 hfov_deg: float = 100.0) -> None:
        super().__init__(view)
        self.first = RenderedView(view.world, wide_camera(*before, hfov_deg), view.extrinsics,
                                  view.imaging, view.hidden, view.seed,
                                  noise_sigma=view.noise_sigma)
        self.triggers = [HeightTrigger(height)]
        self.switched_at: float | None = None

    @property
    def camera(self) -> Camera:
        return self.first.camera if self.switched_at is None else self.view.camera

    def __call__(self, pose: VehiclePose) -> Frame:
        if self.switched_at is None and self.triggers[0].check(pose):
            self.switched_at = pose.time_s
        view = self.first if self.switched_at is None else self.view
        return replace(view(pose), camera=view.camera)


# The faults built on them (see :mod:`.faults` for the options and the record) ----------------

class CameraFreeze(Fault):
    """Frames lost at random from the LAND switch on; the driver freezes at heights."""

    def install(self, plan: Any) -> None:
        o = self.options
        freezes = tuple((AT_LAND if h == 'land' else float(h), o.freeze_for_s)
                        for h in o.freeze_at)
        self.source: DropsAndFreezes | None = None

        def make(view: RenderedView) -> DropsAndFreezes:
            self.source = DropsAndFreezes(view, o.drop_ratio, freezes, o.seed)
            return self.source
        plan.frame_source = make
        plan.hooks.on('land', lambda flight, pose: self.source.arm(pose.time_s))
        plan.records.append(self.record)

    def summary(self, flight: Any, result: FlightResult, land_t0: float) -> dict:
        for a, b in self.source.windows:
            self.note(a, f'camera frozen for {b - a:.1f} s')
        frames = flight.camera.frames()
        repeats = [f for f in frames if f.repeated]
        detections = flight.camera.detections()
        errors = target_errors(flight, flight.plan.world)
        fresh = [e[0] for f, e in errors if not f.repeated and e[0] is not None]
        return {'frames_published': len(frames),
                'frames_lost_by_the_driver': flight.camera.stats.lost,
                'repeated_frames_published': len(repeats),
                'poses_from_repeated_frames': sum(f.stamp_ns in detections for f in repeats),
                'targets_from_repeated_frames': sum(f.repeated for f, _ in errors),
                'target_error_max_m': round(max(fresh), 3) if fresh else None,
                'node_repeats_counted': max_value(flight, 'node', 'repeated frames',
                                                  self.window),
                'node_warnings': level_messages(flight, 'node', self.window)}


class ClockOffset(Fault):
    """The camera stamps off the true instant; the node is given its stamp_offset_s."""

    def install(self, plan: Any) -> None:
        o = self.options
        plan.frame_source = lambda view: OffsetClock(view, o.clock_offset_s)
        plan.node_params['stamp_offset_s'] = o.stamp_offset_s
        plan.records.append(self.record)

    def summary(self, flight: Any, result: FlightResult, land_t0: float) -> dict:
        o = self.options
        lags = [float(r.values['image stamp lag, least (s)'])
                for r in flight.ros.reports('node') if r.stamp_ns * 1e-9 >= land_t0
                and 'image stamp lag, least (s)' in r.values]
        lags = [v for v in lags if math.isfinite(v)]
        return {'camera_stamps_off_s': o.clock_offset_s,
                'node_stamp_offset_s': o.stamp_offset_s,
                'node_least_lag_median_s': round(float(np.median(lags)), 3) if lags else None,
                'node_warnings': level_messages(flight, 'node', self.window),
                'targets_sent': result.targets_sent,
                'bridge_dropped_stale': last_values(flight, 'bridge', ('dropped stale',))
                .get('dropped stale'),
                'target_true_age_max_ms': result.latency_ms.get('true_age_max'),
                'bridge_warnings': level_messages(flight, 'bridge', self.window)}


class SecondPadFault(Fault):
    """Another pad in the world: which one each target pointed at, and where it landed."""

    def install(self, plan: Any) -> None:
        n, e, yaw = self.options.second_pad
        self.pad = Pad(n, e, 0.0, math.radians(yaw))
        plan.frame_source = lambda view: SecondPad(view, self.pad)
        plan.records.append(self.record)

    def summary(self, flight: Any, result: FlightResult, land_t0: float) -> dict:
        errors = target_errors(flight, flight.plan.world, [flight.plan.world.pad, self.pad])
        which = [(f.time_s, 'first' if a <= b else 'second') for f, (a, b) in errors
                 if a is not None]
        changes = [t for (t, w), (_, v) in zip(which[1:], which) if w != v]
        return {'second_pad_ne_yaw': list(self.options.second_pad),
                'targets_at_the_first_pad': sum(w == 'first' for _, w in which),
                'targets_at_the_second_pad': sum(w == 'second' for _, w in which),
                'switches': len(changes),
                'switches_during_land': sum(t >= land_t0 for t in changes),
                'touchdown_to_the_first_m': result.touchdown.get('error_m'),
                'touchdown_to_the_second_m': touchdown_to(result, self.pad.north,
                                                          self.pad.east),
                'node_other_pads_ignored': max_value(flight, 'node', 'other pads ignored',
                                                     self.window)}


class CalibrationSwitch(Fault):
    """The driver switches from 1280x720 to 640x480 (with its camera_info) at a height."""

    def install(self, plan: Any) -> None:
        self.source: ResolutionSwitch | None = None

        def make(view: RenderedView) -> ResolutionSwitch:
            self.source = ResolutionSwitch(view, self.options.at)
            return self.source
        plan.frame_source = make
        plan.hooks.on('land', lambda flight, pose: self.source.arm(pose.time_s))
        plan.records.append(self.record)

    def summary(self, flight: Any, result: FlightResult, land_t0: float) -> dict:
        t = self.source.switched_at
        if t is None:
            return {'switched': False}
        self.note(t, f'camera switched to {self.source.view.camera.width}x'
                     f'{self.source.view.camera.height}')
        frames = flight.camera.frames()
        detections = flight.camera.detections()
        seen = [f.time_s for f in frames if f.time_s >= t and f.stamp_ns in detections]
        after = [a * 1e-9 for a, m in targets_between(flight, t)
                 if m.time_usec * 1000 >= int(t * 1e9)]
        before = [f for f in frames if f.time_s < t and f.time_s >= land_t0]
        return {'frames_before': len(before),
                'poses_before': sum(f.stamp_ns in detections for f in before),
                'first_pose_after_switch_s': round(seen[0] - t, 3) if seen else None,
                'first_target_after_switch_s': round(after[0] - t, 3) if after else None,
                'poses_after': len(seen),
                'node_warnings': level_messages(flight, 'node', self.window)}


KINDS = {'camera-freeze': CameraFreeze, 'clock-offset': ClockOffset,
         'second-pad': SecondPadFault, 'calibration-switch': CalibrationSwitch}
