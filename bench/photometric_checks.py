# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The photometric refinement's verdicts: the marking's proportions, and the real-light conditions.

1. Proportions (``PhotometricPose.proportions_match``): a helideck H (4.0 x 3.0 m) and an ICAO
   H (3.0 x 1.8 m) rendered at 40-80 px, blur 0.8-1.5, noise 3, tilt 0-40°, each fitted as
   itself and as the other (from the truth scaled to the configured size: the same image);
   the condition frames ``none``, ``motion_blur``, ``overexposed`` and ``low_light`` (ICAO, as
   ICAO, from the line-based pose or, where it found none, the truth); the bundled
   ``bags/harder`` frames with the whole H in view (a helideck H, motion blur on some,
   plumb_bob distortion) as ICAO and as helideck, from the truth (scaled). Hits: the wrong
   marking's fits refused by the proportions; false alarms: the right one's.
2. Conditions (tools/conditions.py, 640x480, 3-30 m, four lenses): each frame refined from
   the line-based pose (the truth where it found none) twice, rigidly (the rows' shifts
   never fitted, the proportions not checked: the fit before them) and as configured;
   per condition the fits, the wrong ones (> 5 % of range or > 5°), those the integration
   publishes (``is_consistent(max_chi2_per_dof=8)`` and a covariance of at most 5/3° and
   5/3 % of range at 1 σ) and the wrong among them, and the 3 σ coverage of all six
   components over the published ones.
"""

from __future__ import annotations

import math
from pathlib import Path

import cv2
from helipad_pose import Camera, Estimator, HMarker
from helipad_pose.core.evaluation import orientation_error_deg, relative_position_error
from helipad_pose.core.frames import log_so3, matrix_from_quaternion
from helipad_pose.core.marker import HALF_TURN
from helipad_pose.core.photometric import PhotometricConfig, PhotometricError, PhotometricRefiner
from helipad_pose.tools.conditions import condition_frame, CONDITIONS, frame
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
import numpy as np
from scoring import WRONG_DEG, WRONG_RANGE_SHARE

#: The integration's limits: χ²/dof, and 1 σ orientation (°) and position (share of range).
MAX_CHI2 = 8.0
MAX_SIGMA_DEG = 5.0 / 3.0
MAX_SIGMA_RANGE = 5.0 / 300.0

ICAO, DECK = HMarker(), HMarker.helideck()
PROPORTION_CONDITIONS = ('none', 'motion_blur', 'overexposed', 'low_light')
BAG = Path(__file__).resolve().parents[1] / 'bags' / 'harder'


def _fit(cache: dict, camera: Camera, marker: HMarker, image: np.ndarray, R: np.ndarray,
         t: np.ndarray, blur: float, config: PhotometricConfig | None = None):
    key = (id(camera), marker, config)
    if key not in cache:
        cache[key] = PhotometricRefiner(camera, marker, config)
    try:
        return cache[key].refine(image, R, t, blur)
    except PhotometricError:
        return None


def _verdict(fit, R_true: np.ndarray, t_true: np.ndarray, right: bool) -> dict:
    return {'right': right, 'refused': fit is None,
            'flagged': fit is not None and not fit.proportions_match,
            'consistent': fit is not None and fit.is_consistent(max_chi2_per_dof=MAX_CHI2),
            'range': math.nan if fit is None
            else float(np.linalg.norm(fit.translation) / np.linalg.norm(t_true) - 1.0)}


def proportion_rows(renders_per_cell: int, condition_frames: int, bag_step: int) -> dict:
    """Return the proportions' verdicts by set (renders, conditions, bag)."""
    cv2.setNumThreads(1)
    cache: dict = {}
    camera = Camera.from_fov(640, 480, 60.0)
    out = {'renders': [], 'conditions': [], 'bag': []}
    k = 0
    for height in (40, 55, 70, 80):
        for blur in (0.8, 1.5):
            for true in (ICAO, DECK):
                for _ in range(renders_per_cell):
                    k += 1
                    rng = np.random.default_rng(31_000 + k)
                    R, t = look_at_pose(true.height * camera.fx / height, rng.uniform(0, 40),
                                        rng.uniform(0, 360), 5.0, (0.03, -0.02))
                    image = render(camera, R, t, Scene(marker=true),
                                   Imaging(blur_sigma=blur, noise_sigma=3), seed=k).image
                    for marker in (ICAO, DECK):
                        fit = _fit(cache, camera, marker, image, R,
                                   t * marker.height / true.height, blur)
                        out['renders'].append(_verdict(fit, R, t, marker == true))
    for condition in PROPORTION_CONDITIONS:
        for j in range(condition_frames):
            f = frame(j)
            fit = _fit(cache, f.camera, ICAO, condition_frame(condition, j).image,
                       f.rotation, f.translation, f.imaging.blur_sigma)
            out['conditions'].append(_verdict(fit, f.rotation, f.translation, True))
    for camera, image, R, t in _bag_frames(bag_step):
        for marker in (ICAO, DECK):
            fit = _fit(cache, camera, marker, image, R, t * marker.height / DECK.height, 1.0)
            out['bag'].append(_verdict(fit, R, t, marker == DECK))
    return out


