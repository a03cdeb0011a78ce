# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Accuracy at equal physical size: the H against AprilTag 3 and ArUco, same poses.

Each pose is rendered three times by the project's renderer: the ICAO H on its pad, and an
AprilTag (tag36h11, pupil-apriltags) and an ArUco marker (DICT_4X4_50, OpenCV) printed on a
white sheet on the same ground, the tag's black square as wide as the H is tall (3 m). The
tags' poses come from their four corners by solvePnP IPPE_SQUARE refined by Levenberg-
Marquardt (bench/tags.py). 640x480, a 60° pinhole, tilt 0-45°, binned by the marker's image
height (< 40, 40-80, 80-160, > 160 px), in two imaging conditions. Medians are over the poses
all three found; the ratio is the H's median over the better tag's (issue 17's target:
<= 0.5 in every bin from 40 px, <= 1.0 below, in both conditions).

    python bench/tag_accuracy.py                  # 40 poses a bin and condition
    python bench/tag_accuracy.py --sanity         # noiseless renders: the pipelines' own error
    python bench/tag_accuracy.py --quick --out /tmp/b.md
"""

from __future__ import annotations

import argparse
import sys

import cv2
from helipad_pose import Camera, Estimator, HMarker
from helipad_pose.core.evaluation import (orientation_error_deg, percentile,
                                          relative_position_error)
from helipad_pose.tools.render import Imaging, render, Scene
import numpy as np
from report import add_output_arguments, machine_line, publish, this_run, verdict
from scoring import coverage_line, pct, score
from tags import pupil_apriltags, tag_cells, tag_object_points, tag_pose, TagDetector
from views import view_with_height


BINS = (('< 40', 20, 40), ('40-80', 40, 80), ('80-160', 80, 160), ('> 160', 160, 240))
IMAGING = {'blur 0.8, noise 3': Imaging(blur_sigma=0.8, noise_sigma=3.0),
           'blur 1.5, noise 6, JPEG 85': Imaging(blur_sigma=1.5, noise_sigma=6.0,
                                                 jpeg_quality=85)}
NOISELESS = {'noiseless': Imaging()}
TAGS = ('apriltag', 'aruco')
QUIET_CELLS = 2.0           # the sheet's white margin, cells (the renderer's default)


def camera() -> Camera:
    """Return the benchmark's camera: 640x480, 60° horizontal field of view."""
    return Camera.from_fov(640, 480, 60.0)


def _tag_error(detector: TagDetector, image: np.ndarray, side: float, cam: Camera,
               R: np.ndarray, t: np.ndarray) -> dict:
    """Return a tag's pose errors and its corners' RMS error against their projections."""
    corners = detector.corners(image)
    pose = None if corners is None else tag_pose(corners, side, cam)
    if pose is None:
        return {'found': False}
    truth = cam.project(tag_object_points(side) @ R.T + t)
    # A tag has no half turn: its orientation error is the plain angle.
    return {'found': True, 'pos': relative_position_error(pose[1], t),
            'rot': orientation_error_deg(pose[0], R, symmetric=False),
            'corner_rms_px': float(np.sqrt(((corners - truth) ** 2).sum(axis=1).mean()))}


def benchmark_views(per_bin: int, imaging: dict[str, Imaging], cam: Camera, marker: HMarker,
                    seed0: int = 41_000):
    """Yield (condition, its imaging, bin label, the bin's views) for every bin of a run.

    A view is (seed, H height px, R, t, ground texture): the same poses for the H and the
    tags (the whole sheet in view too: the black square and its quiet zone), and for every
    benchmark that compares with them.
    """
    cells = min(len(tag_cells(name)) for name in TAGS)
    half = marker.height / 2 * (1 + 2 * QUIET_CELLS / cells)
    sheet = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]])
    for c, (cond, img) in enumerate(imaging.items()):
        for b, (label, lo, hi) in enumerate(BINS):
            bin_views = []
            for k in range(per_bin):
                seed = seed0 + 10_000 * c + 1000 * b + k
                rng = np.random.default_rng(seed)
                height = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
                R, t = view_with_height(rng, cam, marker, height, keep_in_view=sheet)
                bin_views.append((seed, height, R, t, str(rng.choice(['grass', 'asphalt']))))
            yield cond, img, label, bin_views


def tag_scene(name: str, ground: str, marker: HMarker) -> Scene:
    """Return the scene of tag ``name`` printed on a sheet on ``ground``, no H, no pad."""
    return Scene(texture=ground, show_h=False, circle=False, perimeter=False, pad=False,
                 tag=tag_cells(name), tag_side=marker.height)


def run(per_bin: int, imaging: dict[str, Imaging], seed0: int = 41_000) -> dict:
    """Render and measure every pose; return the rows by condition and bin."""
    cv2.setNumThreads(1)
    cam, marker = camera(), HMarker()
    est = Estimator(cam)
    tags = {name: TagDetector(name) for name in TAGS}
    out = {}
    for cond, img, label, bin_views in benchmark_views(per_bin, imaging, cam, marker, seed0):
        rows = []
        for seed, height, R, t, ground in bin_views:
            r = render(cam, R, t, Scene(texture=ground), img, seed=seed)
            row = {'height': height, 'range': float(np.linalg.norm(t)),
                   'h': score(est.search(r.image, exhaustive=False).best, R, t)}
            for name in TAGS:
                tag_img = render(cam, R, t, tag_scene(name, ground, marker), img,
                                 seed=seed).image
                row[name] = _tag_error(tags[name], tag_img, marker.height, cam, R, t)
            rows.append(row)
        out.setdefault(cond, {})[label] = rows
        found = {n: sum(r[n]['found'] for r in rows) for n in ('h',) + TAGS}
        print(f'  {cond}, {label} px: found {found}', file=sys.stderr)
    return out


