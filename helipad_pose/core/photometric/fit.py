# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Photometric refinement of the H's pose: the blurred H model fitted to the pixels around it.

Model (:mod:`.model`): ``image = offset + gain · (H ⊛ PSF)`` in linear light, encoded through
the camera's tone curve to meet the pixels' grey levels (:mod:`..tone`), optionally times a
linear lighting ramp, over a band of raw
pixels around the projected H edges (:mod:`.pixels`). The PSF is a Gaussian measured per
frame (isotropic, or a full 2x2 covariance that also covers short motion blur) convolved with
the pixel's own area (a box: variance 1/12 px² per axis), and the H may be dilated (all its
sides moved out by the same pixels). Parameters: the 6-D pose (``t <- t + δt``,
``R <- exp(ω) R``), the blur, the dilation, gain, offset (and the ramp).

Fit: Levenberg-Marquardt on analytic Jacobians, robust in two phases. Phase 1, Huber weights, on
a band widened by the start's possible error: the pose alone under a blur of at least 1.5 px
(its wide edges reach a start a few pixels off), then everything, to a twentieth of a pixel;
from the start and, when it is as near (or the caller's lines could not tell the two apart),
from its twin of the planar pose ambiguity, keeping the better. Phase 2, Tukey weights, on
the band read anew around the fitted edges, to convergence: occluders, glints, shadow edges
and worn paint get no weight. Clipped pixels count one way only
(:func:`.uncertainty.residuals`). The uncertainty: :mod:`.uncertainty`.
"""

from __future__ import annotations

from dataclasses import replace
import math

import numpy as np

from .model import eigenvalues_2x2, Evaluation, HModel
from .pixels import Band, band_stride, clipped_share, narrow_band, select_band, Undistorter
from .proportions import measure_proportions
from .results import PhotometricConfig, PhotometricError, PhotometricPose
from .rows import constant_shift_covariance, measure_rows, row_jacobian
from .solver import Solver, State
from .start import check_image, check_start, grid_ideal, grid_jacobian, moved_px, twin
from .uncertainty import (band_noise, INFLATION, initial_photometry, loss_cost, loss_weights,
                          pose_covariance, residuals, robust_scale)
from .variants import better_fit, LIGHTINGS, variants
from ..camera import Camera
from ..errors import DegenerateGeometryError
from ..marker import HMarker
from ..small_solvers import solve
from ..tone import grey_per_light, TONE_CURVES


#: The pixel's own area as a blur: a 1 px box has variance 1/12 px² per axis.
PIXEL_VARIANCE = 1.0 / 12.0

#: Every pixel is read within this many blur widths (plus half a pixel) of an edge: 97 % of
#: a blurred edge's information about its position (∫ φ² over |z| < 1.5); beyond, a quarter.
_CORE_SIGMAS = 1.5

#: The ambiguity's twin is tried when its grid lies within this of the start's (RMS px),
#: until one step from it predicts it _TWIN_HOPELESS worse (Δχ², the step's decrease taken
#: _TWIN_REACH times).
_TWIN_NEAR_PX = 1.0
_TWIN_HOPELESS = 100.0
_TWIN_REACH = 3.0

#: A twin within this Δχ² after phase 1 is compared again on phase 2's band, after at most
#: _TWIN_STEPS steps there.
_TWIN_RECHECK = 64.0
_TWIN_STEPS = 4

#: ``lighting='auto'`` fits a lighting ramp where more than this share of the box around the
#: start's grid is clipped: the light around a glint's saturated core or an overexposed H
#: falls off across it. A glint's 48 px H under constant light came out 5.3° and 2.7 % of the
#: range off, 4 sigmas; with the ramp 4.1° and 1.9 %, within 3 sigmas. Conditions benchmark
#: (found / wrong of 48): glint 37 / 0 (38 / 1 constant), overexposed 17 / 0 (16 / 0), the
#: others unchanged; a ramp everywhere lost 3 of the 39 H's across a building's shadow edge.
RAMP_CLIPPED_SHARE = 0.02

#: Phase 1 reads its band on a lattice that keeps it near this many pixels.
_PHASE1_PIXELS = 600

#: Phase 1 first aligns the pose alone under a blur of at least this (pixels), to a quarter
#: of a pixel or for at most _ALIGN_STEPS steps.
_ALIGN_SIGMA_PX = 1.5
_ALIGN_PX = 0.25
_ALIGN_STEPS = 6

#: Phase 2 takes its band from phase 1's when that reaches this much further than the
#: edges moved (pixels): the corners' motion bounds the sides', within the lens's bending.
_NARROW_MARGIN_PX = 0.25

#: Phase 1 (Huber) stops once a step moves the grid by less than this, pixels.
_COARSE_PX = 0.05


class PhotometricRefiner:
    """Fits the blurred H model to the pixels around a start pose, for one camera.

    Args:
        camera: calibration of the images (raw, with their distortion).
        marker: the H's dimensions (default ICAO).
        config: fit settings.
    """

    def __init__(self, camera: Camera, marker: HMarker | None = None,
                 config: PhotometricConfig | None = None) -> None:
        self.camera = camera
        self.marker = marker or HMarker()
        self.config = config or PhotometricConfig()
        self.model = HModel(self.marker)
        self.undistorter = Undistorter(camera)
        self._focal = (camera.fx, camera.fy)
        self.solver = Solver(self.model, self.marker, self.config, self._focal)
        # 'auto' settings: a refiner of each (:meth:`refine` fits in both tone curves, or
        # picks the lighting).
        self._by_tone = variants(self, 'tone_curve', TONE_CURVES)
        self._by_lighting = {} if self._by_tone else variants(self, 'lighting', LIGHTINGS)

    def refine(self, image: np.ndarray, rotation: np.ndarray, translation: np.ndarray,
               blur_sigma_px: float | None = None, twin_open: bool = False,
               tone_curve: str | None = None) -> PhotometricPose:
        """Return the photometrically refined pose of the H seen in ``image``.

        Args:
            image: (H, W) grey levels of the raw (distorted) image, e.g. ``Estimator.prepare``'s.
            rotation, translation: the start pose (``camera_R_marker``, metres), e.g. the
                line-based detection's; its edges within a few pixels of the true ones.
            blur_sigma_px: a guess of the optical blur σ (default 1 px).
            twin_open: the start could as well be its planar twin (the lines could not tell
                them apart): the twin is fitted too, however far its grid lies from the
                start's.
            tone_curve: with ``tone_curve='auto'``, fit in this curve alone (a track's: the
                camera's curve, told by an earlier fit, does not change).

        Raises:
            ImageFormatError: not a 2-D numeric image of the calibration's size.
            ValueError: a blur guess that is not in [0, ``max_blur_px``].
            PhotometricError: the pixels do not determine the pose (its ``reason`` says why).
        """
        img = check_image(image, self.camera)
        R, t = check_start(rotation, translation)
        if self._by_tone:
            told = self._by_tone.get(tone_curve)
            return (told.refine(img, R, t, blur_sigma_px, twin_open) if told else
                    better_fit(self._by_tone.values(), img, R, t, blur_sigma_px, twin_open))
        if self._by_lighting:
            clipped = clipped_share(img, self.camera.project(self.marker.grid_points @ R.T + t),
                                    self.config.saturation)
            return self._by_lighting['gradient' if clipped > RAMP_CLIPPED_SHARE else 'constant'
                                     ].refine(img, R, t, blur_sigma_px, twin_open)
        cfg = self.config
        guess = 1.0 if blur_sigma_px is None else float(blur_sigma_px)
        if not (math.isfinite(guess) and 0 <= guess <= cfg.max_blur_px):
            raise ValueError(f'blur_sigma_px must be in [0, {cfg.max_blur_px}], got {guess}')
        s0 = math.sqrt(guess ** 2 + PIXEL_VARIANCE)
        start_grid = grid_ideal(self.marker, self.camera, R, t)
        first = self.solver.start(R, t, s0)
        # Phase 1's band: widened by the start's possible error, for at least the blur it
        # aligns under, on a lattice that keeps it near _PHASE1_PIXELS.
        extent, core = self._band_extent(max(s0, _ALIGN_SIGMA_PX))
        extent, core = extent + cfg.start_error_px, core + cfg.start_error_px
        band = self._band(img, first, extent, core, extent, core, _PHASE1_PIXELS)
        # Phase 1 from the start and, when it is as near, from its twin of the planar pose
        # ambiguity, if that could explain the pixels as well.
        runs = [self._phase1(first, band)]
        other = self.solver.start(twin(R, t), t, s0)
        skipped = None
        if twin_open or self._moved(other, start_grid) <= _TWIN_NEAR_PX:
            twin_runs, skipped = self._twin_run(runs[0], band)
            runs += twin_runs
        state, ev, it1, other = self._pick(runs, band)
        other = other or skipped
        self._check_diverged(state, start_grid)
        # Phase 2 on the band around the fitted edges: its pixels, and so the result, do not
        # depend on where the start was.
        band = self.solver.with_ring(self._final_band(img, band, first, state), state)
        ev = self.solver.evaluate(state, band)
        state, ev, it2, converged, last = self.solver.solve(state, band, ev, 'tukey',
                                                            cfg.converged_px)
        # The last step, under the tolerance, is taken without evaluating after it: the
        # residuals and the covariance are those before it.
        final = state if last is None else self.solver.step(state, last) or state
        self._check_diverged(final, start_grid)
        if other is not None and other[2] is not None and other[0] < _TWIN_RECHECK:
            other = self._twin_again(other[2], band, (state, ev, 0, True))
        return self._result(img, state, final, band, ev, it1 + it2, converged, start_grid,
                            other)

    def _phase1(self, st: State, band: Band, max_iterations: int | None = None
                ) -> tuple[State, Evaluation, int, bool]:
        """Run phase 1 from ``st``, Huber-weighted.

        The pose alone first, under a blur of at least _ALIGN_SIGMA_PX (the wider edges reach
        a start a few pixels off), then everything.
        """
        guess = st.blur
        if st.blur[0, 0] < _ALIGN_SIGMA_PX ** 2:
            st = State(st.R, st.t, _ALIGN_SIGMA_PX ** 2 * np.eye(2), st.dilation, st.photo)
        st, ev, it0, _, _ = self.solver.solve(st, band, self._photometry(st, band), 'huber',
                                              _ALIGN_PX, _ALIGN_STEPS, pose_only=True)
        if st.blur is not guess:
            # Aligned under a wider blur: the rest starts from the guessed blur again where
            # that explains the pixels better (a sharp image; far fewer steps to its blur).
            at_guess = State(st.R, st.t, guess, st.dilation, st.photo.copy())
            ev_guess = self._photometry(at_guess, band)
            costs = self._costs([(st, ev, 0, True), (at_guess, ev_guess, 0, True)], band)
            if costs[1] < costs[0]:
                st, ev = at_guess, ev_guess
        st, ev, it, converged, last = self.solver.solve(st, band, ev, 'huber', _COARSE_PX,
                                                        max_iterations)
        return st, ev, it0 + it, converged

    def _twin_run(self, first: tuple, band: Band) -> tuple[list[tuple], tuple | None]:
        """Return phase 1 from the twin of the ``first`` run's pose, if it could do better.

        From the twin of the fitted pose, with its blur and photometry, a step at a time:
        before each, the cost one Gauss-Newton step predicts (:meth:`_twin_prediction`); a
        twin predicted more than _TWIN_HOPELESS above the first run is given up, and (that
        Δχ², its rotation) stand for it. One that converges is returned.
        """
        st0 = first[0]
        tw = State(twin(st0.R, st0.t), st0.t, st0.blur, st0.dilation, st0.photo.copy())
        try:
            ev = self.solver.evaluate(tw, band)
            steps = 0
            for _ in range(self.config.max_iterations):
                predicted = self._twin_prediction(first, tw, ev, band)
                if predicted > _TWIN_HOPELESS:
                    return [], (predicted, tw.R, None)
                tw, ev, it, converged, _ = self.solver.solve(tw, band, ev, 'huber',
                                                             _COARSE_PX, 1)
                steps += it
                if converged:
                    break
        except DegenerateGeometryError:           # PhotometricError too
            return [], None
        return [(tw, ev, steps, converged)], None

    def _twin_again(self, tw: State, band: Band, best: tuple) -> tuple:
        """Return the twin's Δχ² over the ``best`` fit on phase 2's band, and its rotation.

        Phase 1 compares the two on its own band, a lattice of a few hundred pixels; where
        that says they are near, the twin is fitted on phase 2's for a few steps too and
        compared there, as the pose's covariance is.
        """
        try:
            twin_band = replace(band, ring=None)
            run = self.solver.solve(tw, twin_band, self.solver.evaluate(tw, twin_band),
                                    'tukey', self.config.converged_px, _TWIN_STEPS)[:4]
        except DegenerateGeometryError:           # PhotometricError too
            return math.inf, tw.R, None
        costs = self._costs([best, run], band)
        return 2.0 * (costs[1] - costs[0]), run[0].R, None

    def _twin_prediction(self, first: tuple, tw: State, ev: Evaluation, band: Band) -> float:
        """Return the twin's Δχ² over the first run after one Gauss-Newton step (predicted).

        The decrease the step predicts is taken _TWIN_REACH times: far from its minimum a
        step predicts less than the cost falls.
        """
        f, J = self.solver.predict(tw, band, ev)
        r, valid, plain = residuals(band, ev, f)
        r1, valid1, plain1 = residuals(band, first[1],
                                       self.solver.predict(first[0], band, first[1])[0])
        scale = max(robust_scale(r[plain]), robust_scale(r1[plain1]))
        w = loss_weights(r / scale, 'huber') * valid
        A = (J.T * w) @ J
        b = (J.T * w) @ r
        self.solver.add_prior(tw, scale, A, b)
        delta = solve(A, b)
        if delta is None:
            return -math.inf
        fall = 0.5 * float(b @ delta) / scale ** 2
        cost = loss_cost(r / scale, 'huber', valid) + self.solver.prior_cost(tw)
        cost1 = loss_cost(r1 / scale, 'huber', valid1) + self.solver.prior_cost(first[0])
        return 2.0 * (cost - _TWIN_REACH * fall - cost1)

    def _photometry(self, st: State, band: Band) -> Evaluation:
        """Set the state's gain and offset (and ring gain) from the band; return its evaluation."""
        ev = self.solver.evaluate(st, band)
        sol = initial_photometry(ev, band)
        st.photo[:len(sol)] = sol
        return ev

    def _pick(self, runs: list, band: Band
              ) -> tuple[State, Evaluation, int, tuple[float, np.ndarray] | None]:
        """Return the phase-1 run with the lower cost (at a common residual scale).

        And for two runs the other's: twice its cost above the better (about its Δχ² in
        residual scales), its rotation and its state; None for a single run.
        """
        if len(runs) == 1:
            st, ev, it, _ = runs[0]
            return st, ev, it, None
        costs = self._costs(runs, band)
        best = int(np.argmin(costs))
        st, ev, _, _ = runs[best]
        return (st, ev, sum(run[2] for run in runs),
                (2.0 * (max(costs) - min(costs)), runs[1 - best][0].R, runs[1 - best][0]))

    def _costs(self, runs: list, band: Band) -> list[float]:
        """Return the runs' robust costs (with the priors) at their common residual scale."""
        res = [residuals(band, ev, self.solver.predict(st, band, ev)[0])
               for st, ev, _, _ in runs]
        scale = max(robust_scale(r[plain]) for r, _, plain in res)
        return [loss_cost(r / scale, 'huber', valid) + self.solver.prior_cost(st)
                for (r, valid, _), (st, _, _, _) in zip(res, runs)]

    # Checks ---------------------------------------------------------------------------------

    def _check_diverged(self, st: State, start_grid: np.ndarray) -> None:
        """Raise PhotometricError when the fit left the start's neighbourhood or blurred out."""
        cfg = self.config
        moved = self._moved(st, start_grid)
        pts = start_grid[np.all(np.isfinite(start_grid), axis=1)]
        extent = float(np.hypot(*np.ptp(pts, axis=0))) if len(pts) > 1 else 0.0
        limit = max(cfg.max_move_px, cfg.max_move_fraction * extent)
        if not moved <= limit:
            raise PhotometricError('diverged', f'the fit moved the grid {moved:.1f} px from '
                                   f'the start (limit {limit:.1f} px)')
        blur = math.sqrt(max(eigenvalues_2x2(st.blur)[1] - PIXEL_VARIANCE, 0.0))
        if blur > cfg.max_blur_px:
            raise PhotometricError('diverged', f'fitted blur {blur:.1f} px > '
                                   f'{cfg.max_blur_px} px')

    # Pixels ---------------------------------------------------------------------------------

    def _band_extent(self, sigma_px: float) -> tuple[np.ndarray, float]:
        """Return how far the band reaches from the edges, and its densely read core, pixels.

        For a blur σ: (inside, outside), and the core's half width (both sides).
        """
        cfg = self.config
        extent = np.array([cfg.band_inner_sigmas, cfg.band_outer_sigmas]) * sigma_px \
            + cfg.band_margin_px
        return extent, min(_CORE_SIGMAS * sigma_px + 0.5, float(extent.min()))

    def _band(self, img: np.ndarray, st: State, extent_px: np.ndarray, core_px: float,
              final_extent_px: np.ndarray, final_core_px: float,
              max_pixels: int | None = None) -> Band:
        cfg = self.config
        return select_band(self.model, self.undistorter, img, st.R, st.t, extent_px,
                           core_px, final_extent_px, final_core_px,
                           max_pixels or cfg.max_pixels,
                           (cfg.black_level, cfg.saturation), cfg.min_pixels,
                           cfg.censor_clipped, cfg.tone_curve)

    def _final_band(self, img: np.ndarray, wide: Band, first: State, st: State) -> Band:
        """Return the band around the edges of ``st`` for its blur.

        Taken from the ``wide`` band read around ``first`` when it holds it (the edges moved
        less than it reaches beyond, on the same lattice), read anew otherwise.
        """
        cfg = self.config
        extent, core = self._band_extent(math.sqrt(eigenvalues_2x2(st.blur)[1]))
        corners = self.marker.corners
        moved = self.camera.project(corners @ st.R.T + st.t) \
            - self.camera.project(corners @ first.R.T + first.t)
        reach = float(np.sqrt((moved ** 2).sum(axis=1)).max()) + _NARROW_MARGIN_PX
        stride, _ = band_stride(wide.outline_px, extent, core, cfg.max_pixels)
        if stride == wide.stride and np.all(extent + reach <= wide.reach_px) \
                and core + reach <= wide.core_px:
            return narrow_band(self.model, self.undistorter, wide, st.R, st.t, extent, core,
                               cfg.min_pixels)
        return self._band(img, st, extent, core, extent, core)

    # Result ---------------------------------------------------------------------------------

    def _result(self, img: np.ndarray, st: State, final: State, band: Band,
                ev: Evaluation, iterations: int, converged: bool, start_grid: np.ndarray,
                other: tuple[float, np.ndarray] | None) -> PhotometricPose:
        """Return the result of a fit that ended at ``final``, with its uncertainty.

        ``st`` (evaluated as ``ev``) is where the residuals and the covariance are taken:
        ``final`` or one small step before it.

        Raises:
            PhotometricError: no contrast, too few inliers, or a singular normal matrix.
        """
        f, J = self.solver.predict(st, band, ev)
        r, valid, plain = residuals(band, ev, f)
        scale = robust_scale(r[plain])
        w = loss_weights(r / scale, 'tukey') * valid
        n_params = J.shape[1]
        inliers = (w > 0) & plain
        n_in = int(np.count_nonzero(inliers))
        noise = band_noise(img, band, ev, r, inliers)
        cfg = self.config
        if not abs(st.photo[0]) >= cfg.min_contrast * max(noise, 0.5):
            raise PhotometricError('no_contrast', f'H contrast {st.photo[0]:.1f} grey levels < '
                                   f'{cfg.min_contrast} x noise {noise:.1f}')
        if n_in <= n_params + 5:
            raise PhotometricError('too_few_pixels', f'{n_in} inlier pixels for {n_params} '
                                   'parameters')
        A = (J.T * w) @ J
        self.solver.add_prior(st, scale, A, np.zeros(n_params))
        Jg = grid_jacobian(self.marker, self._focal, st.R, st.t)
        found = pose_covariance(A, r, w, band, Jg)
        if found is None:
            raise PhotometricError('singular', 'the pixels do not constrain every parameter')
        cov, area, s2 = found
        d_lines, d_uv = self.model.local_jacobian(st.R, st.t, st.blur, band.pixels, ev,
                                                  st.dilation)
        gain = self.solver.gain_map(st, band)
        grey = grey_per_light(f, band.pixels.tone)
        if grey is not None:        # the Jacobian's rows are in grey levels
            gain = gain * grey
        shape = measure_proportions(self.marker, d_lines * gain[:, None], J, A, w, r,
                                    s2 * area, INFLATION)
        rows, step, joint = measure_rows(
            J, A, row_jacobian(band.pixels.uv, band.centre, band.extent, d_uv, gain), w, r,
            s2 * area, cfg.row_shift_evidence)
        if step is not None:
            # The rows moved: the pose with their shifts fitted, as uncertain as they leave it.
            final = self.solver.step(st, step) or final
            cov = pose_covariance(joint, r, w, band, Jg)[0]
            Jg = grid_jacobian(self.marker, self._focal, final.R, final.t)
        grid_sigma = (math.sqrt(max(float(np.max(np.einsum('ij,jk,ik->i', Jg, cov, Jg))), 0.0))
                      if Jg is not None else math.nan)
        if step is not None:
            cov = cov + constant_shift_covariance(rows, final.t, self._focal)
        blur_opt = final.blur - PIXEL_VARIANCE * np.eye(2)
        eig = np.clip(eigenvalues_2x2(blur_opt), 0.0, None)
        chi2 = float((r[inliers] ** 2).sum()) / max(n_in - n_params, 1) / max(noise, 0.3) ** 2
        return PhotometricPose(
            rotation=final.R, translation=final.t, covariance=cov,
            blur_sigma_px=float(math.sqrt(math.sqrt(eig[0] * eig[1]))),
            blur_covariance_px=blur_opt, dilation_px=float(final.dilation),
            gain=float(final.photo[0]), offset=float(final.photo[1]),
            ring_gain=float(final.photo[2]) if self.solver.n_ring else math.nan,
            lighting=np.array(final.photo[2 + self.solver.n_ring:] if self.solver.n_light
                              else np.zeros(2), dtype=float),
            noise_sigma=noise, residual_sigma=float(scale), chi2_per_dof=chi2,
            correlation_area=area, pixels=len(r), stride=band.stride,
            inlier_fraction=n_in / max(int(np.count_nonzero(plain)), 1),
            clipped_fraction=band.clipped_fraction,
            iterations=iterations, converged=converged,
            moved_px=self._moved(final, start_grid), grid_sigma_px=grid_sigma,
            twin_delta_chi2=math.nan if other is None else other[0] / area,
            twin_rotation=None if other is None else other[1], residuals=r,
            proportions=shape, row_shifts=rows, tone_curve=cfg.tone_curve)

    # Grid helpers ---------------------------------------------------------------------------

    def _moved(self, st: State, start_grid: np.ndarray) -> float:
        """RMS motion of the grid points from the start's, pixels."""
        return moved_px(grid_ideal(self.marker, self.camera, st.R, st.t), start_grid)
