# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Linear algebra on tiny matrices (2×2 to 32×9), without numpy.linalg's per-call overhead.

numpy.linalg's wrappers (type checks, error-state contexts, gufunc dispatch) cost 20-30 µs a
call whatever the size; the pose fits and line fits make dozens of such calls per candidate.
OpenCV's solvers do the same work in 2-5 µs. OpenCV is imported on first use, not with this
module: the pose code is also loaded by processes that never solve anything (the MAVLink bridge
reads the pose methods' names) and must not load OpenCV.
"""

from __future__ import annotations

import numpy as np


def svd(a: np.ndarray, full: bool | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (u, s, vt) of a float64 matrix, as ``numpy.linalg.svd``.

    ``full``: square u and vt. None (default): vt is square whenever ``a`` has fewer rows than
    columns, so ``vt[-1]`` is always a null vector (the callers' use: a vanishing point of two
    lines, a homography from four points); u stays thin for tall matrices.
    Singular values descending; the singular vectors' signs are arbitrary, as numpy's are.
    """
    import cv2
    a = np.asarray(a, dtype=np.float64)
    if full is None:
        full = a.ndim == 2 and a.shape[0] < a.shape[1]
    s, u, vt = cv2.SVDecomp(a, flags=cv2.SVD_FULL_UV if full else 0)
    return u, s.ravel(), vt


def solve(a: np.ndarray, b: np.ndarray) -> np.ndarray | None:
    """Return x with a x = b for a square ``a`` (LU), or None when ``a`` is singular."""
    import cv2
    b = np.asarray(b, dtype=np.float64)
    ok, x = cv2.solve(np.asarray(a, dtype=np.float64), b.reshape(len(b), -1),
                      flags=cv2.DECOMP_LU)
    return x.reshape(b.shape) if ok else None


def lstsq(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return the least-squares x of a x ≈ b (SVD; minimum norm when rank deficient)."""
    import cv2
    b = np.asarray(b, dtype=np.float64)
    _, x = cv2.solve(np.asarray(a, dtype=np.float64), b.reshape(len(b), -1),
                     flags=cv2.DECOMP_SVD)
    return x.reshape((a.shape[1],) + b.shape[1:])


def inv(a: np.ndarray) -> np.ndarray | None:
    """Return the inverse of a square matrix (LU), or None when it is singular."""
    import cv2
    det, out = cv2.invert(np.asarray(a, dtype=np.float64), flags=cv2.DECOMP_LU)
    return out if det != 0 and np.isfinite(out).all() else None
