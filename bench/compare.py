# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""helipad_pose against the paper it implements and the fiducials people print instead.

Measures, in one run on one machine:

- speed: detection + pose per frame for helipad_pose, OpenCV ArUco (detectMarkers +
  solvePnP IPPE_SQUARE) and AprilTag 3 (pupil-apriltags, tag36h11, decimate 1 and 2), at
  640×480, 1280×720 and 1920×1080 with the marker the same pixel size, single-threaded and with
  default threads; peak memory of each (a separate process each);
- accuracy on the same rendered scenes: ``robust``, ``paper`` and cv2.solvePnP (IPPE + LM) from
  the same 12 detected corners;
- the paper's own measures (Tables 1-2): orthogonality defect of the recovered directions and
  the reprojection error of the estimated centre, by tilt;
- replay throughput on the bundled bags.

    python bench/compare.py                 # the full run, writes docs/BENCHMARKS.md + plots
    python bench/compare.py --quick --out /tmp/bench   # a smoke run

Needs the ``bench`` extra (``pip install -r requirements-bench.txt``) for AprilTag; without it
that part is skipped and says so.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
from pathlib import Path
import platform
import subprocess
import sys
import time

import cv2
from helipad_pose import Camera, Estimator, HMarker
from helipad_pose.core.detection import STAGES, StageTimes
from helipad_pose.core.evaluation import orientation_error_deg, percentile, position_error
from helipad_pose.core.frames import exp_so3
from helipad_pose.core.pose import estimate_pose, grid_from_lines
from helipad_pose.core.tracking import Tracker
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
import numpy as np
from report import write_section
from tags import AprilTagDetector, pupil_apriltags


ROOT = Path(__file__).resolve().parents[1]
SIZES = {'640x480': (640, 480), '1280x720': (1280, 720), '1920x1080': (1920, 1080)}
MARKER_PX = 160          # the marker's extent in every frame, pixels
TAG_SIZE = 1.0           # metres, ArUco / AprilTag black square


def camera_for(size: str) -> Camera:
    w, h = SIZES[size]
    return Camera.from_fov(w, h, 60.0)


# Scenes --------------------------------------------------------------------------------------

GROUNDS = ('textured', 'cluttered')


def _ground(cam: Camera, seed: int) -> np.ndarray:
    R, t = look_at_pose(30.0, 20.0)
    return render(cam, R, t, Scene(show_h=False, circle=False, perimeter=False,
                                   texture='asphalt'), Imaging(noise_sigma=0), seed=seed).image


def _add_clutter(img: np.ndarray, centre: np.ndarray, seed: int) -> np.ndarray:
    """Add busy ground: 200 sharp-edged blocks, bars and blobs of random grey.

    Litter, stones, tools, markings: everywhere but on the marker's own area around ``centre``.
    """
    rng = np.random.default_rng(10_000 + seed)
    out = img.astype(np.float32)
    h, w = out.shape[:2]
    placed = 0
    while placed < 200:
        x, y = rng.uniform(0, w), rng.uniform(0, h)
        if np.hypot(x - centre[0], y - centre[1]) < 0.9 * MARKER_PX * w / 640:
            continue
        size = rng.uniform(3, 40, 2) * w / 640
        box = cv2.boxPoints(((x, y), (float(size[0]), float(size[1])), rng.uniform(0, 180)))
        if rng.random() < 0.3:
            cv2.ellipse(out, ((x, y), (float(size[0]), float(size[1])), rng.uniform(0, 180)),
                        float(rng.uniform(0, 255)), -1)
        else:
            cv2.fillPoly(out, [np.round(box).astype(np.int32)], float(rng.uniform(0, 255)))
        placed += 1
    return out


def _sensor(img: np.ndarray, seed: int) -> np.ndarray:
    """Apply the benchmark's optics and sensor: 0.8 px blur, noise 3."""
    img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 0.8)
    img += np.random.default_rng(seed).normal(0, 3, img.shape)
    return np.clip(img, 0, 255).astype(np.uint8)


