# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Stage 3b, lines: the 8 marker lines through the edge points.

Each set is fitted through one vanishing point (the lines are parallel on the ground).

All fits are closed-form and batched over the lines (grouped sums, 2×2 eigenproblems), not one
small numpy call per line.
"""

from __future__ import annotations

import math

import numpy as np

from .results import EdgeSamples, MarkerLines, Rejection
from ..camera import Camera
from ..lines import grid_from_lines, group_median, grouped_scatter
from ..marker import OUTLINE_SIDE_LINE
from ..small_solvers import svd


#: Marker line (0-3: A1-A4, 4-7: B1-B4) of each outline side.
SIDE_TO_LINE = np.array([(0 if s == 'A' else 4) + i for s, i in OUTLINE_SIDE_LINE])


def fit_lines(points: np.ndarray, labels: np.ndarray, n: int, least: int = 3,
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Total-least-squares lines through labelled points, with two 3-MAD outlier passes.

    Args:
        points: (N, 2); labels: (N,) line index 0..n-1 of each point.
        least: the fewest points a line may rest on (2: exactly through them).

    Returns:
        ((n, 3) lines (a, b, c) with a² + b² = 1, (n,) RMS point-line distances of the points
        each was fitted to, (N,) mask of the points kept), or None if a line has fewer than
        ``least``.
    """
    keep = np.ones(len(points), bool)
    active = np.ones(n, bool)
    for _ in range(2):
        lab = labels[keep]
        p = points[keep]
        cnt, mx, my, sxx, sxy, syy = grouped_scatter(p, lab, n)
        if (cnt < least).any():
            return None
        dx, dy = p[:, 0] - mx[lab], p[:, 1] - my[lab]
        # The normal is the minor axis of the scatter: 90° from the major axis' angle.
        theta = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)
        nx, ny = -np.sin(theta), np.cos(theta)
        d = dx * nx[lab] + dy * ny[lab]
        mad = group_median(np.abs(d), lab, n) * 1.4826 + 0.05
        inlier = np.abs(d) <= 3.0 * mad[lab]
        n_in = np.bincount(lab, inlier, n)
        # A line stops pruning when all its points agree or too few would be left.
        prune = active & (n_in < cnt) & (n_in >= 3)
        if _ == 0:
            rms = np.sqrt(np.bincount(lab, d * d, n) / cnt)
            lines = np.stack([nx, ny, -(nx * mx + ny * my)], axis=1)
        else:
            upd = active
            rms = np.where(upd, np.sqrt(np.bincount(lab, d * d, n) / cnt), rms)
            lines = np.where(upd[:, None], np.stack([nx, ny, -(nx * mx + ny * my)], axis=1),
                             lines)
        drop = np.zeros(len(points), bool)
        drop[np.flatnonzero(keep)[~inlier & prune[lab]]] = True
        keep &= ~drop
        active = prune
        if not active.any():
            break
    return lines, rms, keep


