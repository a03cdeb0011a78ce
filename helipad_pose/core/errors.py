# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Typed errors raised by the ROS-free core.

Callers (the node, the CLI, replay) catch :class:`HelipadError` and its subclasses only; anything
else is a bug and is allowed to surface.
"""


class HelipadError(Exception):
    """Base class of every error the helipad_pose core raises on bad input."""


class CalibrationError(HelipadError, ValueError):
    """The camera calibration or the extrinsics are invalid (sizes, NaN, non-positive focal)."""


class MarkerError(HelipadError, ValueError):
    """The marker dimensions are inconsistent (strokes wider than the H, non-positive sizes)."""


class ImageFormatError(HelipadError, ValueError):
    """The image cannot be interpreted (empty, wrong dtype or shape, NaN, unknown encoding)."""


class DegenerateGeometryError(HelipadError, ArithmeticError):
    """The observations do not determine a pose (parallel lines, marker behind the camera)."""
