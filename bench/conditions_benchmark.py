# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The H in real light: found, wrong poses and false positives per rendered condition.

Each condition of :mod:`helipad_pose.tools.conditions` (overexposure, glint, legs, building
and vehicle shadows, low light, worn paint, motion blur, rolling shutter) on the same frames:
640x480, four lenses (two with distortion), 3-30 m, tilt 0-45°, the whole H in view; and the
same frames without any effect as the reference row. Negatives: frames of their own with the
same effect and no H (blank pads, an X, a T). Per condition: found, wrong poses (> 5 % of the
range or > 5°, modulo the half turn), false positives, median errors and time (one thread),
and how often the reported covariance covers the error (issue 17's targets).

    python bench/conditions_benchmark.py              # 48 frames + 30 negatives a condition
    python bench/conditions_benchmark.py --diagnose   # + where each miss was lost
    python bench/conditions_benchmark.py --quick --out /tmp/b.md   # a smoke run
"""

from __future__ import annotations

import argparse
from collections import Counter
from pathlib import Path
import sys
import time

import cv2
import diagnose
from helipad_pose import Estimator
from helipad_pose.core.tone import TONE_CHOICES
from helipad_pose.tools.conditions import (condition_frame, CONDITIONS, lenses, RANGE_M,
                                           TILT_DEG)
import numpy as np
from report import add_output_arguments, machine_line, publish, this_run, verdict
from scoring import CHI2_6, coverage_line, pct, score, summary


#: Shares of the H's area (or of its pixels) each condition's strength is reported by.
STRENGTH = {'overexposed': 'h_clipped', 'glint': 'h_glint', 'legs': 'legs_h',
            'building_shadow': 'h_building_shadow', 'vehicle_shadow': 'h_vehicle_shadow',
            'worn': 'h_bare'}


def _lens(camera) -> bytes:
    return camera.K.tobytes() + camera.D.tobytes()


def run(frames: int, negatives: int, conditions: list[str], diagnose_misses: bool,
        images: Path | None = None, tone_curve: str = 'auto') -> dict:
    """Detect on every condition's frames and negatives; return the scored rows.

    ``tone_curve``: the estimator's for the effects' frames, which the camera stage makes in
    linear light and encodes in sRGB; the reference row's frames (the renderer's plain path,
    blurred in grey levels) with ``linear`` where it is ``srgb``.
    """
    cv2.setNumThreads(1)
    reference = 'linear' if tone_curve == 'srgb' else tone_curve
    by_tone = {tone: {_lens(c): Estimator(c, tone_curve=tone) for c in lenses()}
               for tone in {reference, tone_curve}}
    out = {}
    t0 = time.perf_counter()
    for name in conditions:
        by_lens = by_tone[reference if name == 'none' else tone_curve]
        rows, neg = [], []
        for k in range(frames):
            r = condition_frame(name, k)
            est = by_lens[_lens(r.camera)]
            found = est.search(r.image, exhaustive=False)
            row = score(found.best, r.rotation, r.translation)
            row.update(k=k, ms=found.elapsed_ms, range=float(np.linalg.norm(r.translation)),
                       span=r.span_px, measured=r.measured)
            if diagnose_misses and not row['found']:
                row['lost'] = diagnose.missed(est, r.image, r.corners)
            if row.get('wrong'):
                row['how'] = diagnose.wrong_pose(found.best, r.grid)
            rows.append(row)
            if images is not None and k == 4:
                images.mkdir(parents=True, exist_ok=True)
                cv2.imwrite(str(images / f'{name}.png'), r.image)
        for k in range(negatives):
            r = condition_frame(name, k, negative=True)
            est = by_lens[_lens(r.camera)]
            found = est.search(r.image, exhaustive=False)
            neg.append({'k': k, 'false_positive': found.best is not None,
                        'ms': found.elapsed_ms})
            if images is not None and k in (1, 2):
                cv2.imwrite(str(images / f'{name}_negative_{"XT"[k - 1]}.png'), r.image)
        out[name] = {'rows': rows, 'negatives': neg}
        s = summary(rows)
        print(f'  {name:16s} found {s["found"]}/{s["n"]}, wrong {s["wrong"]}, false positives '
              f'{sum(n["false_positive"] for n in neg)}/{len(neg)}  '
              f'({time.perf_counter() - t0:.0f} s)', file=sys.stderr)
    return out


def _strength(name: str, rows: list[dict]) -> str:
    key = STRENGTH.get(name)
    if key is None:
        return ''
    v = [r['measured'][key] for r in rows if key in r['measured']]
    return f'{key} {np.min(v):.2f}-{np.max(v):.2f}' if v else ''


def table(results: dict) -> tuple[list[str], bool]:
    """Return the markdown table of the results and whether every target is met."""
    lines = ['| condition | found | wrong | false positives | position error median % | '
             'orientation median ° | ms median | within 3σ (all 6) | Mahalanobis ≤ χ² | '
             'strength (share of the H) | targets |',
             '| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    all_met = True
    for name, res in results.items():
        s = summary(res['rows'])
        fp = sum(n['false_positive'] for n in res['negatives'])
        found_ok = name == 'rolling_shutter' or s['found'] >= 0.95 * s['n']
        met = found_ok and s['wrong'] == 0 and fp == 0
        all_met &= met
        lines.append(
            f'| {name} | {s["found"]}/{s["n"]} ({pct(s["found"], s["n"])}) | {s["wrong"]} | '
            f'{fp}/{len(res["negatives"])} | {100 * s["pos_median"]:.3f} | '
            f'{s["rot_median"]:.3f} | {s["ms_median"]:.1f} | '
            f'{pct(s.get("within_3sigma", 0), 1) if s["found"] else "-"} | '
            f'{pct(s.get("within_chi2", 0), 1) if s["found"] else "-"} | '
            f'{_strength(name, res["rows"])} | {verdict(met)} |')
    return lines, all_met


def diagnosis(results: dict) -> list[str]:
    """Return the table of where the misses were lost and what let the wrong poses through."""
    lines = ['| condition | misses | ' + ' | '.join(diagnose.STAGE_ORDER)
             + ' | wrong | let through by the pose fit / the lines / the photometric fit |',
             '| --- | --- | ' + ' | '.join('---' for _ in diagnose.STAGE_ORDER) + ' | --- | --- |']
    wrong = []
    for name, res in results.items():
        lost = Counter(r['lost'][0] for r in res['rows'] if 'lost' in r)
        misses = sum(not r['found'] for r in res['rows'])
        how = Counter(r['how'][0] for r in res['rows'] if r.get('wrong'))
        lines.append(f'| {name} | {misses} | '
                     + ' | '.join(str(lost.get(s, 0)) for s in diagnose.STAGE_ORDER)
                     + f' | {sum(how.values())} | {how.get("pose", 0)} / {how.get("lines", 0)} / '
                     f'{how.get("photometric fit", 0)} |')
        wrong += [f'- {name}, frame {r["k"]} ({r["range"]:.1f} m, H {r["span"]:.0f} px): '
                  f'{100 * r["pos"]:.1f} % of range, {r["rot"]:.1f}°; {r["how"][1]} '
                  f'(let through by the {r["how"][0]})' for r in res['rows'] if r.get('wrong')]
    if wrong:
        lines += ['', 'Wrong poses (each passed every check):', ''] + wrong
    return lines


#: Per --tone-curve: what its section's title adds, and what its text says of the fit.
_TONE_TEXT = {
    'auto': ('', 'The photometric fit made in both tone curves (`tone_curve: auto`, the '
                 "default): the better-fitting curve's fit, or the other's where only it "
                 'passes. '),
    'linear': (', grey levels fitted as they are (tone_curve linear)',
               'The photometric fit in grey levels (`tone_curve: linear`). '),
    'srgb': (', fitted as light (tone_curve srgb)',
             "The photometric fit told the camera's tone curve (`tone_curve: srgb`) for the "
             "effects' frames, which the camera stage blurs in linear light and encodes in "
             "sRGB (the reference row's, from the plain path, with `linear`). "),
}


def section(results: dict, args: argparse.Namespace) -> str:
    """Return the docs/BENCHMARKS.md section of a run."""
    rows, met = table(results)
    n = max(len(r['rows']) for r in results.values())
    tone = args.tone_curve
    title, told = _TONE_TEXT[tone]
    text = ['## The H in real light: rendered conditions (issue 17)' + title, '',
            machine_line(), '',
            f'Regenerate: `python bench/conditions_benchmark.py --diagnose'
            f'{"" if tone == "auto" else " --tone-curve " + tone}` (this run: `{this_run()}`). '
            + told
            + f'{n} frames a condition, 640x480, four '
            f'lenses (60° and 85° pinholes, 70° barrel plumb_bob, 92° equidistant fisheye), '
            f'{RANGE_M[0]:.0f}-{RANGE_M[1]:.0f} m, tilt {TILT_DEG[0]:.0f}-{TILT_DEG[1]:.0f}°, '
            'the whole H in view, light and dark pads on four grounds, blur 0.5-1 px, noise '
            '1.5-3; the same frames in every condition (the effect only differs). Negatives: '
            'frames of their own with the same effect and no H (a blank pad, an X, a T in '
            'turn). Wrong: position error > 5 % of the range or orientation error > 5° '
            '(modulo the half turn). Coverage: the share of found poses whose error lies '
            'within 3σ of the reported covariance in every component, and whose squared 6-D '
            f'Mahalanobis distance is within the χ² 99.73 % quantile ({CHI2_6:.2f}).', '',
            'Targets (issue 17): >= 95 % found in every condition except rolling shutter, 0 '
            'wrong poses in every condition, 0 false positives; 3σ covers >= 99 % of poses. '
            f'All found / wrong / false-positive targets met: {verdict(met)}.', '']
    text += rows
    text += ['', coverage_line(r for res in results.values() for r in res['rows'])]
    text += ['', 'Conditions:', '']
    text += [f'- `{k}`: {v}' for k, v in CONDITIONS.items() if k in results]
    if any('lost' in r for res in results.values() for r in res['rows']):
        text += ['', 'Where each miss was lost (the first stage with nothing left where the '
                     'H is; see bench/diagnose.py):', ''] + diagnosis(results)
    return '\n'.join(text)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument('--quick', action='store_true', help='a few frames of three conditions')
    p.add_argument('--frames', type=int, default=48)
    p.add_argument('--negatives', type=int, default=30)
    p.add_argument('--conditions', nargs='+', choices=list(CONDITIONS), default=None)
    p.add_argument('--diagnose', action='store_true', help='say where each miss was lost')
    add_output_arguments(p)
    p.add_argument('--images', type=Path, help='save one image per condition here')
    p.add_argument('--tone-curve', choices=TONE_CHOICES, default='auto',
                   help="the estimator's tone_curve for the effects' frames")
    args = p.parse_args(argv)
    conditions = args.conditions or (['none', 'legs', 'glint'] if args.quick
                                     else list(CONDITIONS))
    frames, negatives = (2, 1) if args.quick else (args.frames, args.negatives)
    results = run(frames, negatives, conditions, args.diagnose, args.images, args.tone_curve)
    publish(args, 'conditions' + ('' if args.tone_curve == 'auto' else '_' + args.tone_curve),
            section(results, args), results)
    return 0


if __name__ == '__main__':
    sys.exit(main())
