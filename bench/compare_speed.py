# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""How fast: time per frame of every detector, helipad_pose's stages, peak memory, replay."""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys
import time

from compare_detectors import DETECTORS, make_runner
from compare_scenes import GROUNDS
import cv2
from helipad_pose.core.detection import StageTimes
import numpy as np
from report import ROOT


def time_runner(run, repeats: int) -> tuple[float, float, bool]:
    ok = run() is not None
    run()
    t = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        t.append((time.perf_counter() - t0) * 1e3)
    return float(np.median(t)), float(np.percentile(t, 95)), ok


def _stage_split(run, repeats: int) -> tuple[dict[str, float], float]:
    """Return the mean ms per detector stage of helipad_pose, and per call, over ``repeats``."""
    total = StageTimes()
    elapsed = 0.0
    for _ in range(repeats):
        out = run.search()
        total.add(out.times)
        elapsed += out.elapsed_ms
    return {k: v / repeats for k, v in total.ms.items()}, elapsed / repeats


def speed_table(repeats: int, sizes: list[str], threads=(1, 0)) -> list[dict]:
    """Time every detector per frame size and ground (median and p95 ms).

    The detectors alternate frame by frame within a condition, so a load change on the machine
    hits all of them alike.
    """
    rows = []
    for n_threads in threads:
        cv2.setNumThreads(n_threads if n_threads else -1)
        for size in sizes:
            for ground in GROUNDS if size == '640x480' else GROUNDS[:1]:
                runners = {}
                for name in DETECTORS:
                    run, _ = make_runner(name, size, ground=ground)
                    if run is not None:
                        runners[name] = run
                times = {name: [] for name in runners}
                found = {name: run() is not None for name, run in runners.items()}
                for _ in range(repeats):
                    for name, run in runners.items():
                        t0 = time.perf_counter()
                        run()
                        times[name].append((time.perf_counter() - t0) * 1e3)
                for name in runners:
                    row = {'threads': '1' if n_threads else 'default', 'size': size,
                           'ground': ground, 'detector': name,
                           'median_ms': float(np.median(times[name])),
                           'p95_ms': float(np.percentile(times[name], 95)),
                           'detected': found[name]}
                    if name == 'helipad_pose' and n_threads:
                        row['stages_ms'], row['stages_call_ms'] = _stage_split(
                            runners[name], max(3, repeats // 2))
                    rows.append(row)
    cv2.setNumThreads(-1)
    return rows


def print_speed(rows: list[dict]) -> None:
    """Print the speed rows: helipad_pose against ArUco, and its stage split."""
    base = {(r['threads'], r['size'], r['ground']): r for r in rows
            if r['detector'] == 'helipad_pose'}
    for r in rows:
        if r['detector'] != 'aruco':
            continue
        h = base[(r['threads'], r['size'], r['ground'])]
        split = ' '.join(f'{k} {v:.2f}' for k, v in h.get('stages_ms', {}).items())
        key = (r['threads'], r['size'], r['ground'])
        track = [t for t in rows if t['detector'] == 'helipad_pose_tracking'
                 and (t['threads'], t['size'], t['ground']) == key]
        if track:
            split += f'; tracking / aruco {track[0]["median_ms"] / r["median_ms"]:.2f}'
        print(f'{r["threads"]:>7} {r["size"]:>9} {r["ground"]:>9}: helipad_pose '
              f'{h["median_ms"]:6.2f} ms, aruco {r["median_ms"]:6.2f} ms, ratio '
              f'{h["median_ms"] / r["median_ms"]:.2f}   [{split}]')


def peak_memory(name: str, size: str) -> float | None:
    """Measure the peak RSS (MiB) that running one detector 20 times adds.

    In a fresh process that has already loaded the libraries and the frame and run the detector
    once (rendering happens here, not there; the peak is reset through /proc/self/clear_refs
    before measuring).
    """
    import tempfile
    _, img = make_runner(name, size)
    if img is None:
        return None
    with tempfile.TemporaryDirectory() as d:
        frame = Path(d) / 'frame.npy'
        np.save(frame, img)
        code = (f'import sys; sys.path[:0] = [{str(ROOT)!r}, {str(ROOT / "bench")!r}]; '
                f'import numpy as np, compare_detectors, compare_speed; '
                f'img = np.load({str(frame)!r}); '
                f'run = compare_detectors.detector_on({name!r}, {size!r}, img); run(); '
                f'open("/proc/self/clear_refs", "w").write("5"); '
                f'base = compare_speed.proc_status("VmRSS"); [run() for _ in range(20)]; '
                f'print(compare_speed.proc_status("VmHWM") - base)')
        p = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                           timeout=300)
    try:
        return int(p.stdout.strip().splitlines()[-1]) / 1024
    except (ValueError, IndexError):
        return None


def proc_status(key: str) -> int:
    """Return a /proc/self/status memory figure, KiB (Linux)."""
    for line in Path('/proc/self/status').read_text().splitlines():
        if line.startswith(key + ':'):
            return int(line.split()[1])
    raise KeyError(key)


#: Warm replays of each bag whose median is reported (after a first one, reported apart).
REPLAY_RUNS = 3


def replay_throughput(runs: int = REPLAY_RUNS) -> list[dict]:
    """Replay each bundled bag ``runs`` + 1 times in this process, reporting the median.

    The first run is reported apart: it also pays the imports and rosbags' type store.
    """
    if runs < 1:
        raise ValueError(f'runs must be at least 1, not {runs}')
    from helipad_pose.tools.replay import load_params_file, replay_offline
    import tempfile
    out = []
    for name, params in (('descent', {}), ('harder', load_params_file(
            ROOT / 'config' / 'helideck.yaml'))):
        bag = ROOT / 'bags' / name
        if not bag.exists():
            continue
        seconds = []
        for _ in range(runs + 1):
            with tempfile.TemporaryDirectory() as d:
                t0 = time.perf_counter()
                r = replay_offline(bag, Path(d), params, progress=False)
                seconds.append(time.perf_counter() - t0)
        warm = sorted(seconds[1:])[len(seconds[1:]) // 2]
        out.append({'bag': name, 'frames': len(r.frames), 'seconds': warm,
                    'fps': len(r.frames) / warm, 'first_run_fps': len(r.frames) / seconds[0]})
    return out
