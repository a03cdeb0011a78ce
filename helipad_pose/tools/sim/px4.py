# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The PX4 SITL (SIH) driver: take-off by ``commander``, ``auto:precland``, ground truth from SIH.

PX4 runs in a scratch folder (:class:`~.px4_sitl.Px4Sitl`); the flight clock is the wall clock
(SIH runs at its rate and leaves its ground truth's own time at 0, so each true state is
stamped with its arrival, :class:`~.px4_truth.TruthLink`). The companion link is PX4's onboard
link, whose remote port the flight's relay holds in the bridge's place. Before the descent the
driver waits for the node's detections and for PX4's ``landing_target_pose`` (precision landing
without a target starts a search); during it, it samples ``landing_target_pose`` and PX4's own
position estimate, so the report can say what PX4 was told against where the pad was in PX4's
frame, and where PX4 came down against its own target.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .autopilot import Autopilot, Check, wait_until
from .px4_sitl import free_instance, instance_ports, LTEST_PARAMS, Px4Error, Px4Sitl
from .px4_truth import TruthLink, TruthSample
from .relay import LandingTargetTap
from .report import FlightResult, TrackPoint
from .world import VehiclePose, World


PX4_PROFILES = ('px4_local_ned', 'px4_angles')


class Px4(Autopilot):
    """PX4 SITL with SIH, flown with its client commands.

    Args:
        px4_dir: the install (:func:`~.px4_sitl.find_px4`).
        profile: the bridge's profile; ``px4_angles`` starts the landing target estimator
            with :data:`~.px4_sitl.LTEST_PARAMS`.
        params: PX4 parameters at start-up, name -> value.
        instance: PX4 instance (None: the lowest with free ports).
        acquire_timeout: how long to wait for detections before the descent, wall seconds.
        progress: told each step in a few words.
    """

    name = 'PX4 SITL (SIH)'
    poll_s = 0.2

    def __init__(self, px4_dir: Path | None, profile: str = 'px4_local_ned',
                 params: dict | None = None, instance: int | None = None,
                 acquire_timeout: float = 60.0,
                 progress: Callable[[str], None] = lambda s: None) -> None:
        if profile not in PX4_PROFILES:
            raise Px4Error(f'profile {profile!r} is not a PX4 profile '
                           f'({" or ".join(PX4_PROFILES)})')
        self.px4_dir = px4_dir
        self.angles = profile == 'px4_angles'
        # The estimator's defaults first: a flight's own (LTEST_MODE 0 for a moving pad) win.
        self.params = {**(LTEST_PARAMS if self.angles else {}), **(params or {})}
        self.instance = free_instance() if instance is None else instance
        self.acquire_timeout = acquire_timeout
        self.progress = progress
        self.sim: Px4Sitl | None = None
        self.link: TruthLink | None = None
        self.samples: list[tuple] = []   # (t, true N, E, D, target x_abs, y_abs, PX4 N, E, D)
        self._log_at = 0
        self._last: tuple[TruthSample | None, VehiclePose | None] = (None, None)

    @classmethod
    def running(cls, sim: Px4Sitl, link: TruthLink, profile: str = 'px4_local_ned') -> 'Px4':
        """Drive a PX4 that is already up (its truth link open), for the descent alone."""
        driver = cls(None, profile, instance=sim.instance)
        driver.sim, driver.link = sim, link
        return driver

    def _check(self, check: Check) -> Check:
        def both() -> None:
            check()
            if self.sim.proc is not None and self.sim.proc.poll() is not None:
                raise Px4Error(f'PX4 exited ({self.sim.proc.returncode})\n{self.sim.log_tail()}')
        return both

    # Start and links ------------------------------------------------------------------------

    def open_relay(self) -> LandingTargetTap:
        """Hold the onboard link's remote port, where PX4 sends (the bridge's, without us)."""
        return LandingTargetTap(autopilot_port=instance_ports(self.instance)['onboard_remote'])

    def start(self, out: Path, procs: Any, relay: LandingTargetTap | None) -> None:
        self.sim = Px4Sitl(self.px4_dir, out / 'px4', instance=self.instance, params=self.params)
        self.sim.start()
        self.progress(f'PX4 instance {self.instance} ready in {self.sim.workdir}')
        self.link = TruthLink(self.sim.ports['sih_remote'])
        self.link.wait()
        self.link.request_estimate(20.0)
        if self.angles:
            self.sim.command('landing_target_estimator', 'start')

    def truth(self) -> VehiclePose | None:
        """Return the newest true state, the same object until SIH sends the next."""
        s = self.link.latest() if self.link is not None else None
        if s is None or s is self._last[0]:
            return self._last[1]
        # Stamped in whole microseconds, as LANDING_TARGET carries it (time_usec).
        pose = VehiclePose(s.receipt_s, s.position_ned, s.ned_R_frd,
                           int(round(s.receipt_s * 1e6)) * 1000)
        self._last = (s, pose)
        return pose

    # The flight -------------------------------------------------------------------------------

    def take_off(self, altitude: float, check: Check) -> None:
        self.sim.arm_and_take_off(altitude, timeout=120.0)
        self.progress(f'at {-self.link.latest().position_ned[2]:.1f} m')

    def prepare_descent(self, camera: Any | None, check: Check) -> None:
        """Wait for the node's detections and PX4's landing_target_pose."""
        if camera is None:
            return
        check = self._check(check)
        n0 = len(camera.detections())
        wait_until(lambda: len(camera.detections()) > n0 + 5, 'detections of the pad before '
                   'precision landing', self.acquire_timeout, check, poll_s=self.poll_s)
        wait_until(lambda: self.sim.listen('landing_target_pose'), 'landing_target_pose',
                   10.0, check, poll_s=self.poll_s)

    def land(self, check: Check) -> None:
        self._log_at = len(self.sim.log_text())
        self.sim.command('commander', 'mode', 'auto:precland')

    def landed(self) -> bool:
        """PX4's land detector says landed, and the vehicle is at rest (true speed)."""
        s = self.link.latest()
        return self.sim.landed() and float(np.linalg.norm(s.velocity_ned)) < 0.1

    def while_descending(self, camera: Any | None) -> None:
        """Sample the target PX4 holds and its own position, with the truth."""
        s = self.link.latest()
        lt = self.sim.listen('landing_target_pose') or {}
        est = self.link.estimates[-1][2] if self.link.estimates else np.full(3, math.nan)
        self.samples.append((s.receipt_s, *s.position_ned, lt.get('x_abs', math.nan),
                             lt.get('y_abs', math.nan), *est))

    # The record -------------------------------------------------------------------------------

    def track(self) -> list[TrackPoint]:
        return [TrackPoint(s.receipt_s, float(s.position_ned[0]), float(s.position_ned[1]),
                           float(-s.position_ned[2])) for s in self.link.history()]

    def setup(self) -> str:
        return ', '.join(f'{k} {v:g}' for k, v in self.params.items())

    def finish(self, result: FlightResult, world: World, land_t0: float) -> None:
        """PX4's warnings since the descent, and its target against the pad in its frame.

        In PX4's local frame the pad sits where the truth puts it plus PX4's own position
        error: the target PX4 was given against that is the node's and the bridge's share;
        where PX4 came down against its own target, its estimator's and controller's.
        """
        warnings = [ln.strip() for ln in self.sim.log_text()[self._log_at:].splitlines()
                    if 'WARN' in ln or 'ERROR' in ln]
        result.extras = {'warnings': warnings, 'px4_log': str(self.sim.log_path)}
        rows = np.array(self.samples, dtype=float).reshape(-1, 9)
        if len(rows):
            pads = np.array([world.pad_at(t).position_ned[:2] for t in rows[:, 0]])
            offset = rows[:, 6:8] - rows[:, 1:3]
            target_error = np.linalg.norm(rows[:, 4:6] - (pads + offset), axis=1)
            result.extras.update({
                'target_error_m': {'median': round(float(np.nanmedian(target_error)), 3),
                                   'last': round(float(target_error[-1]), 3)},
                'own_target_miss_m': round(float(np.linalg.norm(rows[-1, 6:8]
                                                                - rows[-1, 4:6])), 3),
                'estimate_minus_truth_at_touchdown': offset[-1].round(3).tolist(),
                'samples': rows.round(4).tolist()})
            result.notes = [
                f'target given to PX4 against the pad in its frame: median '
                f'{result.extras["target_error_m"]["median"]} m; PX4 came down '
                f'{result.extras["own_target_miss_m"]} m from its own target; its position '
                'minus the truth at touchdown '
                f'{result.extras["estimate_minus_truth_at_touchdown"]}']
        result.notes.append(f'PX4 warnings since precland: {warnings or "none"}')

    def disconnect(self) -> None:
        if self.link is not None:
            self.link.close()

    def close(self) -> None:
        if self.sim is not None:
            self.sim.stop()
