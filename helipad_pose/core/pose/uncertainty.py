# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""How well the measured lines determine the pose: their noise, the fit's χ², the covariance.

A pose is only as good as the eight lines it rests on. Each measured line has an offset and a
direction, each with a standard deviation from its own edge points: the scatter of the points
about it (``rms``) over the independent points it rests on (edge profiles closer than the
edge's blur width are not independent), plus a systematic part (an edge's position depends on
the blur, the tone curve and clipping: the growth the cross ratios measured, which was
corrected for but only as well as it was measured, and a floor). The pose predicts every line;
the differences, in units of their standard deviations, give a χ² with 2 · lines - 6 degrees
of freedom, and the pose covariance is the inverse of the information the lines give
(Jᵀ W J)⁻¹, inflated by the reduced χ² where the lines disagree more than their noise says.

Frames: lines in ideal pixels (through K alone); the covariance is [x y z rx ry rz] in the
camera optical frame (metres, radians; rotation as a small rotation vector applied on the
camera side, ``R <- exp(ω) R``), as :attr:`PoseEstimate.covariance`.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from .model import marker_lines
from ..errors import DegenerateGeometryError
from ..frames import exp_so3, rotation_angle
from ..lines import group_median
from ..marker import HALF_TURN, HMarker
from ..small_solvers import inv, solve


@dataclass(frozen=True)
class LineEvidence:
    """What each of the 8 measured marker lines (A1-A4, B1-B4) rests on, ideal pixels.

    Attributes:
        lines: (8, 3) the lines (a² + b² = 1), as the pose was fitted to them.
        count: (8,) edge points on each. extent: (8,) their extent along it.
        centroid: (8, 2) their centre. rms: (8,) their scatter about it.
        measured: (8,) whether the line was measured (a partial view leaves some out).
        edge_width_px: the edges' 10-90 % width (blur): nearer profiles are not independent.
        systematic_px: (8,) the systematic uncertainty of each line's position (growth).
        points: (N, 2) the edge points counted, labels: (N,) their line, distance: (N,)
            their signed distance from it (ideal pixels), for :func:`row_bend_chi2`.
    """

    lines: np.ndarray
    count: np.ndarray
    extent: np.ndarray
    centroid: np.ndarray
    rms: np.ndarray
    measured: np.ndarray
    edge_width_px: float
    systematic_px: np.ndarray
    points: np.ndarray | None = None
    labels: np.ndarray | None = None
    distance: np.ndarray | None = None


@dataclass(frozen=True)
class PoseUncertainty:
    """The lines' verdict on a pose.

    Attributes:
        covariance: (6, 6) [x y z rx ry rz], camera frame (metres, radians).
        chi2: the lines' squared differences from the pose's, in their own units; dof: its
            degrees of freedom (2 · lines measured - 6); twin_chi2: how much worse the
            planar ambiguity's other minimum fits them (None: there is none).
    """

    covariance: np.ndarray
    chi2: float
    dof: int
    twin_chi2: float | None = None

    @property
    def reduced_chi2(self) -> float:
        """χ² per degree of freedom (1 where there are none)."""
        return self.chi2 / self.dof if self.dof > 0 else 1.0


#: When the pose is refined photometrically (:meth:`~helipad_pose.core.estimator.Estimator.
#: finalize`): ``auto`` (small H's, and wherever the lines alone are refused), ``always``, ``off``.
PHOTOMETRIC_MODES = ('auto', 'always', 'off')