def h_scene(size: str, seed: int, tilt: float = 25.0,
            ground: str = 'textured') -> tuple[np.ndarray, Camera]:
    """Return the H on its pad, ``MARKER_PX`` across; ``ground='cluttered'``: busy ground."""
    cam = camera_for(size)
    dist = HMarker().size * cam.fx / MARKER_PX
    R, t = look_at_pose(dist, tilt, 20.0 + seed, 0.0, (0.03, 0.02))
    if ground == 'textured':
        r = render(cam, R, t, Scene(), Imaging(blur_sigma=0.8, noise_sigma=3), seed=seed)
        return r.image, cam
    r = render(cam, R, t, Scene(texture='asphalt', letters=True), Imaging(), seed=seed)
    return _sensor(_add_clutter(r.image, cam.project(t[None])[0], seed), seed), cam


def tag_scene(size: str, seed: int, family: int, tilt: float = 25.0,
              ground: str = 'textured'):
    """Return a printed square tag on the same ground, the same pixel size as the H."""
    cam = camera_for(size)
    dictionary = cv2.aruco.getPredefinedDictionary(family)
    side = 400
    border = 60
    tag = cv2.aruco.generateImageMarker(dictionary, 3, side)
    sheet = np.full((side + 2 * border, side + 2 * border), 255, np.uint8)
    sheet[border:border + side, border:border + side] = tag
    full = TAG_SIZE * (side + 2 * border) / side
    dist = TAG_SIZE * cam.fx / MARKER_PX
    R, t = look_at_pose(dist, tilt, 20.0 + seed, 0.0, (0.03, 0.02))
    # Sheet pixel -> marker plane (metres, centred) -> image.
    s = full / sheet.shape[1]
    A = np.array([[s, 0, -full / 2], [0, -s, full / 2], [0, 0, 1.0]])
    Hm = cam.K @ np.column_stack([R[:, 0], R[:, 1], t]) @ A
    img = _ground(cam, seed).astype(np.float32)
    if ground == 'cluttered':
        img = _add_clutter(img, cam.project(t[None])[0], seed)
    mask = cv2.warpPerspective(np.ones_like(sheet, np.float32), Hm, (cam.width, cam.height))
    warped = cv2.warpPerspective(sheet.astype(np.float32), Hm, (cam.width, cam.height))
    img = img * (1 - mask) + warped * mask
    return _sensor(img, seed), cam, R, t


# Detectors -----------------------------------------------------------------------------------

def make_runner(name: str, size: str, seed: int = 0, ground: str = 'textured'):
    """(callable that detects + estimates pose on its frame, frame) for one detector."""
    if name.startswith('apriltag') and pupil_apriltags is None:
        return None, None
    if name.startswith('helipad_pose'):
        img, _ = h_scene(size, seed, ground=ground)
    else:
        family = cv2.aruco.DICT_4X4_50 if name == 'aruco' else cv2.aruco.DICT_APRILTAG_36h11
        img = tag_scene(size, seed, family, ground=ground)[0]
    return detector_on(name, size, img), img


def detector_on(name: str, size: str, img: np.ndarray):
    """Return a callable running detector ``name`` (detection + pose) on ``img``.

    For helipad_pose it carries ``search``, the same call returning its outcome (per-stage
    times).
    """
    cam = camera_for(size)
    if name == 'helipad_pose':
        est = Estimator(cam)

        def run_h():
            return est.process(img)
        run_h.search = lambda: est.search(img, exhaustive=False)
        return run_h
    if name == 'helipad_pose_tracking':
        return tracking_on(cam, img)
    if name == 'aruco':
        det = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50),
                                      cv2.aruco.DetectorParameters())
        obj = np.array([[-0.5, 0.5, 0], [0.5, 0.5, 0], [0.5, -0.5, 0], [-0.5, -0.5, 0]],
                       np.float64) * TAG_SIZE

        def run():
            corners, ids, _ = det.detectMarkers(img)
            if ids is None:
                return None
            return cv2.solvePnP(obj, corners[0].reshape(4, 2).astype(np.float64), cam.K, None,
                                flags=cv2.SOLVEPNP_IPPE_SQUARE)
        return run
    if name.startswith('apriltag'):
        decimate = 2.0 if name.endswith('decimate2') else 1.0
        det = AprilTagDetector(families='tag36h11', nthreads=1, quad_decimate=decimate)
        params = (cam.fx, cam.fy, cam.K[0, 2], cam.K[1, 2])
        return lambda: det.detect(img, estimate_tag_pose=True, camera_params=params,
                                  tag_size=TAG_SIZE) or None
    raise ValueError(name)


