# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The landing pad for RViz: the H's outline and the landing point as a MarkerArray.

Both markers carry the detected pose (the same as ``landing_pad/pose``: marker frame in the
vehicle frame, the image's stamp) and draw in the marker frame: the outline as a closed
LINE_STRIP through the H's 12 corners on the pad plane, the landing point (the H's centre) as a
SPHERE. They expire after :data:`LIFETIME_S`, so RViz never shows a pad the node no longer
sees.
"""

from __future__ import annotations

from typing import Any

from builtin_interfaces.msg import Duration
from geometry_msgs.msg import Point
import numpy as np
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from .common import pose_msg
from ..core.marker import HMarker


NAMESPACE = 'landing_pad'
OUTLINE_ID, LANDING_POINT_ID = 0, 1
#: How long RViz keeps the markers without a newer detection, seconds: a few frames at a
#: camera's 10-30 Hz, so the drawing goes with the detection instead of staying where it was.
LIFETIME_S = 0.5
#: The outline's line width, as a share of the H's stroke (0.1 m for the ICAO H).
LINE_WIDTH_OF_STROKE = 0.25


def landing_markers(stamp: Any, frame_id: str, rotation: np.ndarray, position: np.ndarray,
                    marker: HMarker) -> MarkerArray:
    """Return the outline and landing-point markers of one detection.

    Args:
        stamp: the image's header stamp (``builtin_interfaces/Time``), carried through.
        frame_id: the vehicle frame.
        rotation: marker frame -> vehicle frame (3, 3).
        position: the H's centre in the vehicle frame, metres.
        marker: the H's geometry (its corners, metres, marker frame).
    """
    pose = pose_msg(rotation, position)
    lifetime = Duration(sec=int(LIFETIME_S), nanosec=int(round(LIFETIME_S % 1 * 1e9)))
    outline = _marker(stamp, frame_id, OUTLINE_ID, Marker.LINE_STRIP, pose, lifetime)
    outline.scale.x = LINE_WIDTH_OF_STROKE * marker.stroke
    outline.color = ColorRGBA(r=0.1, g=0.9, b=0.2, a=1.0)
    corners = marker.corners
    outline.points = [Point(x=float(x), y=float(y), z=float(z))
                      for x, y, z in np.vstack([corners, corners[:1]])]
    point = _marker(stamp, frame_id, LANDING_POINT_ID, Marker.SPHERE, pose, lifetime)
    point.scale.x = point.scale.y = point.scale.z = float(marker.stroke)
    point.color = ColorRGBA(r=1.0, g=0.35, b=0.1, a=1.0)
    return MarkerArray(markers=[outline, point])


def _marker(stamp: Any, frame_id: str, marker_id: int, kind: int, pose: Any,
            lifetime: Duration) -> Marker:
    m = Marker()
    m.header.stamp = stamp
    m.header.frame_id = frame_id
    m.ns, m.id, m.type, m.action = NAMESPACE, marker_id, kind, Marker.ADD
    m.pose = pose
    m.lifetime = lifetime
    return m
