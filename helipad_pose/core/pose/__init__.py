# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Pose of the H marking from the images of its two sets of four parallel lines.

Inputs are in *normalized* image coordinates (undistorted rays (x/z, y/z)), so lens distortion
and the principal point are already removed; pixel units are recovered with the camera's focal
lengths for residuals and uncertainty. Outputs are ``camera_R_marker`` (marker frame -> camera
optical frame) and ``camera_t_marker`` (the H centre in the camera optical frame, metres).

Two methods:

``paper``
    Yang & Tsai (1998) as published, with the reading notes' corrections: candidate vanishing
    points from every pair of lines in a set, averaged (Sect. 3.2); directions by Eq. (5) with
    K⁻¹; orientation angles by Eqs. (6)-(11); the position of each of the eight collinear sets by
    the closed-form QR least squares of Eqs. (12)-(17); the landing site as the mean of the inner
    vertices p22, p23, p32, p33 from both families (Sect. 5.1). Near a straight-down view the
    candidate vanishing points run off to infinity and their average is meaningless; at exactly
    0° tilt they are at infinity and the method raises :class:`DegenerateGeometryError`.

``robust`` (default)
    Homogeneous least-squares vanishing points (the null vector of the stacked lines, valid at
    infinity), the nearest rotation to the two recovered directions, the translation by linear
    least squares over all 16 grid points, then Gauss-Newton refinement of the reprojection
    error of all 16 points (Huber-weighted) and a 6×6 first-order covariance.
"""

from __future__ import annotations

import numpy as np

from .model import DEFAULT_HEADING_HINT, flip_symmetric, PoseEstimate, prefers_flip
from .paper import (collinear_points_paper, paper_orientation_angles, paper_pose,
                    vanishing_point_paper)
from .robust import refine_pose, robust_pose, symmetric_bisector_rotation
from ..lines import grid_from_lines, line_through, vanishing_point_lsq
from ..marker import HMarker


METHODS = ('robust', 'paper')

__all__ = [
    'DEFAULT_HEADING_HINT', 'METHODS', 'PoseEstimate', 'collinear_points_paper',
    'estimate_pose', 'flip_symmetric', 'grid_from_lines', 'line_through',
    'paper_orientation_angles', 'paper_pose', 'prefers_flip', 'refine_pose', 'robust_pose',
    'symmetric_bisector_rotation', 'vanishing_point_lsq', 'vanishing_point_paper',
]


def estimate_pose(grid: np.ndarray, marker: HMarker, method: str = 'robust',
                  **kwargs) -> PoseEstimate:
    """Estimate the pose with :func:`robust_pose` or :func:`paper_pose`."""
    if method == 'robust':
        return robust_pose(grid, marker, **kwargs)
    if method == 'paper':
        kwargs.pop('weights', None)
        kwargs.pop('huber_px', None)
        kwargs.pop('max_iterations', None)
        return paper_pose(grid, marker, **kwargs)
    raise ValueError(f'unknown method {method!r}; choose one of {METHODS}')
