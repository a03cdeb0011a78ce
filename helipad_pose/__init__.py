# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""helipad_pose: single-image pose of a helipad H marking (Yang & Tsai 1998, made robust).

The package has three floors, each importing only from the ones below it:

- :mod:`helipad_pose.core`: the algorithm (numpy/OpenCV, no ROS): marker geometry, camera
  model, frames, image buffers, pose, detection, the per-frame pipeline, LANDING_TARGET fields.
- :mod:`helipad_pose.ros`: the rclpy layers over it (the node, the MAVLink bridge).
- :mod:`helipad_pose.tools`: the command line, bag replay, demo, renderer and recordings.

The names below are the public API; they are imported on first use, so that importing a
light part of the package (the bridge) does not load the detector or OpenCV.
"""

from importlib import import_module
from typing import Any


_EXPORTS = {
    'Camera': 'camera',
    'CalibrationError': 'errors', 'DegenerateGeometryError': 'errors', 'HelipadError': 'errors',
    'ImageFormatError': 'errors', 'MarkerError': 'errors',
    'Extrinsics': 'frames',
    'HMarker': 'marker',
    'Detection': 'estimator', 'Estimator': 'estimator', 'SearchOutcome': 'estimator',
    'PoseEstimate': 'pose', 'estimate_pose': 'pose',
}

__all__ = sorted(_EXPORTS)
__version__ = '0.1.0'


def __getattr__(name: str) -> Any:
    if name not in _EXPORTS:
        raise AttributeError(f'module {__name__!r} has no attribute {name!r}')
    value = getattr(import_module(f'.core.{_EXPORTS[name]}', __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
