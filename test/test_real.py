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
    rate = found / len(frames)
    # Measured: 34 of 42 frames (81 %; 35 before detector v2). Of the two H's v2 had lost, the
    # 25 px one is found again (retraced at several cuts); the other (125935_00000050) measures
    # a cross ratio of 0.020-0.023 against 0.042, and v1 passed it by 0.02 in log at the edge
    # of the allowance. The misses are H's under ~25 px with strokes of 2-3 px, smeared by
    # motion blur, or seen very obliquely. The target, 95 %, is not met.
    assert rate >= 0.78, f'{found}/{len(frames)}'
    assert outside == 0
    assert np.median(rms) < 1.0
