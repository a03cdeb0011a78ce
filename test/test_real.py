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
        dets = est.search(image).detections
        inside = [d for d in dets
                  if (d.corners[:, 0] >= x1 - 2).all() and (d.corners[:, 0] <= x2 + 2).all()
                  and (d.corners[:, 1] >= y1 - 2).all() and (d.corners[:, 1] <= y2 + 2).all()]
        outside += len(dets) - len(inside)
        if inside:
            found += 1
            rms.append(inside[0].reprojection_rms)
            assert inside[0].polarity == 'dark'
    # Measured: 27 of 42 frames (36 before the poses were gated: the target, 95 %, is
    # not met; 125935_00000010 is found since a line may rest on two edge points, the
    # photometric fit confirming it). With tone_curve linear 26, srgb 24. Auto publishes the
    # other curve's fit where only it passes: the sRGB fits of 125935_00000025 and
    # 130046_00000032, where the linear ones were too uncertain (2.5, 3.7 deg at 1 sigma);
    # not where the better-fitting one measured another marking's proportions
    # (125935_00000056, _61: the sRGB fit of one, the linear fit of the other would pass).
    # The misses:
    # - 8 the photometric fit refuses, H's of 20-60 px: the orientation a toss-up with the
    #   planar pose's mirror (125848_00000005, 130046_00000000, _52), too uncertain (125935_
    #   00000015: 2.2 deg at 1 sigma), the grid loosely pinned (125848_00000020), the pixels
    #   not the model's (130046_00000040, chi2/dof 11), another marking's proportions
    #   (125848_00000005, 125935_00000056: the print's were measured from these frames under
    #   a guessed camera), 125935_00000061 (above). The camera is a guess (55 deg field of
    #   view, no distortion), which leaves the perspective that would settle the orientation
    #   less trustworthy still; in a stream the track (a prior) resolves the mirror.
    # - 125848_00000065, 130046_00000008, and (edge support 0.32-0.36) 125935_00000000, _05:
    #   H's of 12-17 px seen very obliquely, legs about 1 px thick: lines keep too few edge
    #   points.
    # - 130046_00000016, _00000048: motion blur washes the strokes out, edge steps of 3-17 grey
    #   levels on most sides (under min_contrast, 12; 47-132 on a sharp frame of the same pad).
    # - 130046_00000036: the cross arm is under-resolved: it dips 44 grey levels under the
    #   paper where the legs dip 133, so its halfway crossings are the blur's width (3.2 px)
    #   rather than the stroke's (1.3 px from the dip's area); the two sets' growths disagree.
    # The floor is one frame under the measured count.
    assert found >= 26, f'{found}/{len(frames)}'
    assert outside == 0
    assert np.median(rms) < 1.0
