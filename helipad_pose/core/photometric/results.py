# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""What the photometric fit takes and gives: its settings, its result, its error."""

from __future__ import annotations

from dataclasses import dataclass, field
import math
from typing import TYPE_CHECKING

import numpy as np

from ..errors import DegenerateGeometryError
from ..frames import log_so3
from ..tone import TONE_CHOICES

if TYPE_CHECKING:        # proportions imports the fit's modules, which import these
    from .proportions import ProportionCheck
    from .rows import RowShifts


#: A twin's Δχ² under this is a near tie; χ²₃'s 99.73 % point (3 σ in three dimensions).
_TWIN_DELTA_CHI2 = 16.0
_CHI2_3_3SIGMA = 14.16

#: Reasons a :class:`PhotometricError` gives.
REASONS = ('bad_start', 'behind_camera', 'out_of_view', 'too_few_pixels', 'no_contrast',
           'diverged', 'singular')


class PhotometricError(DegenerateGeometryError):
    """The pixels do not determine the H's pose; ``reason`` is a short key for diagnostics.

    Reasons (:data:`REASONS`): ``bad_start`` (a start pose that is not a finite rotation and
    translation), ``behind_camera`` (the H centre at or behind the camera), ``out_of_view``
    (no pixel near the H edges in the image), ``too_few_pixels``, ``no_contrast`` (the H is
    not brighter or darker than its background by ``min_contrast`` noise sigmas),
    ``diverged`` (the fit left the start's neighbourhood or the blur ran away), ``singular``
    (the pixels do not constrain every parameter).
    """

    def __init__(self, reason: str, message: str) -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class PhotometricConfig:
    """Settings of the photometric fit.

    Attributes:
        max_pixels: about this many pixels are read; a larger band is read on a lattice of
            every ``stride``-th pixel in both directions.
        band_inner_sigmas, band_outer_sigmas, band_margin_px: the band reaches
            ``band_inner_sigmas`` blur widths plus ``band_margin_px`` into the H from every
            projected edge, and ``band_outer_sigmas`` widths plus the margin out of it (less,
            so that markings painted near the H, such as the ICAO circle, stay out of it).
        start_error_px: how far the start's edges may be off (widens the first band).
        blur: ``isotropic`` (one σ) or ``anisotropic`` (a 2x2 covariance, e.g. short motion
            blur).
        dilation: also fit a dilation of the H (all sides outward by the same pixels: bloom,
            ink spread, a tone curve's shift of blurred edges, a renderer's coverage rule).
        dilation_prior_px: its Gaussian prior's σ (mean 0), pixels: on a small H a thinner
            and brighter stroke looks the same as a wider and darker one, and the prior
            settles what the pixels cannot.
        lighting: ``constant``, ``gradient`` (a linear lighting ramp across the H) or
            ``auto``: the ramp where the image clips around the H (a glint's core,
            overexposure: the light falls off around what saturated), else constant
            (:data:`.fit.RAMP_CLIPPED_SHARE`).
        ring_m: (inner, outer) radius of a ring painted around the H (the ICAO
            touchdown/positioning circle), metres, or None: with it the fit explains the
            ring's blurred edge where it reaches the H's band (small H's) by the ring, with a
            gain of its own, instead of taking it for the H's (:mod:`.surround`).
        saturation, black_level: grey levels at or beyond which a pixel is clipped.
        tone_curve: the camera's (:data:`~helipad_pose.core.tone.TONE_CURVES`): the model
            blurs in linear light, where blur acts, and its light meets the pixels through the
            curve (:func:`~helipad_pose.core.tone.from_linear`). ``auto`` (the default): a
            fit in each curve, the one whose residuals are the smaller returned, the other as
            its ``other_curve`` (two fits, see :mod:`.variants`); ``linear``: the grey levels
            are the light.
        censor_clipped: a clipped pixel says only that the image is at least (at most) that
            bright there: it costs the model nothing while the model agrees and pulls it
            when not (a one-sided residual). False: clipped pixels are not read at all.
        max_iterations: per phase.
        converged_px: the fit has converged when a step moves the 16 grid points by less than
            this (RMS), pixels.
        max_move_px, max_move_fraction: a fit whose grid points end further than
            ``max_move_px`` from the start's (RMS), or ``max_move_fraction`` of the H's
            extent if that is larger, has diverged.
        max_blur_px: a larger fitted blur has diverged.
        min_pixels: fewer band pixels in view than this is too few.
        min_contrast: |gain| must be at least this many noise sigmas.
        row_shift_evidence: the Δχ² beyond which the image rows are taken to have moved
            across the H (:mod:`.rows`: a rolling shutter's wobble), and the pose has their
            shifts fitted and its covariance their uncertainty; ``inf``: never. Rendered
            frames (bench/photometric_benchmark.py): with rows shifted 1-3 px over 0.3-1.5
            frame heights their Δχ² was 4-147 (median 60); without, 0.4-72, the larger ones on
            large H's, whose covariance the shifts leave small.
    """

    max_pixels: int = 3000
    band_inner_sigmas: float = 3.0
    band_outer_sigmas: float = 2.0
    band_margin_px: float = 1.0
    start_error_px: float = 2.0
    blur: str = 'anisotropic'
    dilation: bool = True
    dilation_prior_px: float = 0.1
    lighting: str = 'auto'
    ring_m: tuple[float, float] | None = None
    censor_clipped: bool = True
    saturation: float = 255.0
    black_level: float = 0.0
    tone_curve: str = 'auto'
    max_iterations: int = 20
    converged_px: float = 0.01
    max_move_px: float = 6.0
    max_move_fraction: float = 0.1
    max_blur_px: float = 10.0
    min_pixels: int = 40
    min_contrast: float = 4.0
    row_shift_evidence: float = 40.0

    def __post_init__(self) -> None:
        if self.blur not in ('isotropic', 'anisotropic'):
            raise ValueError(f"blur must be 'isotropic' or 'anisotropic', got {self.blur!r}")
        if self.lighting not in ('constant', 'gradient', 'auto'):
            raise ValueError("lighting must be 'constant', 'gradient' or 'auto', got "
                             f'{self.lighting!r}')
        if self.tone_curve not in TONE_CHOICES:
            raise ValueError(f'tone_curve must be one of {TONE_CHOICES}, got {self.tone_curve!r}')
        if self.max_pixels < 100 or self.min_pixels < 10:
            raise ValueError('max_pixels must be >= 100 and min_pixels >= 10')
        if not self.saturation > self.black_level:
            raise ValueError('saturation must be above black_level')
        ring = self.ring_m
        if ring is not None and not (len(ring) == 2 and 0 < ring[0] < ring[1]
                                     and math.isfinite(ring[1])):
            raise ValueError(f'ring_m must be (inner, outer) radii with 0 < inner < outer, got '
                             f'{self.ring_m}')
        if not self.row_shift_evidence >= 0:
            raise ValueError('row_shift_evidence must be >= 0 (inf: never)')
        if not self.dilation_prior_px > 0:
            raise ValueError('dilation_prior_px must be > 0')
        numbers = (self.band_inner_sigmas, self.band_outer_sigmas, self.band_margin_px,
                   self.start_error_px, self.converged_px, self.max_move_px,
                   self.max_move_fraction, self.max_blur_px, self.min_contrast)
        if not all(math.isfinite(v) and v >= 0 for v in numbers) or self.max_iterations < 1:
            raise ValueError('band widths, tolerances and limits must be finite and >= 0, and '
                             'max_iterations >= 1')


