# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Detector + pose benchmark on the project's renderer (fixed seeds).

Positives and negatives across range 3-60 m, tilt 0-65°, 640×480 and 1920×1080, blur, noise,
JPEG, plumb_bob distortion, both marker sizes, textured ground with the circle and perimeter
lines. Prints detection rate, false detections, position / orientation errors and time per
frame for the ``robust`` and ``paper`` methods, per condition.

    python bench/detector_benchmark.py            # the full run (>= 300 positives, 100 negatives)
    python bench/detector_benchmark.py --quick    # a smoke run

Times are single-threaded (OpenCV pinned to one thread) wall-clock medians of detection + pose.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
import sys
import time

import cv2
from helipad_pose import Camera, Estimator, HMarker
from helipad_pose.core.evaluation import orientation_error_deg, percentile, position_error
from helipad_pose.tools.render import Imaging, random_view, render, Scene
import numpy as np


RESOLUTIONS = {'640x480': (640, 480, 60.0), '1920x1080': (1920, 1080, 70.0)}


@dataclass
class Case:
    resolution: str
    marker: str
    distance: float
    tilt: float
    span_px: float
    positive: bool
    image: np.ndarray
    camera: Camera
    rotation: np.ndarray
    translation: np.ndarray


def make_camera(rng: np.random.Generator, resolution: str) -> Camera:
    w, h, hfov = RESOLUTIONS[resolution]
    f = (w / 2) / np.tan(np.radians(hfov) / 2)
    if rng.random() < 0.5:
        D = [rng.uniform(-0.3, -0.08), rng.uniform(0.0, 0.08), rng.uniform(-1e-3, 1e-3),
             rng.uniform(-1e-3, 1e-3), 0.0]
    else:
        D = []
    return Camera.from_intrinsics(f * rng.uniform(0.98, 1.02), f, w / 2 + rng.uniform(-8, 8),
                                  h / 2 + rng.uniform(-8, 8), w, h, D=D)


def make_case(seed: int, positive: bool) -> Case:
    rng = np.random.default_rng(seed)
    resolution = '640x480' if rng.random() < 0.6 else '1920x1080'
    camera = make_camera(rng, resolution)
    marker_name = 'icao' if rng.random() < 0.7 else 'helideck'
    marker = HMarker() if marker_name == 'icao' else HMarker.helideck()
    scene = Scene(marker=marker, polarity='light' if rng.random() < 0.8 else 'dark',
                  letters=bool(rng.random() < 0.3), show_h=positive,
                  texture=str(rng.choice(['grass', 'asphalt'])))
    imaging = Imaging(blur_sigma=float(rng.uniform(0.5, 1.5)),
                      noise_sigma=float(rng.uniform(2, 8)),
                      gain=float(rng.uniform(0.7, 1.2)),
                      jpeg_quality=int(rng.integers(80, 96)) if rng.random() < 0.5 else None,
                      colour=bool(rng.random() < 0.4))
    # Draw views until the whole H is in the image (a partial H is not a positive).
    for _ in range(200):
        R, t = random_view(rng, camera, (3.0, 60.0), (0.0, 65.0))
        Xc = marker.grid_points @ R.T + t
        if np.any(Xc[:, 2] <= 0.2):
            continue
        px = camera.project(Xc)
        if (px.min() >= 2 and px[:, 0].max() <= camera.width - 3
                and px[:, 1].max() <= camera.height - 3):
            break
    r = render(camera, R, t, scene, imaging, seed=seed)
    tilt = float(np.degrees(np.arccos(np.clip(-R[2, 2] * 1.0, -1, 1))))
    return Case(resolution, marker_name, float(np.linalg.norm(t)), tilt, r.span_px, positive,
                r.image, camera, R, t)


def run(n_pos: int, n_neg: int, seed0: int = 1000) -> dict:
    cv2.setNumThreads(1)
    results = {m: [] for m in ('robust', 'paper')}
    negatives = dict.fromkeys(results, 0)
    t0 = time.perf_counter()
    for k in range(n_pos + n_neg):
        case = make_case(seed0 + k, positive=k < n_pos)
        marker = HMarker() if case.marker == 'icao' else HMarker.helideck()
        for method in results:
            est = Estimator(case.camera, marker, method=method)
            found = est.search(case.image, exhaustive=False)
            det, ms = found.best, found.elapsed_ms
            if not case.positive:
                negatives[method] += det is not None
                continue
            row = {'res': case.resolution, 'dist': case.distance, 'tilt': case.tilt,
                   'span': case.span_px, 'ms': ms, 'found': det is not None, 'pos_err': np.nan,
                   'rot_err': np.nan}
            if det is not None:
                row['pos_err'] = position_error(det.position, case.translation) / case.distance
                row['rot_err'] = orientation_error_deg(det.rotation, case.rotation)
            results[method].append(row)
        if (k + 1) % 50 == 0:
            print(f'  {k + 1}/{n_pos + n_neg} images, {time.perf_counter() - t0:.0f} s',
                  file=sys.stderr)
    return {'results': results, 'negatives': negatives, 'n_neg': n_neg}


def _summary(rows: list[dict]) -> str:
    if not rows:
        return '   (none)'
    found = [r for r in rows if r['found']]
    rate = 100.0 * len(found) / len(rows)
    pe = np.array([r['pos_err'] for r in found]) * 100
    re = np.array([r['rot_err'] for r in found])
    ms = np.array([r['ms'] for r in rows])

    def q(a, p):
        return f'{percentile(a, p):7.3f}' if len(a) else '    n/a'
    return (f'{len(rows):5d} {rate:7.1f} {q(pe, 50)} {q(pe, 95)} {q(re, 50)} {q(re, 95)} '
            f'{np.median(ms):7.2f}')


def report(out: dict) -> None:
    header = ('    n  det %  pos%50  pos%95  rot°50  rot°95  ms p50')
    for method, rows in out['results'].items():
        print(f'\n== method {method}: false detections on {out["n_neg"]} negatives: '
              f'{out["negatives"][method]}')
        big = [r for r in rows if r['span'] >= 40]
        print(f'{"condition":28s} {header}')
        print(f'{"all, H span >= 40 px":28s} {_summary(big)}')
        print(f'{"all":28s} {_summary(rows)}')
        for res in RESOLUTIONS:
            print(f'{"res " + res:28s} {_summary([r for r in big if r["res"] == res])}')
        for lo, hi in ((0, 10), (10, 30), (30, 50), (50, 66)):
            print(f'{f"tilt {lo}-{hi} deg":28s} '
                  f'{_summary([r for r in big if lo <= r["tilt"] < hi])}')
        for lo, hi in ((3, 10), (10, 25), (25, 40), (40, 61)):
            print(f'{f"range {lo}-{hi} m":28s} '
                  f'{_summary([r for r in big if lo <= r["dist"] < hi])}')


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--quick', action='store_true', help='a few images only (smoke test)')
    p.add_argument('--positives', type=int, default=320)
    p.add_argument('--negatives', type=int, default=100)
    args = p.parse_args(argv)
    n_pos, n_neg = (8, 4) if args.quick else (args.positives, args.negatives)
    report(run(n_pos, n_neg))
    return 0


if __name__ == '__main__':
    sys.exit(main())
