# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The blurred H as an image: intensities of the H model and their derivatives.

The H is the union of three disjoint rectangles of the marker plane (two legs, the cross arm),
each the product of two strips between parallel marker lines (the A lines of constant y, the B
lines of constant x). Blur is linear, so the blurred H is the sum of the three blurred
rectangles; a strip between the lines ``lo`` and ``hi`` blurred by a Gaussian is
``Φ(e_lo) - Φ(e_hi)``, where ``e`` is the signed image distance of the pixel to the projected
line over the blur's width along the line's normal (positive toward increasing marker x or y);
a rectangle is the product of its two strips where its projected sides meet at a right angle,
and in general the probability that a correlated pair of normals (the blur along the two
sides' normals) falls between the strips' limits: the product plus a corner term
(:func:`corner_term`) at each of the twelve corners.

Each line's distance is exact in the undistorted (normalized) image: a pixel's ray ``x̃ =
(x, y, 1)`` meets the marker plane at ``G x̃ = (X, Y, 1) / z`` with ``G = [r1 r2 t]⁻¹`` and ``z``
its depth, so ``c = (G x̃)·L`` is the line's equation ``X - x_k`` (or ``Y - y_k``) over the
depth: linear in ``x̃``, a straight line. Its gradient in raw pixels is ``g = J_nᵀ ∇c`` with
``J_n`` the derivative of the normalized coordinates by the raw pixel (lens distortion bends
the lines; locally, over a few blur widths, they are straight), and the blur's width along the
normal is ``√(gᵀ Σ g) / |g|`` for a blur covariance ``Σ`` in raw pixels, so ``e = c / √(gᵀ Σ g)``.

Pose perturbations follow :mod:`helipad_pose.core.pose.model`: ``t <- t + δt``, ``R <- exp(ω) R``
(the rotation vector applied on the camera side), parameters ``[δt, ω]``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
import math

import numpy as np

from .gauss import normal_cdf_pdf
from .terms import contract, CornerTerms, outer3, plane_inverse, PoseTerms
from ..marker import HMarker


#: The marker line each of the eight distances belongs to: B1..B4 (x), then A1..A4 (y).
LINE_NAMES = ('B1', 'B2', 'B3', 'B4', 'A1', 'A2', 'A3', 'A4')

#: Which way a dilation of the H moves each line, in its distance's sign: the legs' outer
#: and inner sides outward, the cross arm's ends with the legs' inner sides (so the three
#: rectangles still only touch), the leg ends and the arm's sides outward.
DILATION_SIGN = np.array([1.0, -1.0, 1.0, -1.0, -1.0, -1.0, 1.0, 1.0])

#: (8, 4) the strips from the lines' Φ: legs in y (A4 - A1), arm in y (A3 - A2), legs in
#: x (B1 - B2 + B3 - B4), arm in x (B2 - B3).
_STRIPS = np.array([[0, 0, 1, 0], [0, 0, -1, 1], [0, 0, 1, -1], [0, 0, -1, 0],
                    [-1, 0, 0, 0], [0, -1, 0, 0], [0, 1, 0, 0], [1, 0, 0, 0]], dtype=float)

#: (4, 8) for each line, the strip that multiplies its own (the H is legs_y legs_x +
#: arm_y arm_x), signed + for a strip's low line and - for its high one; B2 and B3 bound
#: both a leg and the arm.
_OTHER_STRIP = np.array([[1, -1, 1, -1, 0, 0, 0, 0], [0, 1, -1, 0, 0, 0, 0, 0],
                         [0, 0, 0, 0, -1, 0, 0, 1], [0, 0, 0, 0, 0, -1, 1, 0]], dtype=float)

#: Pixels evaluated at once (see :meth:`HModel.evaluate`).
_CHUNK = 1024


@dataclass(frozen=True)
class Pixels:
    """The pixels a fit reads, with what the model needs of each.

    Attributes:
        uv: (N, 2) raw-image pixel coordinates.
        xy: (N, 2) their undistorted normalized coordinates.
        jac: (N, 2, 2) or (1, 2, 2): d(x, y)/d(u, v) at each pixel (one for all without lens
            distortion).
        values: (N,) the image's grey levels there.
        clip: (N,) +1 where the image is clipped at its saturation, -1 at its black level,
            0 elsewhere (None: nowhere).
        tone: the camera's tone curve: the model's light is compared with ``values``
            through it (:func:`~helipad_pose.core.tone.from_linear`).
    """

    uv: np.ndarray
    xy: np.ndarray
    jac: np.ndarray
    values: np.ndarray
    clip: np.ndarray | None = None
    tone: str = 'linear'

    def __len__(self) -> int:
        return len(self.uv)

    def subset(self, keep: np.ndarray) -> 'Pixels':
        """Return the pixels selected by a boolean mask or an index array."""
        jac = self.jac if len(self.jac) == 1 else self.jac[keep]
        clip = None if self.clip is None else self.clip[keep]
        return Pixels(self.uv[keep], self.xy[keep], jac, self.values[keep], clip, self.tone)


@dataclass(frozen=True)
class Evaluation:
    """The H model at a set of pixels for one pose and blur.

    Attributes:
        h: (N,) the blurred H indicator, 0 (background) .. 1 (inside the H).
        in_front: (N,) the pixel's ray meets the marker plane in front of the camera.
        distance: (N, 8) signed distances to the eight lines (:data:`LINE_NAMES`), blur widths.
        d_pose: (N, 6) dh/d[δt, ω], or None when not asked for.
        d_blur: (N, 3) dh/d(Σ_uu, Σ_uv, Σ_vv), or None.
        d_dilation: (N,) dh/d(dilation), or None.
        ring: (N,) the blurred ring around the H (:mod:`.surround`), when one is modelled.
        slope: (N, 8) dh/dc_k, the H's change by each line's equation c_k (normalized
            coordinates over depth), or None; spread: (N, 8) dh/dn_k, by each line's blur
            variance n_k = lᵀ M l; inv_depth: (N,) 1 / depth of each pixel's ray on the plane
            (the model's q_3). What :meth:`HModel.local_jacobian` makes of them.
    """

    h: np.ndarray
    in_front: np.ndarray
    distance: np.ndarray
    d_pose: np.ndarray | None
    d_blur: np.ndarray | None
    d_dilation: np.ndarray | None
    ring: np.ndarray | None = None
    slope: np.ndarray | None = None
    spread: np.ndarray | None = None
    inv_depth: np.ndarray | None = None


def eigenvalues_2x2(m: np.ndarray) -> tuple[float, float]:
    """Return the (smaller, larger) eigenvalue of a symmetric 2x2 matrix, in closed form."""
    a, b, c = float(m[0, 0]), float(m[0, 1]), float(m[1, 1])
    mid, half = 0.5 * (a + c), math.hypot(0.5 * (a - c), b)
    return mid - half, mid + half


class HModel:
    """Intensities of a blurred H of the given dimensions (see the module docstring).

    Args:
        marker: the H's dimensions, metres.
    """

    def __init__(self, marker: HMarker) -> None:
        self.marker = marker
        # Marker coordinate of each line: x of B1..B4, y of A1..A4.
        self.coords = np.concatenate([marker.line_x, marker.line_y])
        # Which row of G x̃ each line's equation uses: X (row 0) for B, Y (row 1) for A.
        self.axis = np.array([0, 0, 0, 0, 1, 1, 1, 1])
        is_b = (self.axis == 0).astype(float)
        # (8, 3): a weighted sum over the lines of (B lines, A lines, -coordinate).
        self._sums = np.column_stack([is_b, 1.0 - is_b, -self.coords])

    def reshaped(self, width: float, stroke: float, crossbar: float) -> 'HModel':
        """Return this model for an H of its height with other sizes (metres), unchecked."""
        other = copy.copy(self)
        h = self.marker.height
        other.coords = np.array([-width / 2, -width / 2 + stroke, width / 2 - stroke, width / 2,
                                 -h / 2, -crossbar / 2, crossbar / 2, h / 2])
        other._sums = np.column_stack([self._sums[:, :2], -other.coords])
        return other

    def lines(self, G: np.ndarray) -> np.ndarray:
        """(8, 3) the lines' homogeneous coefficients in normalized coordinates (c = l·x̃)."""
        return G[self.axis] - self.coords[:, None] * G[2][None, :]

    def evaluate(self, rotation: np.ndarray, translation: np.ndarray, blur: np.ndarray,
                 pixels: Pixels, derivatives: bool = True, dilation: float = 0.0,
                 corners: bool = True) -> Evaluation:
        """Return the blurred H at ``pixels`` for a pose and a blur covariance.

        Args:
            rotation, translation: ``camera_R_marker``, ``camera_t_marker`` (metres).
            blur: (2, 2) the total blur covariance in raw pixels² (optics, motion and the
                pixel's own area), symmetric positive definite.
            pixels: where to evaluate.
            derivatives: also return the derivatives by the pose, the blur and the dilation.
            dilation: every side of the H moved outward by this many raw pixels (bloom, ink
                spread, a tone curve's shift of a blurred edge; negative: thinner strokes).
            corners: with the corner terms (without: the plain products of strips, enough to
                tell which pixels are near an edge).

        Raises:
            DegenerateGeometryError: a pose that is not finite or sees the plane edge-on.
        """
        terms = PoseTerms(self, rotation, translation, blur, pixels.jac, derivatives)
        N = len(pixels)
        if N <= _CHUNK:
            return self._evaluate(terms, pixels, derivatives, dilation, corners)
        # In blocks of equal size: numpy's temporaries for more pixels come from fresh pages
        # each time, whose first touch costs more than the arithmetic (3-4x on this work).
        edges = np.linspace(0, N, -(-N // _CHUNK) + 1).astype(int)
        parts = [self._evaluate(terms, pixels.subset(slice(a, b)), derivatives, dilation,
                                corners) for a, b in zip(edges[:-1], edges[1:])]
        return Evaluation(*(None if getattr(parts[0], f) is None else
                            np.concatenate([getattr(p, f) for p in parts])
                            for f in ('h', 'in_front', 'distance', 'd_pose', 'd_blur',
                                      'd_dilation', 'ring', 'slope', 'spread', 'inv_depth')))

    def local_jacobian(self, rotation: np.ndarray, translation: np.ndarray, blur: np.ndarray,
                       pixels: Pixels, ev: Evaluation, dilation: float = 0.0
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Return dh by each line's marker coordinate and by the pixels' image position.

        From an evaluation with derivatives at the same pose, blur and pixels: (N, 8) dh/dx_k
        (x_k the line's marker coordinate, :data:`LINE_NAMES`, metres: c_k = q_axis - x_k
        q_3, whose normal and so whose blur width move with it; the corners' correlations
        held, which move with it by a few 1e-4 of the largest), and (N, 2) dh/d(u, v), the
        H's change by the pixel's raw position (the H model read a little further along u
        or v; without the blur width's change across the image, which lens distortion
        alone makes).
        """
        terms = PoseTerms(self, rotation, translation, blur, pixels.jac, False)
        M3, P3, _, g_norm, g = terms.per_pixel(pixels.jac)
        # dl_k/dx_k = -G_3[:2]: dn_k = -2 l_kᵀ M G_3, d|g_k| = -l_kᵀ P G_3 / |g_k|.
        cross = outer3(terms.L[:, :2], np.broadcast_to(terms.G[2, :2], (8, 2)))   # (3, 8)
        dn = -2.0 * (M3 @ cross)
        dg = -(P3 @ cross) / g_norm
        d_lines = ev.slope * (dilation * DILATION_SIGN * dg - ev.inv_depth[:, None]) \
            + ev.spread * dn
        d_uv = ev.slope @ g[0] if len(g) == 1 else np.einsum('nk,nkj->nj', ev.slope, g)
        return d_lines, d_uv

    def near_edges(self, rotation: np.ndarray, translation: np.ndarray, xy: np.ndarray,
                   jac: np.ndarray, width_px: float, dilation: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tell which pixels lie within ``width_px`` of an edge of the H dilated by ``dilation``.

        The H drawn with each edge a linear ramp ``width_px`` wide on both sides (the blurred
        H's shape at a fraction of its cost): the pixels where it is neither 0 nor 1, which
        the H's union of rectangles leaves at its true edges only. Returns (near, in front of
        the camera, (N, 8) the signed distances to the dilated lines in pixels).

        Args:
            rotation: ``camera_R_marker``.
            translation: ``camera_t_marker``, metres.
            xy: (N, 2) the pixels' normalized coordinates.
            jac: (1, 2, 2) d(x, y)/d(u, v), one for all (the geometry is approximate).
            width_px: how far from an edge a pixel is near it.
            dilation: every side of the H moved outward by this many pixels.
        """
        G = plane_inverse(rotation, translation)
        L = self.lines(G)
        g = np.sqrt((L[:, :2] @ jac[0]) ** 2 @ np.ones(2))        # |∇c| in pixels, per line
        d = xy @ (L[:, :2].T / g) + (L[:, 2] / g + dilation * DILATION_SIGN)
        ramp = np.clip(0.5 + d / (2.0 * width_px), 0.0, 1.0)
        strips = ramp @ _STRIPS
        h = strips[:, 0] * strips[:, 2] + strips[:, 1] * strips[:, 3]
        in_front = xy @ G[2, :2] + G[2, 2] > 0
        return in_front & (h > 0.0) & (h < 1.0), in_front, d

    def _evaluate(self, terms: PoseTerms, pixels: Pixels, derivatives: bool,
                  dilation: float, corners: bool) -> Evaluation:
        """:meth:`evaluate` on one block of pixels."""
        G, L = terms.G, terms.L
        q = pixels.xy @ G[:, :2].T + G[:, 2]           # (N, 3): (X, Y, 1) / depth
        in_front = q[:, 2] > 0
        M3, P3, n, g_norm, g = terms.per_pixel(pixels.jac)
        inv_sqrt_n = 1.0 / np.sqrt(n)
        shift = dilation * DILATION_SIGN
        if len(n) == 1:       # one J_n: e = (L x̃ + s δ |g|) / √n is linear in x̃
            e = pixels.xy @ (L[:, :2].T * inv_sqrt_n) + (L[:, 2] + shift * g_norm[0]) \
                * inv_sqrt_n[0]
        else:
            e = (pixels.xy @ L[:, :2].T + L[:, 2] + shift * g_norm) * inv_sqrt_n
        cdf, pdf = normal_cdf_pdf(e)
        # Strips (legs in y: A4..A1, arm in y: A3..A2, legs in x: B1..B2 + B3..B4, arm in x:
        # B2..B3) and the H, their products.
        strips = cdf @ _STRIPS
        h = strips[:, 0] * strips[:, 2] + strips[:, 1] * strips[:, 3]
        if corners:
            corner_terms = CornerTerms(e, cdf, pdf, M3, n, terms)
            h += corner_terms.value
        all_in_front = bool(in_front.all())
        if not all_in_front:
            h[~in_front] = 0.0
        if not derivatives:
            return Evaluation(h, in_front, e, None, None, None)
        # dh/de for each line: + pdf · (the other strip) for a strip's low line, - for its high.
        dh_de = pdf * (strips @ _OTHER_STRIP)
        if corners:
            dh_de += corner_terms.d_e
        if not all_in_front:
            dh_de[~in_front] = 0.0
        # e = (c + s δ |g|) / √n: de = (dc + s δ d|g|) / √n - e dn / (2 n).
        w = dh_de * inv_sqrt_n
        d_pose = self._through_c(terms.R, G, q, w)
        u = -0.5 * w * e * inv_sqrt_n
        if len(n) == 1:
            d_pose += u @ terms.dn_pose(M3)                         # Σ_k u_k dn_k
            if dilation:
                d_pose += w @ (terms.dn_pose(P3) * (shift / (2.0 * g_norm[0]))[:, None])
        else:
            d_pose += contract(u, M3, terms.Qn)
            if dilation:
                d_pose += contract(w * shift / (2.0 * g_norm), P3, terms.Qn)   # ... d|g_k|
        # dn/dΣ = (g_u², 2 g_u g_v, g_v²) with g = Jᵀ l.
        gg = np.stack([g[..., 0] ** 2, 2.0 * g[..., 0] * g[..., 1], g[..., 1] ** 2], axis=-1)
        if len(gg) == 1:
            d_blur = u @ gg[0]
            d_dilation = w @ (DILATION_SIGN * g_norm[0])
        else:
            d_blur = np.einsum('nk,nkb->nb', u, gg)
            d_dilation = (w * DILATION_SIGN * g_norm).sum(axis=1)
        if corners:
            corner_terms.add_rho_derivatives(d_pose, d_blur)
        if not all_in_front:
            d_pose[~in_front] = 0.0
        return Evaluation(h, in_front, e, d_pose, d_blur, d_dilation, None, w, u, q[:, 2])

    def _through_c(self, R: np.ndarray, G: np.ndarray, q: np.ndarray, w: np.ndarray
                   ) -> np.ndarray:
        """(N, 6) Σ_k w_k dc_k/d[δt, ω] for the eight line equations c_k = q_axis - x_k q_3.

        dq = -G (dHm q) with dHm = [ω × r1, ω × r2, δt]: dq/dδt = -q_3 G, dq/dω = G [m]×
        with m = r1 q_1 + r2 q_2. With v = W G, W = (Σ_B w, Σ_A w, -Σ w x): -q_3 v and v × m.
        """
        v = (w @ self._sums) @ G
        m = q[:, :2] @ R[:, :2].T
        out = np.empty((len(q), 6))
        np.multiply(-q[:, 2:3], v, out=out[:, :3])
        out[:, 3] = v[:, 1] * m[:, 2] - v[:, 2] * m[:, 1]
        out[:, 4] = v[:, 2] * m[:, 0] - v[:, 0] * m[:, 2]
        out[:, 5] = v[:, 0] * m[:, 1] - v[:, 1] * m[:, 0]
        return out