@dataclass(frozen=True)
class PhotometricPose:
    """The fitted pose and how well the pixels support it.

    Attributes:
        rotation: (3, 3) ``camera_R_marker``.
        translation: (3,) H centre in the camera optical frame, metres.
        covariance: (6, 6) of [x y z rx ry rz], camera frame, metres and radians (rotation as
            a small rotation vector on the camera side), as ``Detection.covariance``.
        blur_sigma_px: the optical blur's σ without the pixel's own area (the geometric mean
            of its axes when anisotropic), pixels.
        blur_covariance_px: (2, 2) the optical blur covariance (u, v), pixels².
        dilation_px: how far every side of the H lies outside the marker's, raw pixels.
        gain: H minus background, grey levels (negative for a dark H).
        offset: background grey level.
        ring_gain: the ring's grey level minus the background's (NaN without ``ring_m``).
        lighting: (2,) relative lighting change per band extent along u and v (zeros unless
            the ``gradient`` lighting model is fitted).
        noise_sigma: the image noise, grey levels: the spread of the band's pixels away from
            every edge about their fitted level, or where too few are (a small H) the
            deviations from their 5x5 means of the pixels around the band (an upper bound
            next to texture).
        residual_sigma: robust scale of the residuals, grey levels.
        chi2_per_dof: the inliers' residual variance over ``noise_sigma``²: about 1 when the
            model explains the pixels at the edges as well as the noise allows.
        correlation_area: pixels read per independent residual (the covariance's factor A).
        pixels: pixels read; stride: the lattice spacing they were read on.
        inlier_fraction: fraction of the unclipped ones with a non-zero Tukey weight.
        clipped_fraction: fraction of the band's pixels in view that are clipped.
        iterations: LM iterations over both phases; converged: the last step was below
            ``converged_px`` (or none lowered the cost).
        moved_px: RMS motion of the 16 grid points from the start pose, pixels.
        grid_sigma_px: largest standard deviation of a grid point's image position that the
            covariance implies, pixels.
        twin_delta_chi2: how much worse the planar pose ambiguity's other pose explains the
            pixels: the difference of their robust costs after the first phase of both, in
            residual scales (about Δχ²), over the correlation area (see :attr:`ambiguous`);
            NaN when the other pose is far enough from the start not to need a look (an H
            with clear perspective).
        twin_rotation: (3, 3) that other pose's rotation (the same H centre), or None.
        residuals: (pixels,) image minus model, grey levels.
        proportions: the marking's proportions measured against the configured ones
            (:mod:`.proportions`; None where they could not be), see :attr:`proportions_match`.
        row_shifts: the image rows' shifts across the H the pixels show (a rolling
            shutter's wobble, :mod:`.rows`); where ``applied``, the pose has them fitted and
            its covariance includes their uncertainty.
        tone_curve: the tone curve the fit's model met the pixels through.
        other_curve: with ``tone_curve='auto'``, the other curve's fit (its pixels explained
            less well), or None; see :func:`.variants.published_fit`.
    """

    rotation: np.ndarray
    translation: np.ndarray
    covariance: np.ndarray
    blur_sigma_px: float
    blur_covariance_px: np.ndarray
    dilation_px: float
    gain: float
    offset: float
    ring_gain: float
    lighting: np.ndarray
    noise_sigma: float
    residual_sigma: float
    chi2_per_dof: float
    correlation_area: float
    pixels: int
    stride: int
    inlier_fraction: float
    clipped_fraction: float
    iterations: int
    converged: bool
    moved_px: float
    grid_sigma_px: float
    twin_delta_chi2: float = math.nan
    twin_rotation: np.ndarray | None = field(repr=False, default=None)
    residuals: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0))
    proportions: ProportionCheck | None = field(repr=False, default=None)
    row_shifts: RowShifts | None = field(repr=False, default=None)
    tone_curve: str = 'linear'
    other_curve: PhotometricPose | None = field(repr=False, default=None)

    @property
    def ambiguous(self) -> bool:
        """Tell whether the orientation is a toss-up the covariance does not describe.

        True when the planar ambiguity's other pose explains the pixels nearly as well
        (``twin_delta_chi2`` under 16) and lies outside the covariance's 3 σ (its rotation's
        Mahalanobis distance over χ²₃'s 99.73 % point, 14.16).
        """
        if self.twin_rotation is None or not self.twin_delta_chi2 < _TWIN_DELTA_CHI2:
            return False
        w = log_so3(self.twin_rotation @ self.rotation.T)
        C = self.covariance[3:, 3:]
        try:
            return bool(w @ np.linalg.solve(C, w) > _CHI2_3_3SIGMA)
        except np.linalg.LinAlgError:
            return True

    @property
    def proportions_match(self) -> bool:
        """Tell whether the H seen has the configured marking's proportions.

        False when its measured proportions (:attr:`proportions`) say another marking (see
        :meth:`.proportions.ProportionCheck.mismatch`): its pose would be the wrong size's,
        the range off by the ratio of the markings' sizes. True where they could not be
        measured (the covariance then is singular too).
        """
        return self.proportions is None or not self.proportions.mismatch()

    def is_consistent(self, max_chi2_per_dof: float = 3.0, min_inlier_fraction: float = 0.7,
                      max_grid_sigma_px: float = 0.5, check_proportions: bool = True) -> bool:
        """Tell whether the fit can be trusted.

        Converged, residuals near the noise, the pose pinned, not :attr:`ambiguous`, and
        (``check_proportions``) the marking the configured one (:attr:`proportions_match`).

        Defaults from the rendered benchmark (bench/photometric_benchmark.py).
        """
        return bool(self.converged and self.chi2_per_dof <= max_chi2_per_dof
                    and self.inlier_fraction >= min_inlier_fraction
                    and self.grid_sigma_px <= max_grid_sigma_px and not self.ambiguous
                    and np.all(np.isfinite(self.covariance))
                    and (self.proportions_match or not check_proportions))