def tracking_on(cam: Camera, img: np.ndarray):
    """Return a callable tracking the H in ``img`` from the previous frame's pose.

    One tracked frame of a 30 Hz stream: the prior is this frame's pose moved by 0.3°, 1 % in
    range and 2 cm.
    """
    est = Estimator(cam)
    det = est.process(img)
    if det is None:
        return lambda: None
    R0 = exp_so3(np.radians([0.2, -0.1, 0.2])) @ det.rotation
    t0 = det.position * 1.01 + [0.02, -0.01, 0.0]
    tracker = Tracker()

    def run():
        tracker.start(R0, t0, 0.0, det.polarity)
        out = tracker.process(est, est.prepare(img), 1 / 30)
        return out.detection if out.mode == 'tracked' else None
    return run


DETECTORS = ('helipad_pose', 'helipad_pose_tracking', 'aruco', 'apriltag', 'apriltag_decimate2')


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
                f'import numpy as np, compare; img = np.load({str(frame)!r}); '
                f'run = compare.detector_on({name!r}, {size!r}, img); run(); '
                f'open("/proc/self/clear_refs", "w").write("5"); '
                f'base = compare.proc_status("VmRSS"); [run() for _ in range(20)]; '
                f'print(compare.proc_status("VmHWM") - base)')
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


# Accuracy ------------------------------------------------------------------------------------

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


# Report --------------------------------------------------------------------------------------

def _med(rows, key):
    return percentile((r[key] for r in rows if key in r), 50)


def _p95(rows, key):
    return percentile((r[key] for r in rows if key in r), 95)


def write_report(out: Path, speed, memory, acc, replay, args) -> str:
    out.mkdir(parents=True, exist_ok=True)
    lines = ['# Benchmarks', '',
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
    if memory:
        lines += ['Peak memory a detector adds (resident set, MiB) while running at 1920×1080, '
                  'over a process that has already loaded the libraries and the frame:', '',
                  '| detector | added peak RSS MiB |', '| --- | --- |']
        lines += [f'| {k} | {v:.1f} |' for k, v in memory.items() if v is not None]
        lines.append('')
    found = [r for r in acc if r['found']]
    lines += ['## Accuracy on the same rendered scenes', '',
              f'{len(acc)} frames, 640×480, range 5-40 m, tilt 0-65°, blur 0.8 px, noise 3; '
              f'detected {len(found)}. The same 12 detected corners feed solvePnP.', '',
              '| estimator | position error median % | p95 % | orientation median ° | p95 ° |',
              '| --- | --- | --- | --- | --- |']
    for name in ('robust', 'paper', 'solvepnp'):
        lines.append(f'| {name} | {100 * _med(found, name + "_pos"):.3f} | '
                     f'{100 * _p95(found, name + "_pos"):.3f} | {_med(found, name + "_rot"):.3f}'
                     f' | {_p95(found, name + "_rot"):.3f} |')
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
    plots = _plots(out, found)
    for p in plots:
        lines += [f'![{p.stem}]({p.name})', '']
    text = '\n'.join(lines)
    (out / 'results.json').write_text(json.dumps({'speed': speed, 'memory': memory,
                                                  'accuracy': acc, 'replay': replay}, indent=1))
    return text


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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--quick', action='store_true', help='tiny sizes (smoke test)')
    ap.add_argument('--out', type=Path, default=ROOT / 'docs')
    ap.add_argument('--speed', action='store_true',
                    help='only the one-thread speed table and its stage split, printed')
    args = ap.parse_args(argv)
    repeats, n_acc = (3, 6) if args.quick else (40, 150)
    sizes = ['640x480'] if args.quick else list(SIZES)
    if args.speed:
        print_speed(speed_table(repeats, sizes, threads=(1,)))
        return 0
    speed = speed_table(repeats, sizes)
    memory = {} if args.quick else {n: peak_memory(n, '1920x1080') for n in DETECTORS}
    acc = accuracy(n_acc)
    replay = [] if args.quick else replay_throughput()
    text = write_report(args.out, speed, memory, acc, replay, args)
    name = 'BENCHMARKS.md' if not args.quick else 'BENCHMARKS_quick.md'
    # Its own section: the issue-17 benchmarks keep theirs in the same file (report.py).
    write_section(args.out / name, 'compare', text)
    print(text)
    return 0


if __name__ == '__main__':
    sys.exit(main())
