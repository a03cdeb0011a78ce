# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The photometric refinement against the line-based pose it starts from, and the tags.

The views, renders and tags of bench/tag_accuracy.py (the same seeds: the same poses, 640x480,
a 60° pinhole, tilt 0-45°, binned by the H's image height < 40, 40-80, 80-160, > 160 px, in
its two imaging conditions). For each: the median position (% of range) and orientation (°)
errors of

1. the robust line-based pose (``Estimator``),
2. the photometric refinement started from it (``PhotometricRefiner``, the renderer's circle
   given as its ring),
3. AprilTag 3 and ArUco at the same physical size (bench/tags.py), and the refinement's ratio
   to the better tag (issue 17's target: <= 0.5 from 40 px, <= 1.0 below);

medians over the poses all four found. Then the refinement's covariance coverage (all six
components within 3 σ; the 6-D Mahalanobis distance within χ²₆'s 99.73 % point), over all its
fits and over those ``is_consistent`` keeps, its wrong poses (> 5 % or > 5°) among them, and
its time per fit (30-200 px H, one thread, without and with a blur guess) beside the
line-based detection's. Then bench/photometric_checks.py: the marking's proportions (a
helideck H taken for an ICAO one and the other way) and the real-light conditions, each
frame fitted rigidly and with the rows' shifts (a rolling shutter) and the proportions.

    python bench/photometric_benchmark.py              # 40 poses a bin and condition
    python bench/photometric_benchmark.py --quick      # 3 poses a bin, 4 condition frames
    python bench/photometric_benchmark.py --out docs/BENCHMARKS.md   # also its section there
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
import sys
import time

import cv2
from helipad_pose import Estimator, HMarker
from helipad_pose.core.evaluation import (orientation_error_deg, percentile,
                                          relative_position_error)
from helipad_pose.core.photometric import PhotometricConfig, PhotometricError, PhotometricRefiner
from helipad_pose.tools.render import look_at_pose, render, Scene
import numpy as np
from photometric_checks import (condition_rows, conditions_table, proportion_rows,
                                proportions_table)
from report import machine_line, this_run, write_section
from scoring import CHI2_6, pose_error, WRONG_DEG, WRONG_RANGE_SHARE
from tag_accuracy import benchmark_views, camera, IMAGING, tag_scene, TAGS
from tags import pupil_apriltags, TagDetector


def ring(marker: HMarker) -> tuple[float, float]:
    """Return the radii of the circle the renderer paints around the H (``Scene.circle``)."""
    inner = 1.15 * 0.5 * math.hypot(marker.height, marker.width)
    return inner, inner + 0.1 * marker.size


def errors(R: np.ndarray, t: np.ndarray, R_true: np.ndarray, t_true: np.ndarray,
           symmetric: bool = True) -> dict:
    """Return the position (share of range) and orientation (°) errors, and whether wrong."""
    pos = relative_position_error(t, t_true)
    rot = orientation_error_deg(R, R_true, symmetric=symmetric)
    return {'pos': pos, 'rot': rot, 'wrong': bool(pos > WRONG_RANGE_SHARE or rot > WRONG_DEG)}


def photometric(ref: PhotometricRefiner, gray: np.ndarray, det, R: np.ndarray,
                t: np.ndarray) -> dict | None:
    """Return the refinement's errors and coverage from a detection, None if it refused."""
    try:
        t0 = time.process_time()
        fit = ref.refine(gray, det.rotation, det.position)
        ms = (time.process_time() - t0) * 1e3
    except PhotometricError as err:
        return {'refused': err.reason}
    row = errors(fit.rotation, fit.translation, R, t)
    e = pose_error(fit.rotation, fit.translation, R, t)
    sigma = np.sqrt(np.clip(np.diag(fit.covariance), 0.0, None))
    row.update(ms=ms, consistent=fit.is_consistent(), chi2=fit.chi2_per_dof,
               within_3sigma=bool(np.all(np.abs(e) <= 3 * sigma)),
               within_chi2=bool(e @ np.linalg.solve(fit.covariance, e) <= CHI2_6))
    return row


def run(per_bin: int, imaging: dict, seed0: int = 41_000) -> dict:
    """Measure every pose of tag_accuracy's; return the rows by condition and bin."""
    cv2.setNumThreads(1)
    cam, marker = camera(), HMarker()
    est = Estimator(cam)
    ref = PhotometricRefiner(cam, marker, PhotometricConfig(ring_m=ring(marker)))
    tags = {name: TagDetector(name) for name in TAGS}
    out = {}
    for cond, img, label, bin_views in benchmark_views(per_bin, imaging, cam, marker, seed0):
        rows = []
        for seed, _, R, t, ground in bin_views:   # tag_accuracy's views
            image = render(cam, R, t, Scene(texture=ground), img, seed=seed).image
            det = est.process(image)
            row = {'line': None if det is None else errors(det.rotation, det.position, R, t)}
            row['photo'] = None if det is None else photometric(
                ref, est.prepare(image), det, R, t)
            for name in TAGS:
                pose = tags[name].pose(render(cam, R, t, tag_scene(name, ground, marker), img,
                                              seed=seed).image, marker.height, cam)
                row[name] = None if pose is None else errors(*pose, R, t, symmetric=False)
            rows.append(row)
        out.setdefault(cond, {})[label] = rows
    return out


def _fitted(row: dict) -> bool:
    return row['photo'] is not None and 'pos' in row['photo']


def accuracy_table(results: dict) -> list[str]:
    lines = ['| imaging | H px | poses (all four found) | position % line / photometric / '
             'AprilTag / ArUco | orientation ° line / photometric / AprilTag / ArUco | '
             'photometric / better tag (position, orientation) | target |',
             '| --- | --- | --- | --- | --- | --- | --- |']
    names = ('line', 'photo') + TAGS
    for cond, bins in results.items():
        for label, rows in bins.items():
            common = [r for r in rows if _fitted(r) and all(r[n] for n in names)]
            med = {(n, m): percentile((r[n][m] for r in common), 50)
                   for n in names for m in ('pos', 'rot')}
            ratio = [med[('photo', m)] / min(med[(n, m)] for n in TAGS) for m in ('pos', 'rot')]
            limit = 1.0 if label == '< 40' else 0.5
            lines.append(
                f'| {cond} | {label} | {len(rows)} ({len(common)}) | '
                + ' / '.join(f'{100 * med[(n, "pos")]:.3f}' for n in names) + ' | '
                + ' / '.join(f'{med[(n, "rot")]:.2f}' for n in names) + ' | '
                + f'{ratio[0]:.2f}, {ratio[1]:.2f} | '
                + ('met' if max(ratio) <= limit else f'not met (<= {limit})') + ' |')
    return lines


def coverage_table(results: dict) -> list[str]:
    lines = ['| imaging | H px | fits (refused) | 3 σ all six / χ² | wrong | is_consistent '
             'keeps | of those 3 σ / χ² | wrong among them | median χ²/dof | median ms |',
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for cond, bins in results.items():
        for label, rows in bins.items():
            fits = [r['photo'] for r in rows if _fitted(r)]
            refused = sum(1 for r in rows if r['photo'] is not None and not _fitted(r))
            kept = [f for f in fits if f['consistent']]

            def share(rs, key):
                return f'{100 * np.mean([r[key] for r in rs]):.0f} %' if rs else '-'
            lines.append(
                f'| {cond} | {label} | {len(fits)} ({refused}) | {share(fits, "within_3sigma")}'
                f' / {share(fits, "within_chi2")} | {sum(f["wrong"] for f in fits)} | '
                f'{len(kept)} | {share(kept, "within_3sigma")} / {share(kept, "within_chi2")} | '
                f'{sum(f["wrong"] for f in kept)} | '
                f'{percentile((f["chi2"] for f in fits), 50):.2f} | '
                f'{percentile((f["ms"] for f in fits), 50):.1f} |')
    return lines


def fit_times(repeats: int, heights: tuple[int, ...] = (30, 45, 60, 80, 100, 200)
              ) -> list[str]:
    """Time the fit from the line pose for an H of ``heights`` px (tilt 30°), per imaging.

    The least CPU ms of ``repeats`` fits without a blur guess (1 px) and with the estimator's
    (the render's blur here), and the line-based detection's of the same frame, alternated
    with them (on a busy machine wall times say more about the machine).
    """
    cv2.setNumThreads(1)
    cam, marker = camera(), HMarker()
    est = Estimator(cam)
    ref = PhotometricRefiner(cam, marker, PhotometricConfig(ring_m=ring(marker)))
    lines = ['| imaging | H px | fit ms (no guess) | fit ms (blur guessed) | line-based '
             'detection ms |', '| --- | --- | --- | --- | --- |']
    for cond, imaging in IMAGING.items():
        for height in heights:
            R, t = look_at_pose(marker.height * cam.fx / height, 30.0, 20.0, 5.0, (0.03, 0.02))
            image = render(cam, R, t, Scene(marker=marker), imaging, seed=height).image
            det = est.process(image)
            if det is None:
                continue
            gray = est.prepare(image)
            best = [math.inf] * 3
            for _ in range(repeats):
                for j, guess in enumerate((None, imaging.blur_sigma)):
                    c0 = time.process_time()
                    ref.refine(gray, det.rotation, det.position, guess)
                    best[j] = min(best[j], (time.process_time() - c0) * 1e3)
                c0 = time.process_time()
                est.process(image)
                best[2] = min(best[2], (time.process_time() - c0) * 1e3)
            lines.append(f'| {cond} | {height} | ' + ' | '.join(f'{b:.1f}' for b in best) + ' |')
    return lines


_ABOUT = ("bench/tag_accuracy.py's poses, renders and tags; the photometric refinement from "
          "the line-based pose, the renderer's circle given as its ring; medians over the "
          'poses all four found; the target (issue 17): photometric / better tag <= 0.5 from '
          '40 px, <= 1.0 below. Coverage: all six components within 3 σ, and the 6-D '
          "Mahalanobis distance within χ²₆'s 99.73 % point; wrong: > 5 % of the range or > 5°.")


def section(results: dict, repeats: int, checks: tuple[dict, dict]) -> str:
    proportions, conditions = checks
    return '\n'.join(['## The photometric refinement (issue 17)', '', machine_line(), '',
                      f'Regenerate: `python bench/photometric_benchmark.py` (this run: '
                      f'`{this_run()}`): ' + _ABOUT, '',
                      *accuracy_table(results), '', *coverage_table(results), '',
                      f'Time per fit, one thread, the least CPU time of {repeats}:', '',
                      *fit_times(repeats), '',
                      "The marking's proportions (bench/photometric_checks.py):", '',
                      *proportions_table(proportions), '',
                      "The conditions, rigid -> with the rows' shifts and the proportions "
                      '(bench/photometric_checks.py; published: is_consistent(8) and 1 σ '
                      'under 5/3° and 5/3 % of range):', '', *conditions_table(conditions)])


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--poses', type=int, default=40, help='poses per bin and condition')
    p.add_argument('--repeats', type=int, default=15, help='fits timed per size')
    p.add_argument('--frames', type=int, default=48, help='condition frames per condition')
    p.add_argument('--quick', action='store_true',
                   help='3 poses a bin, 3 fits timed, 4 condition frames, no bag')
    p.add_argument('--out', type=Path, help='also write the section into this markdown')
    args = p.parse_args(argv)
    if pupil_apriltags is None:
        print('pupil-apriltags is not installed: pip install -r requirements-bench.txt',
              file=sys.stderr)
        return 2
    if args.quick:
        args.poses, args.repeats, args.frames = 3, 3, 4
    checks = (proportion_rows(1 if args.quick else 3, args.frames, 0 if args.quick else 3),
              condition_rows(args.frames))
    text = section(run(args.poses, IMAGING), args.repeats, checks)
    if args.out:
        write_section(args.out, 'photometric', text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