@dataclass(frozen=True)
class PoseGate:
    """When a pose may be published: consistent with its noise and well determined.

    Attributes:
        max_reduced_chi2: the lines' χ² per degree of freedom must stay under this. Real optics
            and paint leave the lines a few times further from a rigid H than their noise
            alone (a calibration a little off, a sheet not quite flat): the covariance is
            inflated by the reduced χ² for that, and a gross misfit (a line measured on the
            wrong edge) is refused.
        max_orientation_sigma_deg: the largest 1-sigma orientation uncertainty, degrees (3
            sigmas at 5°: a pose published is within 5° of the truth).
        max_position_sigma: the largest 1-sigma position uncertainty, fraction of the range.
        min_twin_chi2: the planar ambiguity's other minimum must fit worse by this much χ²
            (16: four sigmas), or the orientation is not determined.
    """

    max_reduced_chi2: float = 25.0
    max_orientation_sigma_deg: float = 5.0 / 3.0
    max_position_sigma: float = 0.05 / 3.0
    min_twin_chi2: float = 16.0

    def __post_init__(self) -> None:
        for name in ('max_reduced_chi2', 'max_orientation_sigma_deg', 'max_position_sigma',
                     'min_twin_chi2'):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f'{name} must be finite and > 0, got {v}')

    def judge(self, fit: 'PoseUncertainty', translation: np.ndarray) -> str:
        """Return why a pose with this uncertainty may not be published, or ''."""
        if fit.reduced_chi2 > self.max_reduced_chi2:
            return (f'lines inconsistent with a rigid H: chi2 {fit.chi2:.1f} over {fit.dof} '
                    f'dof, {fit.reduced_chi2:.1f} per dof > {self.max_reduced_chi2:.0f}')
        if fit.twin_chi2 is not None and fit.twin_chi2 < self.min_twin_chi2:
            return (f'orientation ambiguous: the mirror pose fits within chi2 '
                    f'{fit.twin_chi2:.1f} (< {self.min_twin_chi2:.0f})')
        rot, pos = uncertainty_deg_and_fraction(fit.covariance, translation)
        if rot > self.max_orientation_sigma_deg:
            return (f'orientation uncertain: sigma {rot:.2f} deg > '
                    f'{self.max_orientation_sigma_deg:.2f} deg')
        if pos > self.max_position_sigma:
            return (f'position uncertain: sigma {100 * pos:.2f} % of range > '
                    f'{100 * self.max_position_sigma:.2f} %')
        return ''


#: Least systematic uncertainty of an edge line's position, ideal pixels (sub-pixel edge
#: location is no better than this on real optics: aliasing, lens, demosaicking), and its
#: growth with the H's extent in the image (per pixel of extent).
SYSTEMATIC_FLOOR_PX = 0.02
SYSTEMATIC_PER_SPAN = 2e-4


def systematic_px(growth: tuple[float, float], growth_sigma: tuple[float, float],
                  widths: tuple[float, float], strokes_px: tuple[float, float],
                  span_px: float, fraction: float = 0.25) -> np.ndarray:
    """Return (8,) systematic position uncertainties of A1-A4, B1-B4, ideal pixels.

    The growth corrected for is uncertain by its own noise and, since it is not quite the same
    on every edge (the surroundings differ), by ``fraction`` of itself; and a stroke not much
    wider than the blur never shows its full level, which moves its halfway crossings by up to
    about a tenth of width² / stroke (``widths``: the sets' 10-90 % edge widths;
    ``strokes_px``: the strokes across each set's lines, the cross arm's for A, the legs' for
    B). The floor grows with the H's extent ``span_px``: the lens model's residual and the
    marking's own flatness and straightness are a fraction of its size.
    """
    out = np.empty(8)
    floor = SYSTEMATIC_FLOOR_PX + SYSTEMATIC_PER_SPAN * span_px
    for k in range(2):
        thin = 0.1 * widths[k] ** 2 / max(strokes_px[k], 1.0)
        out[4 * k:4 * k + 4] = math.sqrt(
            (floor + fraction * abs(growth[k])) ** 2 + growth_sigma[k] ** 2 + thin ** 2)
    return out


