# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""What an evaluation of the blurred H shares across its pixels, and the corners' terms.

:class:`PoseTerms`: a pose's eight lines, the blur along each (``n = lᵀ M l`` with ``M =
J Σ Jᵀ``) and their derivatives by the pose, and the twelve corners' correlations
(:func:`plane_inverse`: the marker plane from normalized rays).
:class:`CornerTerms`: the corners' correction to the products of strips (see
:mod:`.model`), for the pixels near one.
"""

from __future__ import annotations

import numpy as np

from .gauss import corner_nodes, corner_term
from ..errors import DegenerateGeometryError
from ..pose.model import cross3


def plane_inverse(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """Return G = [r1 r2 t]⁻¹, from normalized rays to marker-plane points over depth.

    Raises:
        DegenerateGeometryError: the camera centre lies in the marker plane (or the pose is not
            finite).
    """
    r1, r2, t = rotation[:, 0], rotation[:, 1], np.asarray(translation, dtype=float)
    # The inverse by cross products: its rows are (r2 × t, t × r1, r1 × r2) / det.
    rows = np.array([cross3(r2, t), cross3(t, r1), cross3(r1, r2)])
    det = float(rows[2] @ t)
    if not np.all(np.isfinite(rows)) or not np.isfinite(det):
        raise DegenerateGeometryError('pose contains NaN or inf')
    if not abs(det) > 1e-9 * max(float(np.sqrt(t @ t)), 1e-12):
        raise DegenerateGeometryError('camera centre in the marker plane: the H is seen edge-on')
    return rows / det


#: The rectangles' twelve corners (the H outline's): (B line, A line, sign). A rectangle
#: blurred is P(a1 <= u1 <= b1, a2 <= u2 <= b2) for two correlated standard normals (the blur
#: along the two sides' normals), which is Φ2(b1, b2) - Φ2(a1, b2) - Φ2(b1, a2) + Φ2(a1, a2)
#: with a = -e_low, b = -e_high of each strip: the sign is + for (high, high) and (low, low).
CORNERS = np.array([(1, 4, 1), (0, 4, -1), (1, 7, -1), (0, 7, 1),      # left leg
                    (3, 4, 1), (2, 4, -1), (3, 7, -1), (2, 7, 1),      # right leg
                    (2, 5, 1), (1, 5, -1), (2, 6, -1), (1, 6, 1)])     # cross arm

#: Beyond this many blur widths from a corner along either side, a corner's term is below
#: 6e-5 of the contrast (0.01 grey levels at a contrast of 150; it is largest where both
#: distances are small).
CORNER_REACH = 3.5

#: The corners' signs in the inclusion-exclusion.
CORNER_SIGN = CORNERS[:, 2].astype(float)


class PoseTerms:
    """What an evaluation's blocks share.

    The lines of a pose, their derivatives, and (for one J_n shared by all pixels) the blur
    along each line and the corners' correlations.
    """

    def __init__(self, model, R: np.ndarray, t: np.ndarray, blur: np.ndarray,
                 jac: np.ndarray, derivatives: bool) -> None:
        self.R, self.blur = R, blur
        self.G = plane_inverse(R, t)
        self.L = L = model.lines(self.G)                             # (8, 3)
        self.L3 = outer3(L[:, :2], L[:, :2])                        # (3, 8)
        self.shared = self._per_pixel(jac) if len(jac) == 1 else None
        # The corners' correlations at the mean J_n (exact when it is shared).
        jac_mean = jac.mean(axis=0)
        m = _sym3((jac_mean @ blur @ jac_mean.T)[None])[0]
        b, a = CORNERS[:, 0], CORNERS[:, 1]
        self.Lba = outer3(L[b, :2], L[a, :2])                       # (3, 12)
        nb, na = m @ self.L3[:, b], m @ self.L3[:, a]
        self.rho_corner = (m @ self.Lba) / np.sqrt(nb * na)
        self.rho_clipped = np.clip(self.rho_corner, -0.999, 0.999)
        self.corner_nodes = corner_nodes(self.rho_clipped)
        if not derivatives:
            return
        dl = _line_derivatives(R, self.G, L)                         # (8, 2, 6)
        self.Qn = _products(L[:, :2], dl, L[:, :2], dl)              # (3, 8, 6): dn = M3 Qn
        # dρ/d[δt, ω] of each corner: d(l_bᵀ M l_a) = dl_bᵀ M l_a + l_bᵀ M dl_a.
        rho, root = self.rho_corner, np.sqrt(nb * na)
        d_num = np.tensordot(m, _products(L[b, :2], dl[b], L[a, :2], dl[a]), 1)
        dn = np.tensordot(m, self.Qn, 1)
        self.drho_pose = d_num / root[:, None] - 0.5 * rho[:, None] * (
            dn[b] / nb[:, None] + dn[a] / na[:, None])
        # ... and by (Σ_uu, Σ_uv, Σ_vv) through M = J Σ Jᵀ (g = Jᵀ l).
        gb, ga = L[b, :2] @ jac_mean, L[a, :2] @ jac_mean
        self.drho_blur = outer3(gb, ga).T / root[:, None] - 0.5 * rho[:, None] * (
            outer3(gb, gb).T / nb[:, None] + outer3(ga, ga).T / na[:, None])

    def dn_pose(self, M3: np.ndarray) -> np.ndarray:
        """(8, 6) d(lᵀ M l)/d[δt, ω] of every line for one shared M (``M3`` (1, 3))."""
        return np.tensordot(M3[0], self.Qn, 1)

    def per_pixel(self, jac: np.ndarray) -> tuple[np.ndarray, ...]:
        """(M3, P3, n, |g|, g) for a block's J_n: the shared ones when J_n is shared."""
        return self.shared if self.shared is not None else self._per_pixel(jac)

    def _per_pixel(self, jac: np.ndarray) -> tuple[np.ndarray, ...]:
        # M = J Σ Jᵀ and P = J Jᵀ as (m00, m01, m11): every line's gᵀ Σ g = lᵀ M l.
        M3 = _sym3(jac @ self.blur @ jac.transpose(0, 2, 1))
        P3 = _sym3(jac @ jac.transpose(0, 2, 1))
        g = np.einsum('nij,ki->nkj', jac, self.L[:, :2])             # (N|1, 8, 2)
        return M3, P3, M3 @ self.L3, np.sqrt(P3 @ self.L3), g


