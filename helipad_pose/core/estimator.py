# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""From an image to the landing site's pose: detector + pose core + verification.

The 180° symmetry of the H: both answers (R and R·Rz(π), same position) explain an image
equally. :meth:`Estimator.process` reports the one closest to ``reference_rotation`` (a track's)
when given, else the one whose marker +y axis points more along ``heading_hint`` (camera
optical frame; default (0, -1, 0), the image's top). Corners and grid are numbered for it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
import time

import numpy as np

from .camera import Camera
from .detection import (Candidate, DetectorConfig, find_candidates, Rejection, StageTimes,
                        StreamSearch)
from .errors import DegenerateGeometryError, ImageFormatError
from .frames import quaternion_from_matrix
from .image import to_gray
from .marker import grid_to_corners, HMarker
from .photometric import PhotometricConfig, PhotometricError, PhotometricPose, PhotometricRefiner
from .photometric.variants import published_fit
from .pose import (DEFAULT_HEADING_HINT, estimate_pose, flip_symmetric, grid_from_lines, METHODS,
                   PoseEstimate, prefers_flip)
from .pose.uncertainty import (assess_pose, blur_guess, lines_chi2, MAX_PHOTOMETRIC_CHI2,
                               photometric_covariance, PHOTOMETRIC_MODES, photometric_verdict,
                               PoseGate, PoseUncertainty, ROW_BEND_CHI2, row_bend_chi2)


@dataclass
class Detection:
    """One detected H and its pose.

    Attributes:
        position: (3,) H centre in the camera optical frame, metres.
        rotation: (3, 3) marker frame -> camera optical frame.
        quaternion: (x, y, z, w) of ``rotation``.
        corners: (12, 2) outline corners in the input image (raw pixels), ``HMarker.corners``
            order.
        grid: (4, 4, 2) the 16 line intersections ``A_i ∩ B_j`` in the input image (raw pixels).
        reprojection_rms: RMS reprojection error of the 16 grid points, pixels.
        covariance: (6, 6) of [x y z rx ry rz], camera frame (metres, radians).
        method: pose method used. polarity: ``light`` or ``dark`` H.
        cross_ratios: measured (A, B) cross ratios.
        orthogonality_defect_deg: angle defect of the raw vanishing directions (paper Table 1).
        span_px: extent of the outline in the image. score: ranking (higher is better).
        lines_a, lines_b: the 8 fitted lines (normalized coordinates; each set through a common
            vanishing point); free_lines_a, free_lines_b: the same fitted one by one (tracked
            frames: the same as lines_a, lines_b, see ``tracking.TrackedCandidate``).
    """

    position: np.ndarray
    rotation: np.ndarray
    quaternion: tuple[float, float, float, float]
    corners: np.ndarray
    grid: np.ndarray
    reprojection_rms: float
    covariance: np.ndarray
    method: str
    polarity: str
    cross_ratios: tuple[float, float]
    orthogonality_defect_deg: float
    span_px: float
    contrast: float
    score: float
    lines_a: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((4, 3)))
    lines_b: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((4, 3)))
    free_lines_a: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((4, 3)))
    free_lines_b: np.ndarray = field(repr=False, default_factory=lambda: np.zeros((4, 3)))
    #: Tracking (:mod:`helipad_pose.core.tracking`): whether the pose came from the lines
    #: predicted by the previous frame (``tracked``), whether only part of the H was in view
    #: (``partial``: fewer than its 8 lines or 12 sides; ``corners`` and ``grid`` are then the
    #: fitted pose's projections, partly outside the image, and ``cross_ratios`` are NaN), and
    #: which lines (A1..A4, B1..B4) were measured.
    tracked: bool = False
    partial: bool = False
    #: The photometric refinement the pose comes from (:class:`~helipad_pose.core.
    #: photometric.PhotometricPose`: blur, gain, residuals), or None for a line-based pose.
    photometric: PhotometricPose | None = field(repr=False, default=None)
    #: The measured lines' χ² against the pose and its degrees of freedom
    #: (:func:`~helipad_pose.core.pose.uncertainty.assess_pose`); NaN and 0 when not assessed.
    chi2: float = float('nan')
    dof: int = 0
    #: The edges' 10-90 % width (blur), pixels, and how far the H's edges lay out of its
    #: paint on its A and B lines (growth, corrected for), ideal pixels: what the tracker
    #: measures the next frames with.
    edge_width_px: float = 0.0
    growth_px: tuple[float, float] = (0.0, 0.0)
    visible_lines: tuple[str, ...] = ('A1', 'A2', 'A3', 'A4', 'B1', 'B2', 'B3', 'B4')

    @property
    def distance(self) -> float:
        """Distance from the camera to the H centre, metres."""
        return float(np.linalg.norm(self.position))