def evidence_from_points(lines_ideal: np.ndarray, points: np.ndarray, labels: np.ndarray,
                         edge_width_px: float, systematic: np.ndarray,
                         measured: np.ndarray | None = None) -> LineEvidence:
    """Return the evidence of 8 lines (ideal px) from the edge points each was fitted to.

    Points farther than three robust sigmas (+0.05 px) from their line are not counted (the
    fits left them out too).

    Args:
        lines_ideal: (8, 3) the lines, ideal pixels.
        points: (N, 2) edge points, ideal pixels.
        labels: (N,) their line, 0-7.
        edge_width_px: the edges' blur width, pixels.
        systematic: (8,) the lines' systematic uncertainties, see :func:`systematic_px`.
        measured: (8,) which lines count (default: those with 3 points or more).
    """
    ln = lines_ideal / np.hypot(lines_ideal[:, 0], lines_ideal[:, 1])[:, None]
    d = np.einsum('ij,ij->i', ln[labels, :2], points) + ln[labels, 2]
    ad = np.abs(d)
    # Robust scale per line (median absolute distance), then the points within 3 of it.
    med = np.nan_to_num(group_median(ad, labels, 8))
    keep = ad <= 3.0 * 1.4826 * med[labels] + 0.05
    lab, p, dk = labels[keep], points[keep], d[keep]
    count = np.bincount(lab, minlength=8).astype(float)
    safe = np.maximum(count, 1.0)
    centroid = np.stack([np.bincount(lab, p[:, 0], 8), np.bincount(lab, p[:, 1], 8)],
                        axis=1) / safe[:, None]
    rms = np.sqrt(np.bincount(lab, dk * dk, 8) / safe)
    along = p[:, 0] * -ln[lab, 1] + p[:, 1] * ln[lab, 0]
    hi = np.full(8, -np.inf)
    lo = np.full(8, np.inf)
    np.maximum.at(hi, lab, along)
    np.minimum.at(lo, lab, along)
    extent = np.where(count > 0, hi - lo, 0.0)
    if measured is None:
        measured = count >= 3
    return LineEvidence(ln, count, extent, centroid, rms,
                        np.asarray(measured, bool) & (count >= 2), float(edge_width_px),
                        np.asarray(systematic, float), p, lab, dk)


#: The rows' shifts the bend test looks for: du(ṽ) by ṽ², ṽ³ and dv(ṽ) by ṽ² (axis, power).
_BEND_TERMS = ((0, 2), (0, 3), (1, 2))

#: The bend test beyond which an H of any size is refined photometrically for its rows: 17-50
#: at most on unwobbled condition frames (a leg or a worn edge more: only the fit's time),
#: 100-13 000 on 7 of the 14 lines-only poses of wobbled ones.
ROW_BEND_CHI2 = 100.0


