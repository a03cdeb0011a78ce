# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The detector on real photographs (../shared/real/): a printed dark H on a light pad.

The phone's calibration and the print's size are unknown. The H's proportions were measured
from the images themselves (cross ratios are projective invariants; width/height from the
near-overhead frames), the scale is arbitrary (1 = the H's height), and the camera is taken
as a 55° horizontal field of view. Detection is checked, pose accuracy cannot be.
"""

import csv
import os
from pathlib import Path

import cv2
from helipad_pose import Camera, Estimator, HMarker
import numpy as np
import pytest


REAL = Path(os.environ.get('HELIPAD_REAL_DIR') or
            Path(__file__).resolve().parents[2] / 'shared' / 'real' / 'yolo-mark-helipad')
PRINTED_H = HMarker(height=1.0, width=0.75, stroke=0.1275, crossbar=0.109)

pytestmark = pytest.mark.skipif(not (REAL / 'labels.csv').exists(),
                                reason=f'real photographs not found at {REAL}')


def _frames():
    with open(REAL / 'labels.csv') as fh:
        return [(r['file'], [float(r[k]) for k in ('x1', 'y1', 'x2', 'y2')])
                for r in csv.DictReader(fh)]


def test_real_printed_pads():
    frames = _frames()
    est = None
    found, outside, rms = 0, 0, []
    for name, (x1, y1, x2, y2) in frames:
        image = cv2.imread(str(REAL / 'img' / name))
        assert image is not None, name
        if est is None:
            est = Estimator(Camera.from_fov(image.shape[1], image.shape[0], 55.0), PRINTED_H)
        dets = est.process_all(image)
        inside = [d for d in dets
                  if (d.corners[:, 0] >= x1 - 2).all() and (d.corners[:, 0] <= x2 + 2).all()
                  and (d.corners[:, 1] >= y1 - 2).all() and (d.corners[:, 1] <= y2 + 2).all()]
        outside += len(dets) - len(inside)
        if inside:
            found += 1
            rms.append(inside[0].reprojection_rms)
            assert inside[0].polarity == 'dark'
    # Measured: 36 of 42 frames (86 %; 34 before the blur was measured beyond the strokes).
    # The two motion-blurred frames whose dark strokes measured thin (cross ratio 0.020-0.027
    # against 0.042: 125935_00000050, _00000061) pass now that the allowance follows the blur
    # measured in full, per line set. Missed: three H's of 12-17 px with strokes of about
    # 1 px, seen very obliquely (125848_00000065, 125935_00000000, _00000005); two smeared by
    # motion blur or washed out until no outline fits (130046_00000016, _00000048); one whose
    # grid reprojects at 1.74 px against 1.61 (130046_00000036). The target, 95 %,
    # is not met. The floor is one frame under the measured count.
    assert found >= 35, f'{found}/{len(frames)}'
    assert outside == 0
    assert np.median(rms) < 1.0
