# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The fiducials people print instead of an H: ArUco and AprilTag 3, their cells and poses.

Shared by the benchmarks (``compare.py``'s speed runs, ``tag_accuracy.py``'s accuracy): the
tags' cell grids from OpenCV's dictionaries (for the project's renderer), the two detectors and
one pose pipeline for both, OpenCV's ``solvePnP`` IPPE_SQUARE refined by Levenberg-Marquardt
from the four detected corners.

Conventions: the tag frame is the marker frame of the renderer (centre, +x right, +y up as
seen from above, +z out of the sheet); the corners are TL, TR, BR, BL of the tag image
(row 0 at +y). pupil-apriltags reports its corners with pixel centres at +0.5 (the project
puts them at integers) in the order TR, TL, BL, BR: :func:`apriltag_corners` converts.
"""

from __future__ import annotations

from functools import lru_cache

import cv2
from helipad_pose import Camera
import numpy as np

try:
    import pupil_apriltags
except ImportError:  # bench extra not installed
    pupil_apriltags = None


#: The dictionaries compared (tag36h11 is AprilTag 3's default family).
FAMILIES = {'aruco': (cv2.aruco.DICT_4X4_50, 6), 'apriltag': (cv2.aruco.DICT_APRILTAG_36h11, 8)}
TAG_ID = 3
#: pupil-apriltags' corner k is the project's corner APRILTAG_ORDER[k].
APRILTAG_ORDER = (1, 0, 3, 2)


if pupil_apriltags is not None:
    class AprilTagDetector(pupil_apriltags.Detector):
        """pupil_apriltags.Detector that frees its C objects in the order the library needs.

        pupil-apriltags 1.0.4's ``__del__`` destroys the tag families first, then the detector,
        whose destroy (``apriltag_detector_clear_families`` -> ``quick_decode_uninit``) reads
        and writes the freed families: a use-after-free that corrupts the heap. It showed as a
        glibc abort or segfault later, in unrelated code, once the benchmark had dropped a few
        detectors. Here the detector goes first, then the families.
        """

        def __del__(self):
            ptr, self.tag_detector_ptr = getattr(self, 'tag_detector_ptr', None), None
            if ptr is None:
                return
            self.libc.apriltag_detector_destroy.restype = None
            self.libc.apriltag_detector_destroy(ptr)
            for family, tf in self.tag_families.items():
                destroy = getattr(self.libc, f'{family}_destroy')
                destroy.restype = None
                destroy(tf)
else:
    AprilTagDetector = None


@lru_cache(maxsize=None)
def tag_cells(name: str, tag_id: int = TAG_ID) -> tuple[tuple[int, ...], ...]:
    """Return the cell grid (1 = ink) of tag ``tag_id`` of family ``name``, black border in."""
    family, n = FAMILIES[name]
    img = cv2.aruco.generateImageMarker(cv2.aruco.getPredefinedDictionary(family), tag_id, n)
    return tuple(tuple(int(v < 128) for v in row) for row in img)


def tag_object_points(side: float) -> np.ndarray:
    """Return the (4, 3) corners TL, TR, BR, BL of a tag of ``side`` metres, tag frame."""
    return np.array([[-1, 1, 0], [1, 1, 0], [1, -1, 0], [-1, -1, 0]], float) * side / 2


def tag_pose(corners: np.ndarray, side: float,
             camera: Camera) -> tuple[np.ndarray, np.ndarray] | None:
    """Return (camera_R_tag, camera_t_tag) from the 4 corners (raw pixels): IPPE + LM."""
    obj = tag_object_points(side)
    img = np.asarray(corners, np.float64).reshape(4, 1, 2)
    D = camera.D if camera.distortion_model != 'equidistant' else None
    if D is None and camera.has_distortion:
        img = cv2.fisheye.undistortPoints(img, camera.K, camera.D, P=camera.K)
    ok, rv, tv = cv2.solvePnP(obj, img, camera.K, D, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    if not ok:
        return None
    rv, tv = cv2.solvePnPRefineLM(obj, img, camera.K, D, rv, tv)
    return cv2.Rodrigues(rv)[0], tv.ravel()


class TagDetector:
    """One family's detector with the shared pose pipeline.

    ``apriltag``: pupil-apriltags, one thread, no decimation (its best accuracy and its
    smallest tags); ``aruco``: OpenCV's ArucoDetector with sub-pixel corner refinement.
    """

    def __init__(self, name: str) -> None:
        if name not in FAMILIES:
            raise ValueError(f'unknown tag family {name!r}')
        self.name = name
        if name == 'apriltag':
            if AprilTagDetector is None:
                raise RuntimeError('pupil-apriltags is not installed (requirements-bench.txt)')
            self._april = AprilTagDetector(families='tag36h11', nthreads=1, quad_decimate=1.0)
        else:
            params = cv2.aruco.DetectorParameters()
            params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
            self._aruco = cv2.aruco.ArucoDetector(
                cv2.aruco.getPredefinedDictionary(FAMILIES[name][0]), params)

    def corners(self, image: np.ndarray) -> np.ndarray | None:
        """Return the (4, 2) corners TL, TR, BR, BL of tag ``TAG_ID`` (raw pixels), or None."""
        if self.name == 'apriltag':
            return apriltag_corners(self._april.detect(image))
        corners, ids, _ = self._aruco.detectMarkers(image)
        if ids is None:
            return None
        for c, i in zip(corners, ids.ravel()):
            if i == TAG_ID:
                return c.reshape(4, 2).astype(np.float64)
        return None

    def pose(self, image: np.ndarray, side: float,
             camera: Camera) -> tuple[np.ndarray, np.ndarray] | None:
        """Return the tag's (camera_R_tag, camera_t_tag), or None when it is not found."""
        c = self.corners(image)
        return None if c is None else tag_pose(c, side, camera)


def apriltag_corners(detections) -> np.ndarray | None:
    """Return tag ``TAG_ID``'s corners from pupil-apriltags' detections, project convention."""
    for d in detections:
        if d.tag_id == TAG_ID:
            c = np.asarray(d.corners, np.float64) - 0.5
            out = np.empty((4, 2))
            out[list(APRILTAG_ORDER)] = c
            return out
    return None