def _set_normalisation(points: np.ndarray, pset: np.ndarray, free: np.ndarray, n_sets: int,
                       line_set: np.ndarray,
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Hartley-normalise each set's points and its free lines (well-conditioned eigenproblems).

    Returns (normalised points, (sets,) scales, (sets, 3, 3) normalisations T, the free lines
    in the normalised frames with unit normals).
    """
    n_pts = np.bincount(pset, minlength=n_sets).astype(float)
    c = np.stack([np.bincount(pset, points[:, 0], n_sets),
                  np.bincount(pset, points[:, 1], n_sets)], axis=1) / n_pts[:, None]
    rel = points - c[pset]
    r2 = np.bincount(pset, np.einsum('ij,ij->i', rel, rel), n_sets) / n_pts
    scale = math.sqrt(2.0) / np.maximum(np.sqrt(r2), 1e-9)                 # (sets,)
    pn = rel * scale[pset, None]
    T = np.zeros((n_sets, 3, 3))
    T[:, 0, 0] = T[:, 1, 1] = scale
    T[:, :2, 2] = -scale[:, None] * c
    T[:, 2, 2] = 1.0
    T_inv = np.zeros((n_sets, 3, 3))
    T_inv[:, 0, 0] = T_inv[:, 1, 1] = 1.0 / scale
    T_inv[:, :2, 2] = c
    T_inv[:, 2, 2] = 1.0
    L = np.einsum('ki,kij->kj', free, T_inv[line_set])    # l' = T^-T l, as rows
    L /= _normal_norms(L)
    return pn, scale, T, L


def fit_concurrent_lines(points: np.ndarray, labels: np.ndarray,
                         free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lines through edge points, the lines of each set of four meeting in one point.

    The lines of set A (or B) are parallel on the ground, so their images are concurrent
    (or parallel: a vanishing point at infinity, which the homogeneous form handles). Fitting
    them together lets the long, well-measured lines fix the direction of short ones (the leg
    ends). The vanishing point is the weighted least-squares point of the free fits, each
    weighted by the inverse variance of its distance to that point; every line is then the
    total-least-squares line through it. Both sets are fitted in the same array operations
    (line k belongs to set k // 4), each in its own Hartley-normalised frame.

    Args:
        points: (N, 2) edge points, ideal pixels; labels: (N,) line 0..n-1 of each (n = 4
            for one set, 8 for A and B).
        free: (n, 3) the lines fitted one by one to the same points.

    Returns:
        ((n, 3) concurrent lines with a² + b² = 1, (n,) their RMS point-line distances (px)).
    """
    n_lines = len(free)
    n_sets = n_lines // 4
    line_set = np.arange(n_lines) // 4
    pset = labels // 4
    pn, scale, T, L = _set_normalisation(points, pset, free, n_sets, line_set)
    cnt = np.bincount(labels, minlength=n_lines).astype(float)
    cent = np.stack([np.bincount(labels, pn[:, 0], n_lines),
                     np.bincount(labels, pn[:, 1], n_lines)], axis=1) / cnt[:, None]
    # Extent of each line's points along it (its lever for the direction).
    Ll = L[labels]
    t = (pn[:, 0] - cent[labels, 0]) * -Ll[:, 1] + (pn[:, 1] - cent[labels, 1]) * Ll[:, 0]
    t_min = np.full(n_lines, np.inf)
    t_max = np.full(n_lines, -np.inf)
    np.minimum.at(t_min, labels, t)
    np.maximum.at(t_max, labels, t)
    extent = np.maximum(t_max - t_min, 1e-6)
    w = np.ones(n_lines)
    v = np.zeros((n_sets, 3))
    for _ in range(2):
        Lw = L * np.sqrt(w)[:, None]
        for k in range(n_sets):
            v[k] = svd(Lw[4 * k:4 * k + 4])[2][-1]
        vl = v[line_set]
        # var(l·v) = σ²/n (offset) + σ² 12/(n L²) |lever|² (direction), σ common to all lines
        lever = vl[:, :2] - cent * vl[:, 2:]
        along = np.abs(lever[:, 0] * -L[:, 1] + lever[:, 1] * L[:, 0])
        var = vl[:, 2] ** 2 / cnt + 12.0 * along ** 2 / (cnt * extent ** 2)
        w = 1.0 / np.maximum(var, 1e-18)
    # Lines through v: l = B x with B spanning v's orthogonal complement.
    B = np.stack([svd(v[k].reshape(1, 3), full=True)[2][1:].T for k in range(n_sets)])
    Bp = B[pset]                                          # (N, 3, 2)
    q = np.einsum('ni,nij->nj', pn, Bp[:, :2]) + Bp[:, 2]  # (N, 2): [x y 1] @ B
    m00 = np.bincount(labels, q[:, 0] * q[:, 0], n_lines)
    m01 = np.bincount(labels, q[:, 0] * q[:, 1], n_lines)
    m11 = np.bincount(labels, q[:, 1] * q[:, 1], n_lines)
    # min xᵀMx subject to xᵀNx = 1 (N: a² + b² of the line): x is the null vector of M - λN
    # for the smallest root λ of det(M - λN) = 0, a quadratic, solved in its stable form (N is
    # singular when the point is at infinity: a vanishing linear term, no Cholesky needed).
    # All lines at once, in closed form.
    N = np.einsum('kji,kjl->kil', B[:, :2], B[:, :2])[line_set]    # (n, 2, 2)
    n00, n01, n11 = N[:, 0, 0], N[:, 0, 1], N[:, 1, 1]
    qa = n00 * n11 - n01 * n01
    qb = -(m00 * n11 + m11 * n00 - 2.0 * m01 * n01)
    qc = m00 * m11 - m01 * m01
    den = -qb + np.sqrt(np.maximum(qb * qb - 4.0 * qa * qc, 0.0))
    lam = np.where(den > 0, 2.0 * qc / np.where(den > 0, den, 1.0), 0.0)
    p00, p01, p11 = m00 - lam * n00, m01 - lam * n01, m11 - lam * n11
    # Null vector from the larger row of the singular 2×2 [[p00, p01], [p01, p11]].
    first = p00 * p00 + p01 * p01 >= p01 * p01 + p11 * p11
    x = np.stack([np.where(first, -p01, p11), np.where(first, p00, -p01)], axis=1)
    ln = np.einsum('kij,kj->ki', B[line_set], x)          # (n, 3) normalized-frame lines
    ln /= _normal_norms(ln)
    lnl = ln[labels]
    d = pn[:, 0] * lnl[:, 0] + pn[:, 1] * lnl[:, 1] + lnl[:, 2]
    rms = np.sqrt(np.bincount(labels, d * d, n_lines) / cnt) / scale[line_set]
    lo = np.einsum('ki,kij->kj', ln, T[line_set])         # back to ideal pixels: Tᵀ l
    lo /= _normal_norms(lo)
    return lo, rms


def _normal_norms(lines: np.ndarray) -> np.ndarray:
    """(N, 1) lengths of the lines' normals (a, b)."""
    return np.sqrt(np.einsum('ij,ij->i', lines[:, :2], lines[:, :2]))[:, None]


def ideal_lines_to_normalized(lines: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 3) lines in ideal pixels to normalized coordinates, a² + b² = 1."""
    # x_ideal = K x_norm  =>  l_norm = Kᵀ l_ideal
    ln = lines @ K
    return ln / _normal_norms(ln)


def lines_from_edges(edges: EdgeSamples, camera: Camera) -> MarkerLines | Rejection:
    """Return the 8 marker lines through a candidate's edge points."""
    labels = SIDE_TO_LINE[edges.side]
    free = fit_lines(edges.points, labels, 8, least=2)
    if free is None:
        return Rejection('lines', 'too_few_points', 'too few edge points on a marker line')
    free_lines, _, kept = free
    lines, rms = fit_concurrent_lines(edges.points[kept], labels[kept], free_lines)
    # A line on two points (a short cross-arm side half under a glint or worn away) takes
    # its direction from its set's vanishing point; its two points say nothing of their own
    # scatter: it gets the others' worst.
    thin = np.bincount(labels[kept], minlength=8) < 3
    if thin.any():
        worst = float(rms[~thin].max()) if not thin.all() else 0.0
        rms = np.where(thin, max(worst, 0.3), rms)
    rms_a, rms_b = rms[:4], rms[4:]
    K = camera.K
    both = ideal_lines_to_normalized(np.concatenate([lines, free_lines]), K)
    na, nb = both[:4], both[4:8]
    try:
        grid = grid_from_lines(na, nb)
    except ArithmeticError:
        return Rejection('lines', 'no_intersection', 'fitted lines do not intersect')
    return MarkerLines(na, nb, both[8:12], both[12:], grid, rms_a, rms_b, edges,
                       bool(thin.any()))