class CornerTerms:
    """The twelve corners' correction to the products of strips, for the pixels near one.

    Each corner's correlation is that of the blur along its two sides' normals,
    ρ = l_bᵀ M l_a / √(n_b n_a) (0 where the sides meet at a right angle in the image). Its
    derivatives are taken at the mean J_n (exact without lens distortion, which changes it
    slowly across the image).
    """

    def __init__(self, e: np.ndarray, cdf: np.ndarray, pdf: np.ndarray, M3: np.ndarray,
                 n: np.ndarray, terms: PoseTerms) -> None:
        N = len(e)
        self.value = 0.0
        self.d_e = 0.0
        self.coef = None
        self.terms = terms
        b, a = CORNERS[:, 0], CORNERS[:, 1]
        near_line = np.abs(e) < CORNER_REACH
        near = near_line[:, b] & near_line[:, a] & (np.abs(terms.rho_corner) > 1e-4)[None, :]
        rows, cols = np.nonzero(near)
        if len(rows) == 0:
            return
        cb, ca = b[cols], a[cols]
        if len(M3) > 1:
            rho = np.clip(np.einsum('ij,ji->i', M3[rows], terms.Lba[:, cols])
                          / np.sqrt(n[rows, cb] * n[rows, ca]), -0.999, 0.999)
            nodes = None
        else:           # one ρ per corner: the quadrature's nodes are the corner's
            rho = terms.rho_clipped[cols]
            nodes = tuple(v[cols] for v in terms.corner_nodes)
        xs, ys = -e[rows, cb], -e[rows, ca]
        # Φ(x) = Φ(-e) = 1 - Φ(e).
        T, dx, dy = corner_term(xs, ys, rho, 1.0 - cdf[rows, cb], 1.0 - cdf[rows, ca],
                                pdf[rows, cb], pdf[rows, ca], nodes)
        s = CORNER_SIGN[cols]
        self.value = np.bincount(rows, s * T, N)
        self.d_e = (np.bincount(rows * 8 + cb, -s * dx, N * 8)
                    + np.bincount(rows * 8 + ca, -s * dy, N * 8)).reshape(N, 8)
        # ∂Φ2/∂ρ is the bivariate normal density.
        c2 = 1.0 - rho * rho
        density = np.exp(-(xs * xs - 2.0 * rho * xs * ys + ys * ys) / (2.0 * c2)) \
            / (2.0 * np.pi * np.sqrt(c2))
        self.coef = np.zeros((N, 12))
        self.coef[rows, cols] = s * density

    def add_rho_derivatives(self, d_pose: np.ndarray, d_blur: np.ndarray) -> None:
        """Add the corners' dependence through ρ to the pose and blur derivatives."""
        if self.coef is not None:
            d_pose += self.coef @ self.terms.drho_pose
            d_blur += self.coef @ self.terms.drho_blur


