# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""How accurate: robust, paper and solvePnP on the same rendered frames and corners."""

from __future__ import annotations

from compare_scenes import camera_for
import cv2
from helipad_pose import Estimator, HMarker
from helipad_pose.core.evaluation import orientation_error_deg, position_error
from helipad_pose.core.pose import estimate_pose, grid_from_lines
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
import numpy as np


def accuracy(n: int, seed0: int = 500) -> list[dict]:
    """robust, paper and solvePnP(IPPE + LM) on the same frames and the same corners."""
    rng = np.random.default_rng(seed0)
    cam = camera_for('640x480')
    marker = HMarker()
    rows = []
    for k in range(n):
        dist = float(rng.uniform(5, 40))
        tilt = 0.0 if k % 10 == 0 else float(rng.uniform(0, 65))  # some exactly overhead
        R, t = look_at_pose(dist, tilt, float(rng.uniform(-180, 180)),
                            float(rng.uniform(-15, 15)), (rng.uniform(-0.1, 0.1),
                                                          rng.uniform(-0.08, 0.08)))
        r = render(cam, R, t, Scene(), Imaging(blur_sigma=0.8, noise_sigma=3), seed=k)
        if not r.visible:
            continue
        det = Estimator(cam).process(r.image)
        row = {'dist': dist, 'tilt': tilt, 'span': r.span_px, 'found': det is not None}
        if det is not None:
            ests = {'robust': (det.rotation, det.position)}
            try:
                # The paper's pipeline: each line fitted on its own, intersections averaged.
                grid_n = grid_from_lines(det.free_lines_a, det.free_lines_b)
                p = estimate_pose(grid_n, marker, 'paper', lines_a=det.free_lines_a,
                                  lines_b=det.free_lines_b, focal=(cam.fx, cam.fy))
                ests['paper'] = (p.rotation, p.translation)
                row['paper_defect_deg'] = p.orthogonality_defect_deg
            except ArithmeticError:
                row['paper_failed'] = True
            ok, rv, tv = cv2.solvePnP(marker.corners, det.corners, cam.K, cam.D,
                                      flags=cv2.SOLVEPNP_IPPE)
            if ok:
                rv, tv = cv2.solvePnPRefineLM(marker.corners, det.corners, cam.K, cam.D, rv, tv)
                ests['solvepnp'] = (cv2.Rodrigues(rv)[0], tv.ravel())
            row['robust_defect_deg'] = det.orthogonality_defect_deg
            true_c = cam.project(t[None])[0]
            for name, (Re, te) in ests.items():
                row[f'{name}_pos'] = position_error(te, t) / dist
                row[f'{name}_rot'] = orientation_error_deg(Re, R)
                if te[2] > 0:
                    row[f'{name}_centre_px'] = float(np.linalg.norm(
                        cam.project(te[None])[0] - true_c))
        rows.append(row)
    return rows