def row_bend_chi2(ev: LineEvidence) -> float:
    """Return how much better the edge points fit with the image rows bent across the H, Δχ².

    A rolling shutter on a vibrating camera shifts each image row by du(v), dv(v): every
    line is bent alike, by its normal's share of the shift. A shift linear in v (a shear) only
    tilts and moves each line, which the lines alone cannot tell from a pose (the photometric
    fit's row shifts measure it, :mod:`~helipad_pose.core.photometric.rows`); its bends can be
    seen. The points of each measured line (ideal pixels) are fitted by the line's own offset
    and tilt, then with shifts du ~ ṽ², ṽ³ and dv ~ ṽ² common to all lines as well (ṽ: the
    row over half the points' rows); the decrease of the residuals is returned in units of
    their variance over the independent points (profiles closer than a quarter of the edge
    width share noise). Lens distortion left in the image bends lines too (it only asks for
    the photometric fit, whose row shifts decide). 0 without points to test.
    """
    if ev.points is None:
        return 0.0
    use = ev.measured[ev.labels]
    lab, p, d = ev.labels[use], ev.points[use], ev.distance[use]
    ids = np.flatnonzero(ev.measured)
    if len(ids) < 3 or len(d) < 3 * len(ids) + 8:
        return 0.0
    ln = ev.lines
    v = p[:, 1]
    half = max(0.5 * float(np.ptp(v)), 1.0)
    vt = (v - 0.5 * (v.max() + v.min())) / half
    s = (p[:, 0] * -ln[lab, 1] + p[:, 1] * ln[lab, 0]) / half
    bend = np.column_stack([ln[lab, axis] * vt ** power for axis, power in _BEND_TERMS])
    # Each line's own offset and tilt projected out of the distances and the bends, line by
    # line (a straight-line fit against the position along it, in closed form).
    cols = np.column_stack([d, bend])
    n = np.bincount(lab, minlength=8).astype(float)
    safe = np.maximum(n, 1.0)
    s_c = s - (np.bincount(lab, s, 8) / safe)[lab]
    ss = np.maximum(np.bincount(lab, s_c * s_c, 8), 1e-12)
    for j in range(cols.shape[1]):
        c = cols[:, j] - (np.bincount(lab, cols[:, j], 8) / safe)[lab]
        cols[:, j] = c - s_c * (np.bincount(lab, s_c * c, 8) / ss)[lab]
    r, B = cols[:, 0], cols[:, 1:]
    coef = solve(B.T @ B, B.T @ r)
    if coef is None:
        return 0.0
    explained = float(coef @ (B.T @ r))
    dof = len(d) - 2 * len(ids) - B.shape[1]
    variance = (float(r @ r) - explained) / dof
    if not variance > 0.0:
        return 0.0
    spacing = max(1.0, 0.25 * ev.edge_width_px)
    n_eff = np.clip(np.maximum(ev.extent[ids], 1.0) / spacing, 2.0, np.maximum(n[ids], 2.0))
    return explained / variance * float(n_eff.sum() / n[ids].sum())


def line_sigmas(ev: LineEvidence) -> tuple[np.ndarray, np.ndarray]:
    """Return each line's offset (ideal px, at its centroid) and direction (radians) sigma."""
    # Edge profiles about a pixel apart are independent where the noise is (per pixel).
    spacing = max(1.0, 0.25 * ev.edge_width_px)
    extent = np.maximum(ev.extent, 1.0)
    n_eff = np.clip(extent / spacing, 2.0, np.maximum(ev.count, 2.0))
    var_off = ev.rms ** 2 / n_eff
    var_ang = 12.0 * ev.rms ** 2 / (n_eff * extent ** 2)
    # A systematic shift of the edges at the line's two ends tilts it by about 2 s / extent.
    sys2 = ev.systematic_px ** 2
    return np.sqrt(var_off + sys2), np.sqrt(var_ang + 2.0 * sys2 / extent ** 2)


def _residuals(R: np.ndarray, t: np.ndarray, K_inv: np.ndarray, marker: HMarker,
               ev: LineEvidence, points: np.ndarray) -> np.ndarray:
    """(8, 2) offset (px) and angle (rad) of each measured line from the pose's."""
    la, lb = marker_lines(marker, R, t)
    pred = np.concatenate([la, lb]) @ K_inv            # to ideal pixels: K^-T l (rows)
    pred /= np.hypot(pred[:, 0], pred[:, 1])[:, None]
    off = np.einsum('ij,ij->i', pred[:, :2], points) + pred[:, 2]
    m = ev.lines
    # The angle between the normals, either way round (a line's normal has no sign).
    s = np.sign(np.einsum('ij,ij->i', pred[:, :2], m[:, :2]))
    s[s == 0] = 1.0
    ang = np.arctan2(s * (pred[:, 0] * m[:, 1] - pred[:, 1] * m[:, 0]),
                     s * np.einsum('ij,ij->i', pred[:, :2], m[:, :2]))
    return np.stack([off, ang], axis=1)


def _nearest_points(ev: LineEvidence) -> np.ndarray:
    """Each measured line's point nearest its edge points' centre (ideal pixels).

    (The line may have been moved by the growth correction.)
    """
    m = ev.lines
    return ev.centroid - (np.einsum('ij,ij->i', m[:, :2], ev.centroid) + m[:, 2])[:, None] \
        * m[:, :2]


