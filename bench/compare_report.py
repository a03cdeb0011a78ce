# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""compare.py's section of docs/BENCHMARKS.md, its plot and results.json."""

from __future__ import annotations

import datetime
import json
import os
from pathlib import Path
import platform
import sys

from compare_scenes import MARKER_PX
from compare_speed import REPLAY_RUNS
import cv2
from helipad_pose.core.detection import STAGES
from helipad_pose.core.evaluation import percentile
import numpy as np


def _med(rows, key):
    return percentile((r[key] for r in rows if key in r), 50)


def _p95(rows, key):
    return percentile((r[key] for r in rows if key in r), 95)


def write_report(out: Path, speed, memory, acc, replay, args) -> str:
    """Return the section's markdown; write its plot and results.json into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    found = [r for r in acc if r['found']]
    lines = (_header() + _speed_lines(speed) + _memory_lines(memory)
             + _accuracy_lines(acc, found) + _paper_lines(found) + _replay_lines(replay))
    plots = _plots(out, found)
    for p in plots:
        lines += [f'![{p.stem}]({p.name})', '']
    text = '\n'.join(lines)
    (out / 'results.json').write_text(json.dumps({'speed': speed, 'memory': memory,
                                                  'accuracy': acc, 'replay': replay}, indent=1))
    return text


def _header() -> list[str]:
    """Return the title, the machine, how to regenerate, the speed table's head."""
    return ['# Benchmarks', '',
            f'Measured {datetime.date.today().isoformat()} on {platform.machine()} '
            f'({os.cpu_count()} cores, {platform.python_implementation()} '
            f'{platform.python_version()}, OpenCV {cv2.__version__}, numpy {np.__version__}).',
            '', 'Regenerate: `pip install -r requirements-bench.txt && python bench/compare.py`'
            f' (this run: `{" ".join(sys.argv[1:]) or "default"}`); the detector benchmark: '
            '`python bench/detector_benchmark.py`; the node: `python bench/node_benchmark.py`.',
            '', '## Speed: detection + pose per frame', '',
            f'The marker spans about {MARKER_PX} px in every frame. ArUco is DICT_4X4_50 with '
            'solvePnP IPPE_SQUARE; AprilTag is pupil-apriltags tag36h11, pose estimated.', '',
            'Grounds: `textured` (grass with the pad, circle and perimeter lines; the tag on '
            'asphalt), `cluttered` (asphalt, distractor letters and 200 sharp-edged blocks, bars '
            'and blobs of random grey around the marker).', '',
            '| threads | size | ground | detector | median ms | p95 ms | found | '
            'helipad_pose / this |',
            '| --- | --- | --- | --- | --- | --- | --- | --- |']


def _speed_lines(speed: list[dict]) -> list[str]:
    """Return the speed table, helipad_pose's ratios and its stage split."""
    lines: list[str] = []
    base = {(r['threads'], r['size'], r['ground']): r['median_ms'] for r in speed
            if r['detector'] == 'helipad_pose'}
    for r in speed:
        ratio = base[(r['threads'], r['size'], r['ground'])] / r['median_ms']
        lines.append(f'| {r["threads"]} | {r["size"]} | {r["ground"]} | {r["detector"]} | '
                     f'{r["median_ms"]:.2f} | {r["p95_ms"]:.2f} | '
                     f'{"yes" if r["detected"] else "NO"} | '
                     f'{"1.00" if r["detector"] == "helipad_pose" else f"{ratio:.2f}"} |')
    lines += ['', '"helipad_pose / this" = helipad_pose\'s time over that detector\'s on the same '
                  'size and ground, in the same run (<= 1: helipad_pose is as fast or faster). '
                  'The targets (issue 11): <= 1.0 against ArUco at 640x480 on both grounds, '
                  '<= 0.5 at 1280x720 and 1920x1080, one thread. helipad_pose_tracking is one '
                  'tracked frame: refined from the lines the previous pose predicts (what the '
                  'node and replay do between full-frame re-verifications, every 0.5 s by '
                  'default).', '']
    aruco = {(r['threads'], r['size'], r['ground']): r['median_ms'] for r in speed
             if r['detector'] == 'aruco'}
    for r in speed:
        key = (r['threads'], r['size'], r['ground'])
        if r['detector'] == 'helipad_pose_tracking' and key in aruco:
            lines.append(f'- threads {key[0]}, {key[1]}, {key[2]}: tracking / ArUco = '
                         f'{r["median_ms"] / aruco[key]:.2f} (target ≤ 0.25 at 640×480), '
                         f'full search / ArUco = {base[key] / aruco[key]:.2f}')
    lines.append('')
    split = [r for r in speed if 'stages_ms' in r]
    if split:
        lines += ["Where helipad_pose's time goes (one thread, mean ms per frame by detector "
                  'stage; "verify" is pose + reprojection check):', '',
                  '| size | ground | ' + ' | '.join(STAGES) + ' | sum |',
                  '| --- | --- | ' + ' | '.join('---' for _ in STAGES) + ' | --- |']
        for r in split:
            st = r['stages_ms']
            lines.append(f'| {r["size"]} | {r["ground"]} | '
                         + ' | '.join(f'{st[k]:.2f}' for k in STAGES)
                         + f' | {sum(st.values()):.2f} |')
        lines.append('')
    return lines


