"""helipad_pose: single-image pose of a helipad H marking (Yang & Tsai 1998, made robust).

The algorithm modules import no ROS; the node and the MAVLink bridge are thin layers over them.
"""

from .camera import Camera
from .errors import (CalibrationError, DegenerateGeometryError, HelipadError, ImageFormatError,
                     MarkerError)
from .frames import Extrinsics
from .marker import HMarker
from .estimator import Detection, Estimator
from .pose import PoseEstimate, estimate_pose

__all__ = [
    'Camera', 'CalibrationError', 'DegenerateGeometryError', 'Detection', 'Estimator',
    'Extrinsics', 'HMarker',
    'HelipadError', 'ImageFormatError', 'MarkerError', 'PoseEstimate', 'estimate_pose',
]
__version__ = '0.1.0'
