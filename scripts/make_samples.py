# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Regenerate the bundled sample frames in samples/ (deterministic)."""

from pathlib import Path

import cv2
from helipad_pose import Camera
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
import numpy as np
import yaml


OUT = Path(__file__).resolve().parent.parent / 'samples'

CAMERA = Camera.from_intrinsics(560.0, 558.0, 322.0, 238.0, 640, 480,
                                D=[-0.12, 0.03, 0.0005, -0.0004, 0.0])

VIEWS = [  # (name, distance m, tilt deg, azimuth deg, roll deg, offset, scene, imaging, seed)
    ('approach_40m', 40.0, 55.0, 10.0, 4.0, (0.05, 0.1), Scene(texture='grass'),
     Imaging(blur_sigma=0.8, noise_sigma=3.0, colour=True, jpeg_quality=90), 1),
    ('final_12m', 12.0, 25.0, -20.0, -6.0, (-0.05, 0.02), Scene(texture='asphalt'),
     Imaging(blur_sigma=0.7, noise_sigma=4.0), 2),
    ('overhead_6m', 6.0, 0.0, 35.0, 0.0, (0.0, 0.0), Scene(texture='asphalt', letters=True),
     Imaging(blur_sigma=0.6, noise_sigma=2.0, colour=True), 3),
    ('no_marker', 15.0, 30.0, 0.0, 0.0, (0.0, 0.0), Scene(show_h=False, letters=True),
     Imaging(blur_sigma=0.7, noise_sigma=3.0), 4),
]


def main() -> None:
    OUT.mkdir(exist_ok=True)
    (OUT / 'camera.yaml').write_text(yaml.safe_dump(CAMERA.to_dict('sample_camera'),
                                                    sort_keys=False))
    truth = {}
    for name, dist, tilt, az, roll, off, scene, imaging, seed in VIEWS:
        R, t = look_at_pose(dist, tilt, az, roll, off)
        r = render(CAMERA, R, t, scene, imaging, seed=seed)
        cv2.imwrite(str(OUT / f'{name}.png'), r.image)
        truth[name] = {'position': np.round(t, 6).tolist(), 'marker_visible': scene.show_h}
    (OUT / 'truth.yaml').write_text(yaml.safe_dump(truth, sort_keys=False))


if __name__ == '__main__':
    main()