@dataclass(frozen=True)
class SearchOutcome:
    """What the search of one image gave (returned, so that one estimator serves many threads).

    Attributes:
        detections: every H found, best first (highest score).
        rejection: why nothing was found ('' when something was): the first candidate's
            rejection, or 'no H-shaped outline'.
        elapsed_ms: wall time of the search, milliseconds.
        times: time per detector stage, and how many candidates each passed on.
    """

    detections: tuple[Detection, ...]
    rejection: str
    elapsed_ms: float
    times: StageTimes

    @property
    def best(self) -> Detection | None:
        """Return the best detection, or None."""
        return self.detections[0] if self.detections else None


#: Photometric failures that say nothing about the pose (there is too little to fit).
_PHOTOMETRIC_SILENT = frozenset({'out_of_view', 'too_few_pixels', 'no_contrast'})


class Estimator:
    """Finds H markings in images from one calibrated camera and estimates their poses.

    Args:
        camera: calibration of the images that will be passed (raw images with their
            distortion are fine).
        marker: the marking's dimensions (default ICAO).
        method: ``robust`` (default) or ``paper``.
        config: detector settings.
        max_reprojection_px: a candidate is accepted only if its 16 grid points reproject
            within this RMS (plus 0.5 % of its size, for large close-up markings), pixels.
        heading_hint: (3,) camera-frame direction the marker +y axis should prefer.
        gate: when a pose may be published (its lines consistent with their noise, the pose
            well determined); :class:`~helipad_pose.core.pose.uncertainty.PoseGate`.
        photometric: when the pose is refined by fitting the H model to the pixels:
            ``auto``, ``always`` or ``off`` (see :meth:`finalize`).
        photometric_below_px: ``auto`` refines H's whose extent is under this, pixels.
        tone_curve: the camera's (``auto``: told per fit by its pixels; ``linear``, ``srgb``).
    """

    def __init__(self, camera: Camera, marker: HMarker | None = None, method: str = 'robust',
                 config: DetectorConfig | None = None, max_reprojection_px: float = 1.5,
                 heading_hint: tuple[float, float, float] = DEFAULT_HEADING_HINT,
                 gate: PoseGate | None = None, photometric: str = 'auto',
                 photometric_below_px: float = 100.0, tone_curve: str = 'auto') -> None:
        if method not in METHODS:
            raise ValueError(f'method must be one of {METHODS}, got {method!r}')
        if not (np.isfinite(max_reprojection_px) and max_reprojection_px > 0):
            raise ValueError('max_reprojection_px must be > 0')
        hint = np.asarray(heading_hint, dtype=float)
        if hint.shape != (3,) or not np.all(np.isfinite(hint)) or np.linalg.norm(hint) == 0:
            raise ValueError('heading_hint must be a non-zero 3-vector')
        self.camera = camera
        self.marker = marker or HMarker()
        self.method = method
        self.config = config or DetectorConfig()
        self.max_reprojection_px = float(max_reprojection_px)
        self.heading_hint = hint / np.linalg.norm(hint)
        self.gate = gate or PoseGate()
        if photometric not in PHOTOMETRIC_MODES:
            raise ValueError(f'photometric must be in {PHOTOMETRIC_MODES}, got {photometric!r}')
        if not (np.isfinite(photometric_below_px) and photometric_below_px >= 0):
            raise ValueError('photometric_below_px must be finite and >= 0')
        self.photometric = photometric
        self.photometric_below_px = float(photometric_below_px)
        self._photometric_config = PhotometricConfig(tone_curve=tone_curve)

    def process(self, image: np.ndarray, encoding: str | None = None,
                reference_rotation: np.ndarray | None = None) -> Detection | None:
        """Return the best detection in ``image``, or None (:meth:`search` says why).

        Raises:
            ImageFormatError: for images that cannot be interpreted.
        """
        return self.search(image, encoding, reference_rotation, exhaustive=False).best

    def search(self, image: np.ndarray, encoding: str | None = None,
               reference_rotation: np.ndarray | None = None, *,
               exhaustive: bool = True) -> SearchOutcome:
        """Search ``image`` for every H: the detections best first, or why there is none.

        With ``exhaustive=False`` outlines stop being refined once one H is found (what
        :meth:`process` does). The outcome's time includes the conversion (:meth:`prepare`).

        Raises:
            ImageFormatError: for images that cannot be interpreted or are not the
                calibration's size.
        """
        t0 = time.perf_counter()
        out = self.search_gray(self.prepare(image, encoding), reference_rotation, exhaustive)
        return replace(out, elapsed_ms=(time.perf_counter() - t0) * 1e3)

    def prepare(self, image: np.ndarray, encoding: str | None = None) -> np.ndarray:
        """Convert an image to the float32 grey levels the detector works on, size-checked.

        Raises:
            ImageFormatError: for images that cannot be interpreted or are not the
                calibration's size.
        """
        gray, cam = to_gray(image, encoding), self.camera
        if cam.width and cam.height and (gray.shape[1], gray.shape[0]) != (cam.width, cam.height):
            raise ImageFormatError(
                f'image is {gray.shape[1]}x{gray.shape[0]} but the camera calibration is for '
                f'{cam.width}x{cam.height}')
        return gray

    def search_gray(self, gray: np.ndarray, reference_rotation: np.ndarray | None = None,
                    exhaustive: bool = True, roi: tuple[int, int, int, int] | None = None,
                    stream: StreamSearch | None = None) -> SearchOutcome:
        """Search a grey image from :meth:`prepare` for every H (see :meth:`search`).

        ``exhaustive=False`` stops at the first pass that found an H (coarse, then fine:
        retraces, narrow-window regions); ``stream``: a stream's way (:class:`StreamSearch`).
        ``roi``: only this window (x0, y0, x1, y1), pixels, verified as in the whole frame.
        """
        t0, rejections, times = time.perf_counter(), [], StageTimes()
        tone = stream.tone_curve if stream is not None else None
        detections = find_candidates(gray, self.camera, self.marker, self.config, rejections,
                                     lambda c: self.verify(c, reference_rotation, gray, tone),
                                     roi=roi, times=times, exhaustive=exhaustive, stream=stream)
        detections.sort(key=lambda d: -d.score)
        rejection = '' if detections else str(rejections[0]) if rejections else \
            'no H-shaped outline'
        return SearchOutcome(tuple(detections), rejection, (time.perf_counter() - t0) * 1e3, times)

    def reprojection_limit(self, span_px: float) -> float:
        """Return the largest accepted RMS reprojection error for an H ``span_px`` wide, pixels."""
        return self.max_reprojection_px + 0.005 * span_px

    def verify(self, cand: Candidate, reference: np.ndarray | None,
               gray: np.ndarray | None = None, tone_curve: str | None = None,
               ) -> Detection | Rejection:
        """Return the detection a candidate gives, or why it is rejected.

        The robust fit is the consistency check for either output method: its 16 grid points
        must reproject within :meth:`reprojection_limit`; :meth:`reported_pose` then gives the
        pose of the configured method, and :meth:`finalize` its uncertainty (and, with
        ``gray``, the image the candidate was found in, the photometric refinement where it
        is wanted, in ``tone_curve``). ``reference`` resolves the 180° symmetry.
        """
        focal = (self.camera.fx, self.camera.fy)
        try:
            check = estimate_pose(cand.grid, self.marker, 'robust', lines_a=cand.lines_a,
                                  lines_b=cand.lines_b, focal=focal, weights=cand.weights)
        except DegenerateGeometryError as err:
            return Rejection('pose', 'degenerate', f'pose: {err}')
        grid_px = self.camera.normalized_to_pixels(cand.grid.reshape(16, 2)).reshape(4, 4, 2)
        span = float(np.max(np.ptp(grid_px.reshape(16, 2), axis=0)))
        limit = self.reprojection_limit(span)
        if check.reprojection_rms > limit:
            return Rejection('verify', 'reprojection',
                             f'reprojection RMS {check.reprojection_rms:.2f} px > {limit:.2f} px')
        est = self.reported_pose(check, cand)
        if isinstance(est, Rejection):
            return est
        out = self.finalize(est, check, cand, gray, span, tone_curve=tone_curve)
        if isinstance(out, Rejection):
            return out
        est, fit, photo = out
        if photo is not None:
            grid_px = self.camera.project(self.marker.grid_points @ est.rotation.T
                                          + est.translation).reshape(4, 4, 2)
        det = self.make_detection(est, cand, grid_px, span, reference)
        det.photometric = photo
        if fit is not None:
            det.chi2, det.dof = fit.chi2, fit.dof
        return det

    def finalize(self, est: PoseEstimate, check: PoseEstimate, cand: Candidate,
                 gray: np.ndarray | None, span_px: float, prior: np.ndarray | None = None,
                 tone_curve: str | None = None) -> tuple[PoseEstimate, PoseUncertainty | None,
                                                         PhotometricPose | None] | Rejection:
        """Return the pose to publish with its uncertainty, or why there is none.

        The line-based uncertainty (:meth:`assess`) first. The photometric refinement
        (:mod:`~helipad_pose.core.photometric`) follows where ``photometric`` asks for it:
        ``always``; ``auto`` (the default) for H's under ``photometric_below_px`` (where the
        lines' halfway crossings measure the blur more than the strokes), wherever the
        lines alone are refused, where their edges bend as a rolling shutter's rows do
        (:func:`~.pose.uncertainty.row_bend_chi2`), and where they do not vouch for the
        marking (``Candidate.unconfirmed``, refused without the fit); never with the
        ``paper`` method (its published estimator stays as it is). A refined pose is
        published only when the pixels agree with it (:meth:`PhotometricPose.is_consistent`)
        and its covariance passes :attr:`gate`; where the lines alone passed, a refinement
        the pixels refuse leaves the line-based pose.

        ``prior``, ``tone_curve``: a track's predicted rotation, which settles the planar
        ambiguity where the pixels cannot, and the tone curve its earlier fits told.

        Returns:
            (the pose, the lines' uncertainty or None, the photometric fit or None).
        """
        fit = self.assess(est, check, cand) if cand.evidence is not None else None
        lines_passed = fit is not None and not isinstance(fit, Rejection)
        wanted, rows_only = self._wants_photometric(fit, lines_passed, cand, gray, span_px)
        if not wanted:
            if isinstance(fit, Rejection):
                return fit
            if cand.unconfirmed:
                return Rejection('verify', 'unconfirmed', f'{cand.unconfirmed}, and no '
                                 'photometric fit confirms the pose')
            if fit is not None:
                est.covariance = fit.covariance
            return est, fit, None
        # Lines that beat the planar twin by a margin settle what the pixels leave a toss-up,
        # as a track would (under a vehicle's shadow, lines beat the true one by 22.8).
        settled = lines_passed and (fit.twin_chi2 or np.inf) >= 2 * self.gate.min_twin_chi2
        try:
            twin_open = isinstance(fit, Rejection) and fit.reason == 'ambiguous'
            photo = self._refiner.refine(gray, est.rotation, est.translation,
                                         blur_guess(cand.edge_width_px), twin_open, tone_curve)
            photo, why, measured = published_fit(photo, lambda p: photometric_verdict(
                p, self.gate, prior if prior is not None or not settled else est.rotation))
            # Only a fit that converged to another marking's proportions, or did not converge,
            # speaks against lines that passed; pixels the model does not explain (texture, a
            # ring, a seam) or that leave it uncertain say nothing (refusing those too lost a
            # moving-pad flight's poses at 20 m). Except where the rows moved (a rolling
            # shutter): the rigid lines' covariance leaves out the shear the fit measured
            # (3 of 5 wrong rolling-shutter poses, 5.1-7.5 degrees, had a 1.4 degree sigma).
            rows_moved = photo.row_shifts is not None and photo.row_shifts.applied
            silent = not rows_moved and (not photo.chi2_per_dof <= MAX_PHOTOMETRIC_CHI2
                                         or (photo.converged and photo.proportions_match))
        except PhotometricError as err:
            why, measured = str(err), False
            silent = rows_only or err.reason in _PHOTOMETRIC_SILENT
            rows_moved = False
        if rows_only and not rows_moved:
            # No wobble in the pixels (a leg, a worn edge or the lens bent the lines): the
            # lines of a large H stay the better measure (an overexposed H's fit, whose bloom
            # the model leaves out, came out 7.6 sigmas off where the lines were right).
            est.covariance = fit.covariance
            return est, fit, None
        if why:
            if isinstance(fit, Rejection) or fit is None or not silent or cand.unconfirmed:
                return Rejection('verify', 'uncertain' if measured else 'photometric',
                                 f'photometric: {why}')
            # The lines pass, the pixels say nothing against them: their pose stands.
            if prior is None and not settled:
                return Rejection('verify', 'ambiguous', f'photometric: {why}; the lines beat '
                                 f'their planar twin by only chi2 {fit.twin_chi2:.1f}')
            est.covariance = fit.covariance
            return est, fit, None
        refined = PoseEstimate(photo.rotation, photo.translation, photometric_covariance(photo),
                               est.reprojection_rms, est.method, est.orthogonality_defect_deg,
                               est.directions)
        return refined, (None if isinstance(fit, Rejection) else fit), photo

    def _wants_photometric(self, fit: PoseUncertainty | Rejection | None, lines_passed: bool,
                           cand: Candidate, gray: np.ndarray | None, span_px: float
                           ) -> tuple[bool, bool]:
        """Return (whether the photometric fit runs, whether it runs for the rows alone).

        For the rows alone: a large H whose lines passed but bend as a wobble's rows do; its
        pose is the pixels' only where they show the rows moved. A candidate the lines alone
        do not vouch for (``cand.unconfirmed``) is published where the pixels confirm it.
        """
        rows_only = (self.photometric == 'auto' and lines_passed
                     and span_px >= self.photometric_below_px
                     and row_bend_chi2(cand.evidence) > ROW_BEND_CHI2)
        wanted = gray is not None and self.method == 'robust' and (
            self.photometric == 'always' or rows_only or (self.photometric == 'auto' and (
                span_px < self.photometric_below_px or isinstance(fit, Rejection)
                or cand.unconfirmed)))
        return wanted, rows_only

    @cached_property
    def _refiner(self) -> PhotometricRefiner:
        """This camera's photometric refiner (made on first use)."""
        return PhotometricRefiner(self.camera, self.marker, self._photometric_config)

    def assess(self, est: PoseEstimate, check: PoseEstimate,
               cand: Candidate) -> PoseUncertainty | Rejection:
        """Return the uncertainty of a candidate's pose ``est``, or why it may not be published.

        The lines' χ² against ``est`` and its covariance (:func:`assess_pose`), judged by
        :attr:`gate`, with the robust fit ``check``'s other minimum (the planar ambiguity, where
        it found one) as the alternative the lines must tell apart.
        """
        K = self.camera.K
        try:
            fit = assess_pose(est.rotation, est.translation, K, self.marker, cand.evidence)
            base = fit if est is check else assess_pose(check.rotation, check.translation, K,
                                                        self.marker, cand.evidence)
        except DegenerateGeometryError as err:
            return Rejection('verify', 'uncertainty', f'uncertainty: {err}')
        delta = None
        if check.twin is not None:
            try:
                delta = lines_chi2(*check.twin, K, self.marker, cand.evidence) - base.chi2
            except DegenerateGeometryError:
                delta = None            # the other minimum does not even image the lines
        # The lines' consistency is judged on the robust fit (what the data allow); the
        # reported pose's own misfit (the paper's method) only inflates its covariance.
        why = self.gate.judge(PoseUncertainty(fit.covariance, base.chi2, base.dof, delta),
                              est.translation)
        near = delta is not None and delta < self.gate.min_twin_chi2    # the twin fits as well
        return Rejection('verify', 'ambiguous' if near else 'uncertainty', why) if why \
            else replace(fit, twin_chi2=delta)

    def reported_pose(self, check: PoseEstimate, cand: Candidate) -> PoseEstimate | Rejection:
        """Return the pose of the configured method for a candidate whose robust fit passed.

        ``robust``: ``check`` itself. ``paper``: the paper's estimator on the candidate's free
        lines (each fitted on its own, as the paper intersects them), or why it failed.
        """
        if self.method == 'robust':
            return check
        try:
            grid = grid_from_lines(cand.free_lines_a, cand.free_lines_b)
            return estimate_pose(grid, self.marker, self.method, lines_a=cand.free_lines_a,
                                 lines_b=cand.free_lines_b, focal=(self.camera.fx, self.camera.fy))
        except DegenerateGeometryError as err:
            return Rejection('pose', 'degenerate', f'{self.method}: {err}')

    def make_detection(self, est: PoseEstimate, cand: Candidate, grid_px: np.ndarray,
                       span: float, reference: np.ndarray | None) -> Detection:
        """Return the detection of a verified candidate with pose ``est``.

        Args:
            est: the pose to report (camera optical frame).
            cand: the candidate it came from (lines, polarity, contrast, cross ratios).
            grid_px: (4, 4, 2) its grid points, raw pixels.
            span: its extent in the image, pixels (ranks detections).
            reference: rotation that picks the answer of the 180° symmetry (None: the heading
                hint); grid and lines are renumbered for the answer picked.
        """
        lines = [cand.lines_a, cand.lines_b, cand.free_lines_a, cand.free_lines_b]
        if prefers_flip(est.rotation, reference, self.heading_hint):
            est = flip_symmetric(est)
            grid_px = grid_px[::-1, ::-1]
            lines = [ln[::-1] for ln in lines]
        score = span * cand.edge_support / (est.reprojection_rms + 0.2)
        return Detection(
            position=est.translation, rotation=est.rotation,
            quaternion=quaternion_from_matrix(est.rotation),
            corners=grid_to_corners(grid_px), grid=grid_px.copy(),
            reprojection_rms=est.reprojection_rms, covariance=est.covariance,
            method=est.method, polarity=cand.polarity, cross_ratios=cand.cross_ratios,
            orthogonality_defect_deg=est.orthogonality_defect_deg, span_px=span,
            contrast=cand.contrast, score=score, lines_a=lines[0], lines_b=lines[1],
            free_lines_a=lines[2], free_lines_b=lines[3], edge_width_px=cand.edge_width_px,
            growth_px=cand.growth_px)