def _sym3(M: np.ndarray) -> np.ndarray:
    """(N, 3) the entries (m00, m01, m11) of symmetric (N, 2, 2) matrices."""
    return np.column_stack([M[:, 0, 0], M[:, 0, 1], M[:, 1, 1]])


def outer3(p: np.ndarray, r: np.ndarray) -> np.ndarray:
    """(3, K) the coefficients of pᵀ M r on (m00, m01, m11) for rows p, r of (K, 2)."""
    return np.array([p[:, 0] * r[:, 0], p[:, 0] * r[:, 1] + p[:, 1] * r[:, 0],
                     p[:, 1] * r[:, 1]])


def _line_derivatives(R: np.ndarray, G: np.ndarray, L: np.ndarray) -> np.ndarray:
    """(8, 2, 6) d l_12/d[δt, ω] of the eight lines (their normalized-plane normals).

    With c = lᵀ x̃ and l = Gᵀ L_marker: dl = -(lᵀ dHm) G, so dl/dδt_j = -l_j G_3 and
    dl/dω = -(r1 × l) ⊗ G_1 - (r2 × l) ⊗ G_2 (G_i the rows of G).
    """
    dl = np.empty((8, 2, 6))
    dl[:, :, :3] = -G[2, :2][None, :, None] * L[:, None, :]
    r1xl, r2xl = _cross_rows(R[:, 0], L), _cross_rows(R[:, 1], L)
    dl[:, :, 3:] = -(G[0, :2][None, :, None] * r1xl[:, None, :]
                     + G[1, :2][None, :, None] * r2xl[:, None, :])
    return dl


def _cross_rows(v: np.ndarray, L: np.ndarray) -> np.ndarray:
    """(K, 3) v × L_k for every row of L (np.cross's checks cost more on these sizes)."""
    out = np.empty_like(L)
    out[:, 0] = v[1] * L[:, 2] - v[2] * L[:, 1]
    out[:, 1] = v[2] * L[:, 0] - v[0] * L[:, 2]
    out[:, 2] = v[0] * L[:, 1] - v[1] * L[:, 0]
    return out


def _products(p: np.ndarray, dp: np.ndarray, r: np.ndarray, dr: np.ndarray) -> np.ndarray:
    """(3, K, 6) the coefficients of d(pᵀ M r) on (m00, m01, m11) for M fixed.

    p, r: (K, 2) vectors; dp, dr: (K, 2, 6) their derivatives.
    """
    p0, p1, r0, r1 = p[:, 0, None], p[:, 1, None], r[:, 0, None], r[:, 1, None]
    return np.stack([dp[:, 0] * r0 + p0 * dr[:, 0],
                     dp[:, 0] * r1 + p0 * dr[:, 1] + dp[:, 1] * r0 + p1 * dr[:, 0],
                     dp[:, 1] * r1 + p1 * dr[:, 1]])


def contract(u: np.ndarray, M3: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """(N, 6) Σ_k u_k Σ_i M3_i Q_ik for u (N, 8), per-pixel M3 (N|1, 3), per-line Q (3, 8, 6)."""
    if len(M3) == 1:
        return u @ np.tensordot(M3[0], Q, 1)
    return sum(M3[:, i, None] * (u @ Q[i]) for i in range(3))