def _memory_lines(memory: dict) -> list[str]:
    """Return the peak memory table (none in a quick run)."""
    lines: list[str] = []
    if memory:
        lines += ['Peak memory a detector adds (resident set, MiB) while running at 1920×1080, '
                  'over a process that has already loaded the libraries and the frame:', '',
                  '| detector | added peak RSS MiB |', '| --- | --- |']
        lines += [f'| {k} | {v:.1f} |' for k, v in memory.items() if v is not None]
        lines.append('')
    return lines


def _accuracy_lines(acc: list[dict], found: list[dict]) -> list[str]:
    """Return the accuracy table of the three estimators."""
    lines: list[str] = []
    lines += ['## Accuracy on the same rendered scenes', '',
              f'{len(acc)} frames, 640×480, range 5-40 m, tilt 0-65°, blur 0.8 px, noise 3; '
              f'detected {len(found)}. The same 12 detected corners feed solvePnP.', '',
              '| estimator | position error median % | p95 % | orientation median ° | p95 ° |',
              '| --- | --- | --- | --- | --- |']
    for name in ('robust', 'paper', 'solvepnp'):
        lines.append(f'| {name} | {100 * _med(found, name + "_pos"):.3f} | '
                     f'{100 * _p95(found, name + "_pos"):.3f} | {_med(found, name + "_rot"):.3f}'
                     f' | {_p95(found, name + "_rot"):.3f} |')
    return lines


def _paper_lines(found: list[dict]) -> list[str]:
    """Return the paper's own measures (its Tables 1-2), by tilt."""
    lines: list[str] = []
    lines += ['', "## The paper's own measures (its Tables 1-2), by tilt", '',
              "Orthogonality defect = |90° - angle between the recovered d_y' and d_z'| "
              '(paper: 3.6° mean on real images); centre error = pixel distance between the '
              'projected estimated centre and the true one (paper: 1.144 px mean).', '',
              '| tilt | frames | paper fails | paper defect ° | robust defect ° | '
              'paper centre px | robust centre px | paper orientation ° median | '
              'robust orientation ° median |',
              '| --- | --- | --- | --- | --- | --- | --- | --- | --- |']
    for lo, hi in ((0, 1e-9), (1e-9, 5), (5, 15), (15, 30), (30, 45), (45, 66)):
        band = [r for r in found if lo <= r['tilt'] < hi]
        fails = sum(1 for r in band if r.get('paper_failed'))
        mean = (lambda k: float(np.mean([r[k] for r in band if k in r]))
                if any(k in r for r in band) else float('nan'))
        label = 'exactly 0°' if hi < 1e-6 else ('0-5° (not 0)' if lo < 1e-6 else f'{lo}-{hi}°')
        lines.append(f'| {label} | {len(band)} | {fails} | {mean("paper_defect_deg"):.2f} | '
                     f'{mean("robust_defect_deg"):.2f} | {mean("paper_centre_px"):.3f} | '
                     f'{mean("robust_centre_px"):.3f} | {_med(band, "paper_rot"):.2f} | '
                     f'{_med(band, "robust_rot"):.2f} |')
    lines += ['', 'The robust estimator reports an orthonormal rotation (its defect column is '
                  'that of its raw vanishing directions, before the nearest-rotation step). '
                  "With exact data and an exactly overhead view the paper's vanishing points "
                  'are at infinity and it raises (see the tests); with measured lines they are '
                  'nearly parallel instead, the pairwise intersections scatter far out, and its '
                  'averaged vanishing point, hence its orientation, degrades most near the '
                  'vertical - the final approach.', '']
    return lines


def _replay_lines(replay: list[dict]) -> list[str]:
    """Return the replay throughput table (none in a quick run)."""
    lines: list[str] = []
    if replay:
        lines += ['## Replay throughput', '',
                  f'`helipad-pose replay` in one process, median of {REPLAY_RUNS} runs after '
                  'a first one '
                  '(which also pays the imports and the type store of rosbags, reported '
                  'apart).', '',
                  '| bag | frames | seconds | frames/s | first run frames/s |',
                  '| --- | --- | --- | --- | --- |']
        lines += [f'| {r["bag"]} | {r["frames"]} | {r["seconds"]:.2f} | {r["fps"]:.1f} '
                  f'| {r["first_run_fps"]:.1f} |' for r in replay]
        lines.append('')
    return lines


def _plots(out: Path, found: list[dict]) -> list[Path]:
    from helipad_pose.tools.plots import figure, save

    fig, axes = figure((1100, 420), ncols=2)
    for name, marker in (('robust', 'o'), ('paper', 'x'), ('solvepnp', '.')):
        rows = [r for r in found if name + '_pos' in r]
        axes[0].scatter([r['dist'] for r in rows], [100 * r[name + '_pos'] for r in rows],
                        marker=marker, label=name, s=14)
        axes[1].scatter([r['tilt'] for r in rows], [r[name + '_rot'] for r in rows],
                        marker=marker, label=name, s=14)
    axes[0].set(title='Position error against range', xlabel='range (m)',
                ylabel='position error (% of range)', yscale='log')
    axes[1].set(title='Orientation error against tilt', xlabel='tilt (deg)',
                ylabel='orientation error (deg)', yscale='log')
    for a in axes:
        a.legend(title='method', fontsize='small')
    return [save(fig, out / 'accuracy.png')]
