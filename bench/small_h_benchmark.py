# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Small H's: found, wrong poses and errors for H's 20-80 px tall, blurred, noisy, JPEG.

The H's image height (its outer legs' length) is drawn in each bin (20-30, 30-40, 40-60,
60-80 px); 640x480 through the conditions benchmark's four lenses, tilt 0-45°, light and dark
pads, blur 0.5-1.5 px, noise 6, JPEG 85 (issue 17's small-H target: >= 95 % found from 20 px
with 0 wrong).

    python bench/small_h_benchmark.py              # 48 frames a bin
    python bench/small_h_benchmark.py --quick --out /tmp/b.md
"""

from __future__ import annotations

import argparse
from collections import Counter
import sys

import cv2
import diagnose
from helipad_pose import Estimator, HMarker
from helipad_pose.tools.conditions import lenses
from helipad_pose.tools.render import Imaging, render, Scene
import numpy as np
from report import add_output_arguments, machine_line, publish, this_run, verdict
from scoring import coverage_line, pct, score, summary
from views import view_with_height


BINS = ((20, 30), (30, 40), (40, 60), (60, 80))
BLUR_PX = (0.5, 1.5)
NOISE = 6.0
JPEG = 85


def run(per_bin: int, diagnose_misses: bool, seed0: int = 31_000) -> dict:
    """Detect on ``per_bin`` frames of each height bin; return the scored rows by bin."""
    cv2.setNumThreads(1)
    cams = lenses()
    estimators = [Estimator(c) for c in cams]
    marker = HMarker()
    out = {}
    for b, (lo, hi) in enumerate(BINS):
        rows = []
        for k in range(per_bin):
            seed = seed0 + 1000 * b + k
            rng = np.random.default_rng(seed)
            cam, est = cams[k % 4], estimators[k % 4]
            height = rng.uniform(lo, hi)
            R, t = view_with_height(rng, cam, marker, height)
            scene = Scene(polarity='light' if rng.random() < 0.75 else 'dark',
                          texture=str(rng.choice(['grass', 'asphalt', 'smooth'])),
                          circle=bool(rng.random() < 0.8))
            imaging = Imaging(blur_sigma=float(rng.uniform(*BLUR_PX)), noise_sigma=NOISE,
                              jpeg_quality=JPEG)
            r = render(cam, R, t, scene, imaging, seed=seed)
            found = est.search(r.image, exhaustive=False)
            row = score(found.best, R, t)
            row.update(k=k, height=height, ms=found.elapsed_ms,
                       range=float(np.linalg.norm(t)), blur=imaging.blur_sigma)
            if diagnose_misses and not row['found']:
                row['lost'] = diagnose.missed(est, r.image, r.corners)
            if row.get('wrong'):
                row['how'] = diagnose.wrong_pose(found.best, r.grid)
            rows.append(row)
        out[f'{lo}-{hi}'] = rows
        s = summary(rows)
        print(f'  {lo}-{hi} px: found {s["found"]}/{s["n"]}, wrong {s["wrong"]}',
              file=sys.stderr)
    return out


def section(results: dict) -> str:
    """Return the docs/BENCHMARKS.md section of a run."""
    lines = ['## Small H (issue 17)', '', machine_line(), '',
             f'Regenerate: `python bench/small_h_benchmark.py --diagnose` (this run: '
             f'`{this_run()}`). H height (image length of its outer '
             f'legs) drawn in each bin; 640x480, the four lenses of the conditions benchmark, '
             f'tilt 0-45°, blur {BLUR_PX[0]}-{BLUR_PX[1]} px, noise {NOISE:.0f}, JPEG {JPEG}. '
             'Wrong: > 5 % of the range or > 5°. Target: >= 95 % found in every bin, 0 wrong.',
             '', '| H height px | found | wrong | position error median % | orientation median '
             '° | ms median | within 3σ (all 6) | Mahalanobis ≤ χ² | target |',
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    stages = Counter()
    wrong = []
    for name, rows in results.items():
        s = summary(rows)
        met = s['found'] >= 0.95 * s['n'] and s['wrong'] == 0
        lines.append(f'| {name} | {s["found"]}/{s["n"]} ({pct(s["found"], s["n"])}) | '
                     f'{s["wrong"]} | {100 * s["pos_median"]:.3f} | {s["rot_median"]:.3f} | '
                     f'{s["ms_median"]:.1f} | {pct(s.get("within_3sigma", 0), 1)} | '
                     f'{pct(s.get("within_chi2", 0), 1)} | {verdict(met)} |')
        stages.update(f'{name} px: {r["lost"][0]}' for r in rows if 'lost' in r)
        stages.update(f'{name} px: wrong, let through by the {r["how"][0]}'
                      for r in rows if r.get('wrong'))
        wrong += [f'- {name} px, frame {r["k"]} ({r["height"]:.0f} px, {r["range"]:.0f} m, blur '
                  f'{r["blur"]:.1f}): {100 * r["pos"]:.1f} % of range, {r["rot"]:.1f}°; '
                  f'{r["how"][1]} (let through by the {r["how"][0]})'
                  for r in rows if r.get('wrong')]
    lines += ['', coverage_line(r for rows in results.values() for r in rows)]
    if stages:
        lines += ['', 'Where the misses were lost, and what let the wrong poses through: '
                  + ', '.join(f'{k} {v}' for k, v in sorted(stages.items())) + '.']
    if wrong:
        lines += ['', 'Wrong poses (each passed every check):', ''] + wrong
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--quick', action='store_true', help='one frame a bin')
    p.add_argument('--frames', type=int, default=48, help='frames per height bin')
    p.add_argument('--diagnose', action='store_true', help='say where each miss was lost')
    add_output_arguments(p)
    args = p.parse_args(argv)
    results = run(1 if args.quick else args.frames, args.diagnose)
    publish(args, 'small_h', section(results), results)
    return 0


if __name__ == '__main__':
    sys.exit(main())
