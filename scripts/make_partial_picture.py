# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Regenerate docs/partial.png: a tracked pose from part of the H in the final metres.

The node's pipeline follows a rendered straight-down descent (640x480, f = 400 px, camera
0.4 m sideways of the H centre) from 5 m, where the whole H is in view, to 1.3 m, where only
the cross arm and parts of the legs are; the last frame's detection is drawn with
:func:`helipad_pose.core.annotate.draw_detection`.
"""

from pathlib import Path

import cv2
from helipad_pose import Camera
from helipad_pose.core.annotate import draw_detection
from helipad_pose.core.pipeline import Pipeline, PipelineConfig
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
import numpy as np


OUT = Path(__file__).resolve().parent.parent / 'docs' / 'partial.png'


def main() -> None:
    """Render the descent, track it, draw the last frame."""
    cam = Camera.from_intrinsics(400.0, 400.0, 319.5, 239.5, 640, 480)
    pipe = Pipeline(PipelineConfig.default())
    frames = 40
    for k in range(frames):
        h = 5.0 * (1.3 / 5.0) ** (k / (frames - 1))
        R, _ = look_at_pose(h, 0.0, 25.0 + 10.0 * k / frames)
        t = -R @ np.array([0.4, 0.1, h])
        image = render(cam, R, t, Scene(texture='asphalt'),
                       Imaging(blur_sigma=0.7, noise_sigma=2.0, colour=True), seed=k).image
        outcome = pipe.process(image, cam, k / 15.0)
    result = outcome.result
    if result is None or not result.detection.partial:
        raise SystemExit(f'no partial detection at the end: {outcome.rejection}')
    OUT.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(OUT), draw_detection(image, result.detection, cam, pipe.config.marker))
    print(f'{OUT}: {outcome.mode}, lines {" ".join(result.detection.visible_lines)}')


if __name__ == '__main__':
    main()