def lines_chi2(rotation: np.ndarray, translation: np.ndarray, K: np.ndarray,
               marker: HMarker, ev: LineEvidence) -> float:
    """Return the χ² of the measured lines against a pose (see :func:`assess_pose`)."""
    use = np.asarray(ev.measured, bool)
    r = _residuals(np.asarray(rotation, float), np.asarray(translation, float),
                   np.linalg.inv(K), marker, ev, _nearest_points(ev))
    s_off, s_ang = line_sigmas(ev)
    z = (r / np.stack([s_off, s_ang], axis=1))[use]
    return float((z * z).sum())


def assess_pose(rotation: np.ndarray, translation: np.ndarray, K: np.ndarray,
                marker: HMarker, ev: LineEvidence) -> PoseUncertainty:
    """Return the χ² of the measured lines against a pose, and the pose's covariance.

    Raises:
        DegenerateGeometryError: fewer than three measured lines, or lines that do not fix the
            pose (singular information).
    """
    use = np.asarray(ev.measured, bool)
    if use.sum() < 3:
        raise DegenerateGeometryError('fewer than 3 lines to assess the pose with')
    K_inv = np.linalg.inv(K)
    points = _nearest_points(ev)
    R = np.asarray(rotation, float)
    t = np.asarray(translation, float)
    r0 = _residuals(R, t, K_inv, marker, ev, points)
    s_off, s_ang = line_sigmas(ev)
    sig = np.stack([s_off, s_ang], axis=1)
    z = (r0 / sig)[use]
    chi2 = float((z * z).sum())
    dof = 2 * int(use.sum()) - 6
    # The information the lines give about the pose: a numerical Jacobian (6 small moves).
    eps_t = 1e-6 * max(float(np.linalg.norm(t)), 1e-3)
    J = np.empty((8, 2, 6))
    for j in range(3):
        dt = np.zeros(3)
        dt[j] = eps_t
        J[:, :, j] = (_residuals(R, t + dt, K_inv, marker, ev, points) - r0) / eps_t
        dw = np.zeros(3)
        dw[j] = 1e-6
        J[:, :, 3 + j] = (_residuals(exp_so3(dw) @ R, t, K_inv, marker, ev, points) - r0) \
            / 1e-6
    Jw = (J / sig[:, :, None])[use].reshape(-1, 6)
    info_inv = inv(Jw.T @ Jw)
    if info_inv is None or not np.all(np.isfinite(info_inv)):
        raise DegenerateGeometryError('the measured lines do not fix the pose')
    scale = max(1.0, chi2 / dof) if dof > 0 else 1.0
    return PoseUncertainty(scale * info_inv, chi2, dof)


def uncertainty_deg_and_fraction(covariance: np.ndarray, translation: np.ndarray,
                                 ) -> tuple[float, float]:
    """Return the largest 1-sigma orientation (degrees) and position (fraction of range)."""
    rng = max(float(np.linalg.norm(translation)), 1e-9)
    pos = math.sqrt(max(float(np.linalg.eigvalsh(covariance[:3, :3]).max()), 0.0)) / rng
    rot = math.degrees(math.sqrt(max(float(np.linalg.eigvalsh(covariance[3:, 3:]).max()), 0.0)))
    return rot, pos


#: The photometric fit's residual variance over the image noise must stay under this. Texture
#: in the band, a painted ring near a small H, a shadow's or a leg's edge leave it at 1-3 on
#: the right pose (90th percentile 2-9 over the benchmark's conditions); a fit gone wrong
#: under a shadow or a glint ends at 3-30, and the rest are left to its covariance.
MAX_PHOTOMETRIC_CHI2 = 8.0


def blur_guess(edge_width_px: float) -> float:
    """Return the Gaussian blur sigma (pixels) a 10-90 % edge width suggests (width / 2.56).

    The pixel's own area widens an edge too; a guess, clamped to 0.3-6 px.
    """
    return float(np.clip(edge_width_px / 2.56, 0.3, 6.0)) if edge_width_px > 0 else 1.0