def _bag_frames(step: int):
    """Yield (camera, image, R, t) of every ``step``-th bags/harder frame with the H in view."""
    if step <= 0 or not BAG.exists():
        return
    from helipad_pose.core.image import message_to_array
    from helipad_pose.ros import bags
    from helipad_pose.ros.stamps import stamp_to_ns
    images, truths, cameras = {}, {}, {}
    with bags.open_reader(BAG) as reader:
        for conn, _, raw in bags.messages(reader):
            msg = reader.deserialize(raw, conn.msgtype)
            stamp = stamp_to_ns(msg.header.stamp)
            if conn.topic.endswith('image_raw'):
                images[stamp] = message_to_array(msg)[0]
            elif conn.topic.endswith('camera_info'):
                cameras[stamp] = Camera.from_camera_info(msg)
            elif 'ground_truth' in conn.topic:
                p, o = msg.pose.position, msg.pose.orientation
                truths[stamp] = (matrix_from_quaternion([o.x, o.y, o.z, o.w]),
                                 np.array([p.x, p.y, p.z]))
    for i, stamp in enumerate(sorted(images)):
        if i % step or stamp not in truths or stamp not in cameras:
            continue
        (R, t), camera = truths[stamp], cameras[stamp]
        px = camera.project(DECK.corners @ R.T + t)
        if px.min() >= 5 and px[:, 0].max() <= camera.width - 5 \
                and px[:, 1].max() <= camera.height - 5:
            yield camera, images[stamp], R, t


def proportions_table(rows: dict) -> list[str]:
    lines = ['| set | the wrong marking: fits, refused by the proportions, refused by '
             'is_consistent(8) (range error, median) | the right one: fits, refused by the '
             'proportions, by is_consistent(8) |', '| --- | --- | --- |']
    for name, rs in rows.items():
        cells = []
        for right in (False, True):
            fits = [r for r in rs if r['right'] == right and not r['refused']]
            if not fits:
                cells.append('-')
                continue
            cell = (f'{len(fits)}, {sum(r["flagged"] for r in fits)}, '
                    f'{sum(not r["consistent"] for r in fits)}')
            if not right:
                cell += f' ({100 * np.median([abs(r["range"]) for r in fits]):.0f} %)'
            cells.append(cell)
        lines.append(f'| {name} | {cells[0]} | {cells[1]} |')
    return lines


def condition_rows(frames: int, conditions: tuple[str, ...] = tuple(CONDITIONS)) -> dict:
    """Return per condition and mode (``rigid``, ``now``) the fits' outcomes."""
    cv2.setNumThreads(1)
    cache: dict = {}
    estimators: dict = {}
    rigid = PhotometricConfig(row_shift_evidence=math.inf)
    out = {}
    for condition in conditions:
        out[condition] = {'rigid': [], 'now': []}
        for k in range(frames):
            f = frame(k)
            est = estimators.setdefault(id(f.camera), Estimator(f.camera))
            image = condition_frame(condition, k).image
            det = est.process(image)
            start = (det.rotation, det.position) if det is not None \
                else (f.rotation, f.translation)
            gray = est.prepare(image)
            for mode, config in (('rigid', rigid), ('now', None)):
                fit = _fit(cache, f.camera, ICAO, gray, *start, f.imaging.blur_sigma, config)
                out[condition][mode].append(
                    _outcome(fit, f.rotation, f.translation, mode == 'now'))
    return out


def _outcome(fit, R: np.ndarray, t: np.ndarray, checks: bool) -> dict | None:
    """Return a fit's errors, whether it is published and whether 3 σ covers it."""
    if fit is None:
        return None
    if np.trace(fit.rotation.T @ R) < np.trace(fit.rotation.T @ R @ HALF_TURN):
        R = R @ HALF_TURN
    e = np.concatenate([fit.translation - t, log_so3(fit.rotation @ R.T)])
    C = fit.covariance
    sigma_deg = math.degrees(math.sqrt(max(float(np.linalg.eigvalsh(C[3:, 3:])[-1]), 0.0)))
    sigma_range = math.sqrt(max(float(np.linalg.eigvalsh(C[:3, :3])[-1]), 0.0)) \
        / float(np.linalg.norm(t))
    pos = relative_position_error(fit.translation, t)
    rot = orientation_error_deg(fit.rotation, R)
    return {'wrong': bool(pos > WRONG_RANGE_SHARE or rot > WRONG_DEG),
            'published': bool(fit.is_consistent(max_chi2_per_dof=MAX_CHI2,
                                                check_proportions=checks)
                              and sigma_deg <= MAX_SIGMA_DEG
                              and sigma_range <= MAX_SIGMA_RANGE),
            'covered': bool(np.all(np.abs(e) <= 3 * np.sqrt(np.clip(np.diag(C), 0, None)))),
            'rows': fit.row_shifts is not None and fit.row_shifts.applied}


def conditions_table(rows: dict) -> list[str]:
    lines = ['| condition | frames | fits | wrong | published | wrong published | 3 σ covers '
             '(published) | rows fitted |', '| --- | --- | --- | --- | --- | --- | --- | --- |']
    for condition, modes in rows.items():
        cells = {}
        for mode in ('rigid', 'now'):
            fits = [r for r in modes[mode] if r is not None]
            pub = [r for r in fits if r['published']]
            cells[mode] = (len(fits), sum(r['wrong'] for r in fits), len(pub),
                           sum(r['wrong'] for r in pub),
                           f'{100 * np.mean([r["covered"] for r in pub]):.0f} %' if pub
                           else '-', sum(r['rows'] for r in fits))
        lines.append(f'| {condition} | {len(modes["now"])} | '
                     + ' | '.join(f'{a} -> {b}' for a, b in zip(cells['rigid'], cells['now']))
                     + ' |')
    return lines