def exact_corner_error(n: int, seed: int = 7) -> tuple[float, float]:
    """Return the largest position (%) and orientation (°) error of exact-corner tag poses.

    :func:`tag_pose` fed the exact projections of the corners: what the pose pipeline adds.
    """
    cam, marker = camera(), HMarker()
    rng = np.random.default_rng(seed)
    worst = [0.0, 0.0]
    for _ in range(n):
        R, t = view_with_height(rng, cam, marker, float(rng.uniform(20, 240)))
        truth = cam.project(tag_object_points(marker.height) @ R.T + t)
        Re, te = tag_pose(truth, marker.height, cam)
        worst[0] = max(worst[0], 100 * relative_position_error(te, t))
        worst[1] = max(worst[1], orientation_error_deg(Re, R, symmetric=False))
    return worst[0], worst[1]


def bin_summary(rows: list[dict]) -> dict:
    """Return found counts and medians over the poses all three found, and the H's ratios."""
    common = [r for r in rows if all(r[n]['found'] for n in ('h',) + TAGS)]
    s = {'n': len(rows), 'common': len(common)}
    for n in ('h',) + TAGS:
        s[n] = {'found': sum(r[n]['found'] for r in rows),
                'pos': percentile((r[n]['pos'] for r in common), 50),
                'rot': percentile((r[n]['rot'] for r in common), 50)}
    for m in ('pos', 'rot'):
        better = min(s[n][m] for n in TAGS)
        s[f'ratio_{m}'] = s['h'][m] / better if better > 0 else float('nan')
    h = [r['h'] for r in rows if r['h']['found']]
    s['h_wrong'] = sum(r['wrong'] for r in h)
    if h:
        s['within_3sigma'] = sum(r['within_3sigma'] for r in h) / len(h)
        s['within_chi2'] = sum(r['within_chi2'] for r in h) / len(h)
    return s


def section(results: dict, sanity: bool = False) -> str:
    """Return the docs/BENCHMARKS.md section of a run."""
    lines = ['## Accuracy at equal physical size: H, AprilTag 3, ArUco (issue 17)', '',
             machine_line(), '',
             f'Regenerate: `python bench/tag_accuracy.py` (this run: '
             f'`{this_run()}`). ' + __doc__.split('\n\n')[1].replace(
                 '\n', ' '), '',
             '| imaging | H height px | poses | found H / AprilTag / ArUco | H position % | '
             'AprilTag % | ArUco % | H / better tag | H orientation ° | AprilTag ° | ArUco ° | '
             'H / better tag | H wrong | H within 3σ / χ² | target |',
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | '
             '--- | --- |']
    all_met = True
    for cond, bins in results.items():
        for label, rows in bins.items():
            s = bin_summary(rows)
            limit = 1.0 if label == '< 40' else 0.5
            met = s['ratio_pos'] <= limit and s['ratio_rot'] <= limit
            all_met &= met
            h, a, u = s['h'], s['apriltag'], s['aruco']
            lines.append(
                f'| {cond} | {label} | {s["n"]} (all found: {s["common"]}) | {h["found"]} / '
                f'{a["found"]} / {u["found"]} | {100 * h["pos"]:.3f} | {100 * a["pos"]:.3f} | '
                f'{100 * u["pos"]:.3f} | {s["ratio_pos"]:.2f} | {h["rot"]:.3f} | '
                f'{a["rot"]:.3f} | {u["rot"]:.3f} | {s["ratio_rot"]:.2f} | {s["h_wrong"]} | '
                f'{pct(s.get("within_3sigma", 0), 1)} / {pct(s.get("within_chi2", 0), 1)} | '
                f'{"-" if sanity else verdict(met)} |')
    if not sanity:
        lines += ['', f'All accuracy targets met: {verdict(all_met)}. Position error in % of '
                      'the range, orientation error in degrees (the H modulo its half turn), '
                      'medians.', '',
                  coverage_line(r['h'] for b in results.values() for rows in b.values()
                                for r in rows)]
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--quick', action='store_true', help='one pose a bin, one condition')
    p.add_argument('--poses', type=int, default=40, help='poses per bin and condition')
    p.add_argument('--sanity', action='store_true',
                   help='noiseless renders only (printed, not written): the error of '
                        'every pipeline must be tiny there')
    add_output_arguments(p)
    args = p.parse_args(argv)
    if pupil_apriltags is None:
        print('pupil-apriltags is not installed: pip install -r requirements-bench.txt',
              file=sys.stderr)
        return 2
    if args.sanity:
        results = run(args.poses, NOISELESS)
        print(section(results, sanity=True))
        for label, rows in results['noiseless'].items():
            rms = {n: percentile((r[n]['corner_rms_px'] for r in rows if r[n]['found']), 50)
                   for n in TAGS}
            print(f'{label} px: median corner RMS against the truth, px: '
                  + ', '.join(f'{n} {v:.3f}' for n, v in rms.items()))
        print('the tag pose from the exact projected corners, largest error over 50 poses: '
              '{:.1e} % of the range, {:.1e}°'.format(*exact_corner_error(50)))
        return 0
    imaging = dict(list(IMAGING.items())[:1]) if args.quick else IMAGING
    results = run(1 if args.quick else args.poses, imaging)
    publish(args, 'tag_accuracy', section(results), results)
    return 0


if __name__ == '__main__':
    sys.exit(main())