def photometric_verdict(photo, gate: PoseGate, prior: np.ndarray | None) -> tuple[str, bool]:
    """Return why a photometric fit may not be published ('' if it may), and if it measured H.

    The pixels must agree with it (converged, residuals near the noise, most pixels inliers,
    the grid pinned; see :class:`~helipad_pose.core.photometric.PhotometricPose`), its
    orientation must not be a toss-up with the planar ambiguity's twin (:attr:`ambiguous`)
    unless ``prior`` (a track's prediction) is clearly the fit's, and its covariance must
    pass ``gate``'s limits (a fit refused for these alone measured the H).
    """
    problems = []
    if not photo.converged:
        problems.append('not converged')
    if not photo.chi2_per_dof <= MAX_PHOTOMETRIC_CHI2:
        problems.append(f'chi2/dof {photo.chi2_per_dof:.2f} > {MAX_PHOTOMETRIC_CHI2:.1f}')
    if not photo.inlier_fraction >= MIN_PHOTOMETRIC_INLIERS:
        problems.append(f'inliers {photo.inlier_fraction:.2f} < {MIN_PHOTOMETRIC_INLIERS:.2f}')
    if not photo.grid_sigma_px <= MAX_PHOTOMETRIC_GRID_SIGMA_PX:
        problems.append(f'grid sigma {photo.grid_sigma_px:.2f} px')
    if not np.all(np.isfinite(photo.covariance)):
        problems.append('no covariance')
    if not photo.proportions_match:
        problems.append("not the configured marking's proportions")
    if photo.ambiguous and not _prior_decides(photo.rotation, photo.twin_rotation, prior):
        problems.append("orientation ambiguous (the planar pose's mirror fits as well)")
    if problems:
        return 'pixels disagree: ' + ', '.join(problems), False
    rot, pos = uncertainty_deg_and_fraction(photometric_covariance(photo), photo.translation)
    if rot > gate.max_orientation_sigma_deg:
        return (f'orientation uncertain: sigma {rot:.2f} deg > '
                f'{gate.max_orientation_sigma_deg:.2f}'), True
    if pos > gate.max_position_sigma:
        return (f'position uncertain: sigma {100 * pos:.2f} % of range > '
                f'{100 * gate.max_position_sigma:.2f} %'), True
    return '', True


def photometric_covariance(photo) -> np.ndarray:
    """Return the photometric fit's covariance, scaled where the pixels fit worse than noise.

    A residual variance χ²/dof times the noise's means the model leaves something out (a
    shadow's edge across the H, bloom, a real pad's texture): the covariance is scaled by that
    factor, as a least-squares fit's is by its reduced χ² when the noise level is in doubt.
    (Scaling the standard deviations by it instead refused 7 of the 25 real photographs found.)
    """
    return photo.covariance * max(1.0, float(photo.chi2_per_dof))


#: The photometric fit's inliers (non-zero Tukey weight) must be at least this share of the
#: pixels it read, and the grid points it implies pinned within this, pixels (1 sigma).
MIN_PHOTOMETRIC_INLIERS = 0.7
MAX_PHOTOMETRIC_GRID_SIGMA_PX = 0.5


def _prior_decides(rotation: np.ndarray, twin: np.ndarray | None,
                   prior: np.ndarray | None) -> bool:
    """Tell whether a prior rotation is the fit's, not its twin's (modulo the half turn).

    Within half the two's separation of the fit, and nearer it than the twin.
    """
    if prior is None or twin is None:
        return False

    def angle(a: np.ndarray, b: np.ndarray) -> float:
        return min(rotation_angle(a.T @ b), rotation_angle((a @ HALF_TURN).T @ b))
    split = angle(rotation, twin)
    near, far = angle(rotation, prior), angle(twin, prior)
    return near < 0.5 * split and near < far
