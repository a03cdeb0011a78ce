# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Drawing a detection onto its image (CLI --annotate, the node's debug image)."""

from __future__ import annotations

import cv2
import numpy as np

from .camera import Camera
from .estimator import Detection
from .image import to_gray
from .marker import HMarker


def draw_detection(image: np.ndarray, det: Detection, camera: Camera,
                   marker: HMarker) -> np.ndarray:
    """BGR copy of ``image`` with the outline, corners, marker axes and numbers drawn."""
    if image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8:
        out = image.copy()
    else:
        out = cv2.cvtColor(np.clip(to_gray(image), 0, 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    sh = 4  # fixed-point bits for sub-pixel drawing
    pts = np.round(det.corners * (1 << sh)).astype(np.int32)
    cv2.polylines(out, [pts.reshape(-1, 1, 2)], True, (0, 255, 0), 1, cv2.LINE_AA, sh)
    for p in pts:
        cv2.circle(out, tuple(int(v) for v in p), 3 << sh, (0, 0, 255), 1, cv2.LINE_AA, sh)
    # Axes half the H long, shorter close up (the z axis must stay in front of the camera).
    length = min(marker.size / 2, 0.4 * det.distance)
    axes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) * length
    cam_pts = axes @ det.rotation.T + det.position
    if np.all(cam_pts[:, 2] > 0):
        a = np.round(camera.project(cam_pts) * (1 << sh)).astype(np.int32)
        for k, colour in ((1, (0, 0, 255)), (2, (0, 255, 0)), (3, (255, 0, 0))):
            cv2.line(out, tuple(map(int, a[0])), tuple(map(int, a[k])), colour, 2, cv2.LINE_AA,
                     sh)
    x, y, z = det.position
    text = (f'{det.distance:.2f} m  ({x:+.2f}, {y:+.2f}, {z:+.2f})  '
            f'rms {det.reprojection_rms:.2f}px')
    lines = [text]
    if det.partial:
        # Tracked from part of the H: say which of its lines the pose rests on.
        lines.append('partial view, lines in view: ' + ' '.join(det.visible_lines))
    for k, t in enumerate(lines):
        org = (8, 20 + 20 * k)
        cv2.putText(out, t, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 3, cv2.LINE_AA)
        cv2.putText(out, t, org, cv2.FONT_HERSHEY_SIMPLEX, 0.5, (255, 255, 255), 1,
                    cv2.LINE_AA)
    return out
