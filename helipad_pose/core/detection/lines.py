# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Stage 3b, lines: the 8 marker lines through the edge points, each set through one
vanishing point (the lines are parallel on the ground)."""

from __future__ import annotations

import numpy as np

from ..camera import Camera
from ..lines import fit_line, grid_from_lines
from ..marker import OUTLINE_SIDE_LINE
from .config import DetectorConfig
from .edges import edge_points
from .results import MarkerLines, Rejection


def fit_concurrent_lines(point_sets: list[np.ndarray],
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """Lines through edge points, constrained to meet in one (vanishing) point.

    The lines of set A (or B) are parallel on the ground, so their images are concurrent
    (or parallel: a vanishing point at infinity, which the homogeneous form handles). Fitting
    them together lets the long, well-measured lines fix the direction of short ones (the leg
    ends). The vanishing point is the weighted least-squares point of the free fits, each
    weighted by the inverse variance of its distance to that point; every line is then the
    total-least-squares line through it.

    Args:
        point_sets: four (N_k, 2) arrays of edge points, ideal pixels.

    Returns:
        ((4, 3) concurrent lines with a² + b² = 1, (4,) their RMS point-line distances (px),
        (4, 3) the unconstrained per-line fits), or None if a line has too few points.
    """
    free, kept = [], []
    for pts in point_sets:
        fit = fit_line(pts)
        if fit is None:
            return None
        free.append(fit[0])
        kept.append(fit[2])
    # Hartley normalisation keeps the small eigenproblems well conditioned.
    allp = np.vstack(kept)
    c = allp.mean(axis=0)
    scale = np.sqrt(2.0) / max(float(np.sqrt(np.mean(np.sum((allp - c) ** 2, axis=1)))), 1e-9)
    T = np.array([[scale, 0.0, -scale * c[0]], [0.0, scale, -scale * c[1]], [0.0, 0.0, 1.0]])
    Tinv_t = np.linalg.inv(T).T
    P = [np.column_stack([(p - c) * scale, np.ones(len(p))]) for p in kept]
    L = np.array([Tinv_t @ ln for ln in free])
    L /= np.linalg.norm(L[:, :2], axis=1, keepdims=True)
    cent = np.array([p[:, :2].mean(axis=0) for p in P])
    n_pts = np.array([len(p) for p in P], dtype=float)
    extent = np.array([max(float(np.ptp((p[:, :2] - m) @ np.array([-ln[1], ln[0]]))), 1e-6)
                       for p, m, ln in zip(P, cent, L)])
    w = np.ones(4)
    v = np.zeros(3)
    for _ in range(2):
        _, _, vt = np.linalg.svd(L * np.sqrt(w)[:, None])
        v = vt[-1]
        # var(l·v) = σ²/n (offset) + σ² 12/(n L²) |lever|² (direction), σ common to all lines
        lever = v[None, :2] - cent * v[2]
        along = np.abs(lever[:, 0] * -L[:, 1] + lever[:, 1] * L[:, 0])
        var = v[2] ** 2 / n_pts + 12.0 * along ** 2 / (n_pts * extent ** 2)
        w = 1.0 / np.maximum(var, 1e-18)
    # Lines through v: l = B x with B spanning v's orthogonal complement.
    _, _, vt = np.linalg.svd(v.reshape(1, 3))
    B = vt[1:].T                                          # (3, 2)
    Nrm = B[:2].T @ B[:2]                                  # x^T Nrm x = a² + b²
    lines, rms = [], []
    for p in P:
        q = p @ B                                          # (N, 2)
        M = q.T @ q
        # min xᵀMx subject to xᵀNx = 1: the generalised eigenvector of the smallest value.
        evals, evecs = np.linalg.eig(np.linalg.solve(Nrm, M))
        x = np.real(evecs[:, int(np.argmin(np.real(evals)))])
        ln = B @ x
        ln /= np.linalg.norm(ln[:2])
        lo = T.T @ ln                                      # back to ideal pixels
        lo /= np.linalg.norm(lo[:2])
        lines.append(lo)
        d = p @ ln / scale
        rms.append(float(np.sqrt(np.mean(d ** 2))))
    return np.array(lines), np.array(rms), np.array(free)


def ideal_lines_to_normalized(lines: np.ndarray, K: np.ndarray) -> np.ndarray:
    """(N, 3) lines in ideal pixels to normalized coordinates, a² + b² = 1."""
    # x_ideal = K x_norm  =>  l_norm = Kᵀ l_ideal
    ln = lines @ K
    return ln / np.linalg.norm(ln[:, :2], axis=1, keepdims=True)


def fit_marker_lines(gray: np.ndarray, camera: Camera, outline: np.ndarray,
                     cfg: DetectorConfig) -> MarkerLines | Rejection:
    """One pass of edge sampling and line fitting around a 12-vertex outline (ideal pixels)."""
    edges = edge_points(gray, camera, outline)
    if edges is None or edges.support < cfg.min_edge_support:
        support = 0.0 if edges is None else edges.support
        return Rejection('edges', 'edge_support',
                         f'edge support {support:.2f} below {cfg.min_edge_support:.2f}')
    groups: dict[tuple[str, int], list[np.ndarray]] = {}
    for k, key in enumerate(OUTLINE_SIDE_LINE):
        groups.setdefault(key, []).append(edges.per_side[k])
    fitted = {}
    for name in 'AB':
        fit = fit_concurrent_lines([np.vstack(groups[(name, i)]) for i in range(4)])
        if fit is None:
            return Rejection('lines', 'too_few_points',
                             f'too few edge points on a line of set {name}')
        fitted[name] = (ideal_lines_to_normalized(fit[0], camera.K),
                        ideal_lines_to_normalized(fit[2], camera.K), fit[1])
    try:
        grid = grid_from_lines(fitted['A'][0], fitted['B'][0])
    except ArithmeticError:
        return Rejection('lines', 'no_intersection', 'fitted lines do not intersect')
    return MarkerLines(fitted['A'][0], fitted['B'][0], fitted['A'][1], fitted['B'][1], grid,
                       fitted['A'][2], fitted['B'][2], edges)
