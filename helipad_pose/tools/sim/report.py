# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The record of one flight, the same for every autopilot: what it measured, as text and JSON.

Positions are true (the simulator's) in the world NED frame from the take-off point, metres;
times are flight-clock seconds since the LAND switch. :func:`write_report` leaves
``report.json``, ``summary.txt``, ``track.png`` and ``altitude.png`` in the flight's folder.
"""

from __future__ import annotations

import contextlib
from dataclasses import asdict, dataclass, field
import json
import math
from pathlib import Path
from typing import Any, NamedTuple, Sequence

import numpy as np

from .camera import detection_errors, FrameRecord
from .deck import describe
from .world import NED_R_MARKER_NORTH, on_pad, pad_in_body_frd, VehiclePose, World


class TrackPoint(NamedTuple):
    """One true position of the vehicle: flight-clock seconds, metres north, east, up."""

    time_s: float
    north: float
    east: float
    height: float


#: Height bands (m) the node's pose error is summarised over.
ERROR_BANDS = ((0.0, 3.0), (3.0, 8.0), (8.0, 30.0))


@dataclass
class FlightResult:
    """What one flight measured (JSON-serialisable through :meth:`to_dict`)."""

    options: dict
    autopilot: str = ''
    profile: str | None = None                       # None: the baseline, no camera or bridge
    setup: str = ''                                  # the autopilot's own set-up, one line
    pad: dict = field(default_factory=dict)          # at touchdown: north, east, yaw, outline
    land_start: dict = field(default_factory=dict)   # sim time, position, offset to the pad
    touchdown: dict = field(default_factory=dict)    # position, error to the pad centre
    time_to_land_s: float = math.nan                 # LAND switch -> touchdown, flight clock
    frames: int = 0
    frames_skipped: int = 0
    frame_rate_hz: float = math.nan                  # per flight-clock second, during LAND
    detections: int = 0
    node_error_m: dict = field(default_factory=dict)  # median |node pose - truth| per band
    targets_sent: int = 0
    latency_ms: dict = field(default_factory=dict)   # camera (true pose) -> autopilot socket
    fault: dict = field(default_factory=dict)        # the injected fault and what it did
    speedup_measured: float = math.nan               # flight clock / wall time during LAND
    speedups: list = field(default_factory=list)     # automatic changes during LAND
    statustexts: list = field(default_factory=list)  # [time since LAND, height, text]
    hidden: dict = field(default_factory=dict)
    last_detection_height: float | None = None
    last_target_height: float | None = None          # of the last LANDING_TARGET's image
    bridge: dict = field(default_factory=dict)       # the bridge's last diagnostics
    extras: dict = field(default_factory=dict)       # the autopilot's own figures
    notes: list = field(default_factory=list)        # ... and their summary lines
    track: list = field(default_factory=list)        # [t, north, east, height]
    track_on_pad: list = field(default_factory=list)  # a moving pad's: [t, x, y, height]
    phases: list = field(default_factory=list)       # [t, height, detected, hidden]
    node: list = field(default_factory=list)         # the node's diagnostics: NODE_FIELDS
    blind: dict = field(default_factory=dict)        # the longest run of H in view, no pose

    def to_dict(self) -> dict:
        return asdict(self)


def land_start(pose: VehiclePose, world: World) -> dict:
    """Describe where the descent starts: position, height and the pad's offset."""
    pad = world.pad_at(pose.time_s)
    d = pad.position_ned - pose.position_ned
    return {'north': round(float(pose.position_ned[0]), 3),
            'east': round(float(pose.position_ned[1]), 3),
            'height': round(pose.height, 3),
            'horizontal_offset_m': round(float(math.hypot(d[0], d[1])), 3),
            'pad_in_body_frd': [round(float(v), 3) for v in pad_in_body_frd(pose, pad)]}


def add_touchdown(result: FlightResult, track: Sequence[TrackPoint], world: World,
                  land_t0: float, landed: bool = True) -> None:
    """Add the touchdown, the pad there and then, and the track since 2 s before LAND.

    The touchdown instant is the first sample within 5 cm of the resting height (the body
    origin sits a few centimetres above the ground on the landing gear); the touchdown point
    is the vehicle there and then in the pad's frame at that instant (``pad_frame_xy_m``: along
    the marker's x and y axes, levelled), so a pad that drives on after the contact (SITL's
    ground does not move with it) is scored where the gear met the deck. ``resting_error_m``
    is the vehicle at rest against the pad then (the same point, less the slide after the
    contact, for a pad that does not move). A descent that stalled (``landed`` False) is
    scored at its last sample, ``touchdown['landed']`` False.
    """
    descent = [s for s in track if s.time_s >= land_t0]
    if not descent:
        raise ValueError('no true position during the descent')
    ground = min(s.height for s in descent)
    first = next(s for s in descent if s.height <= ground + 0.05) if landed else descent[-1]
    last = descent[-1]
    pad = world.pad_at(first.time_s)
    x, y = on_pad(pad, np.array([first.north, first.east, -first.height]))
    err_n, err_e = first.north - pad.position_ned[0], first.east - pad.position_ned[1]
    rest = world.pad_at(last.time_s).position_ned
    result.touchdown = {'north': round(first.north, 3), 'east': round(first.east, 3),
                        'time_s': round(first.time_s - land_t0, 3),
                        'error_north_m': round(float(err_n), 3),
                        'error_east_m': round(float(err_e), 3),
                        'pad_frame_xy_m': [round(float(x), 3), round(float(y), 3)],
                        'error_m': round(float(math.hypot(x, y)), 3),
                        'resting_error_m': round(float(math.hypot(last.north - rest[0],
                                                                  last.east - rest[1])), 3),
                        'resting_height_m': round(ground, 3), 'landed': landed,
                        'height_m': round(first.height, 3)}
    result.time_to_land_s = round(first.time_s - land_t0, 2)
    heading = pad.rotation_ned_marker @ NED_R_MARKER_NORTH.T    # the pad's turn about down
    yaw = math.atan2(heading[1, 0], heading[0, 0])
    result.pad = {'north': round(float(pad.position_ned[0]), 3),
                  'east': round(float(pad.position_ned[1]), 3),
                  'yaw_deg': round(math.degrees(yaw), 2),
                  'motion': describe(world.pad),
                  'moving_since_s': None if world.epoch_s is None
                  else round(world.epoch_s - land_t0, 3),
                  'outline_ne': world.outline_ned(first.time_s)[:, :2].round(3).tolist()}
    result.track = [[round(s.time_s - land_t0, 3), round(s.north, 3), round(s.east, 3),
                     round(s.height, 3)] for s in track if s.time_s >= land_t0 - 2]
    if world.epoch_s is not None and describe(world.pad):
        # A moving pad: the descent seen from the deck, until the touchdown.
        outline = world.scene.marker.polygon()
        result.pad['outline_xy'] = np.vstack([outline, outline[:1]]).round(3).tolist()
        result.track_on_pad = [
            [round(s.time_s - land_t0, 3),
             *(round(v, 3) for v in on_pad(world.pad_at(s.time_s),
                                           np.array([s.north, s.east, -s.height]))),
             round(s.height, 3)]
            for s in track if land_t0 - 2 <= s.time_s <= first.time_s]


def add_camera(result: FlightResult, frames: list[FrameRecord], detections: dict[int, Any],
               targets: list[tuple[int, Any]], world: World, land_t0: float,
               hide_window: tuple[float, float] | None = None) -> None:
    """Add the camera's, the node's and the relay's share of the record.

    Args:
        result: the record to fill.
        frames: every published frame.
        detections: the node's poses by image stamp.
        targets: (arrival ns on the flight clock, LANDING_TARGET) as the relay passed them.
        world: the pad (for the node's pose error).
        land_t0: the LAND switch, flight-clock seconds.
        hide_window: when the H was hidden, flight-clock seconds.
    """
    detected = set(detections)
    result.frames = len(frames)
    result.detections = len(detected)
    landing = [f for f in frames if f.time_s >= land_t0]
    if len(landing) > 1:
        result.frame_rate_hz = round((len(landing) - 1) / (landing[-1].time_s - landing[0].time_s),
                                     2)
    result.phases = [[round(f.time_s - land_t0, 3), round(f.height, 3), f.stamp_ns in detected,
                      f.hidden] for f in frames if f.time_s >= land_t0 - 2]
    seen = [f for f in landing if f.stamp_ns in detected]
    result.last_detection_height = round(seen[-1].height, 2) if seen else None
    errors = np.array(detection_errors(frames, detections, world)).reshape(-1, 2)
    for lo, hi in ERROR_BANDS:
        sel = errors[(errors[:, 0] >= lo) & (errors[:, 0] < hi), 1]
        if sel.size:
            result.node_error_m[f'{lo:g}-{hi:g} m'] = round(float(np.median(sel)), 4)
    _add_targets(result, frames, targets)
    if hide_window is not None:
        _add_hidden(result, frames, detected, targets, land_t0, hide_window)


#: What :func:`add_node` keeps of each of the node's diagnostics (after the time since LAND,
#: the level and the message), by the node's keys.
NODE_FIELDS = ('frames received', 'frames lost before the node (from stamp gaps)',
               'dropped frames', 'rejected frames', 'processed rate (Hz)',
               'processing latency median (ms)', 'processing latency max (ms)', 'tracking',
               'last rejection')


def add_node(result: FlightResult, reports: Sequence[Any], frames: list[FrameRecord],
             land_t0: float) -> None:
    """Add what the node said in ``/diagnostics`` from 2 s before LAND, and the blind spell.

    ``reports``: the node's (:class:`~.ros_side.Report`), stamped with its clock, which
    follows the flight's (``use_sim_time``); the frames' stamps map it to the flight clock.
    The blind spell: the longest run of frames with the whole H in view and no pose from the
    node, with what the node said during it (a flight that loses its pad shows why here).
    """
    if not frames:
        return
    offset = frames[0].stamp_ns * 1e-9 - frames[0].time_s
    rows = [[round(r.stamp_ns * 1e-9 - offset - land_t0, 2), r.level, r.message,
             *(r.values.get(k, '') for k in NODE_FIELDS)] for r in reports]
    result.node = [row for row in rows if row[0] >= -2.0]
    in_view = {round(f.time_s - land_t0, 3): f.in_view for f in frames}
    phases, start, best = result.phases, None, (0, 0)     # phases: [t, height, detected, hidden]
    for i, (t, _, detected, hidden) in enumerate(phases + [[math.inf, 0, True, False]]):
        if t >= 0 and in_view.get(t, False) and not (detected or hidden):
            start = i if start is None else start
        elif start is not None:
            best, start = max(best, (start, i), key=lambda b: b[1] - b[0]), None
    if best[1] > best[0]:
        t0, t1 = phases[best[0]][0], phases[best[1] - 1][0]
        before = [row for row in result.node if row[0] <= t0] or result.node[:1]
        after = [row for row in result.node if row[0] >= t1] or result.node[-1:]
        counts = {}
        if before and after:
            for k, key in enumerate(NODE_FIELDS[:4], start=3):
                with contextlib.suppress(ValueError):
                    counts[key] = int(after[0][k]) - int(before[-1][k])
        said = sorted({f'{row[2]}; {row[-2]}: {row[-1]}' for row in result.node
                       if t0 <= row[0] <= t1 + 1.5})
        result.blind = {'frames': best[1] - best[0], 'from_s': t0, 'to_s': t1,
                        'height_m': phases[best[0]][1], 'node_counts': counts,
                        'node_said': said[:6]}


def _add_targets(result: FlightResult, frames: list[FrameRecord],
                 targets: list[tuple[int, Any]]) -> None:
    # Camera-to-autopilot delay: from the instant the image's stamp claims to the
    # LANDING_TARGET's arrival at the autopilot's socket, on the flight clock; and the true
    # age, from the instant the picture was taken (they differ when the camera's clock is off
    # or the picture is a repeat).
    result.targets_sent = len(targets)
    by_usec = _frames_by_usec(frames)
    sent = [by_usec[m.time_usec] for _, m in targets if m.time_usec in by_usec]
    if sent:
        result.last_target_height = round(sent[-1].height, 2)
    delays = np.array([(arrival - m.time_usec * 1000) / 1e6 for arrival, m in targets])
    true_ages = np.array([(arrival - by_usec[m.time_usec].taken_ns) / 1e6
                          for arrival, m in targets if m.time_usec in by_usec])
    if delays.size:
        result.latency_ms = {
            'median': round(float(np.median(delays)), 1),
            'p90': round(float(np.percentile(delays, 90)), 1),
            'max': round(float(delays.max()), 1),
            'true_age_max': round(float(true_ages.max()), 1) if true_ages.size else None,
            'render_wall_median': round(float(np.median([f.render_ms for f in frames])), 1)}


def _add_hidden(result: FlightResult, frames: list[FrameRecord], detected: set[int],
                targets: list[tuple[int, Any]], land_t0: float,
                window: tuple[float, float]) -> None:
    h0, h1 = window
    hidden = [f for f in frames if f.hidden]
    by_usec = _frames_by_usec(frames)
    sent = [by_usec[m.time_usec] for _, m in targets if m.time_usec in by_usec]
    sent_hidden = [f for f in sent if f.hidden]
    after = [f.time_s for f in sent if f.time_s >= h1]
    result.hidden = {'start_s': round(h0 - land_t0, 3), 'end_s': round(h1 - land_t0, 3),
                     'hidden_frames': len(hidden),
                     'targets_from_hidden_frames': len(sent_hidden),
                     'detections_in_hidden_frames': len({f.stamp_ns for f in hidden} & detected),
                     'first_target_after_s': round(after[0] - h1, 3) if after else None}


def _frames_by_usec(frames: list[FrameRecord]) -> dict[int, FrameRecord]:
    """Index frames by their pose's stamp in whole microseconds, as LANDING_TARGET's time_usec.

    (The stamp the node's pose carries: the true instant unless the camera's clock is off.)
    """
    return {f.output_ns // 1000: f for f in frames}


def _since(offset_s: float | None) -> str:
    """When the pad started moving, from the LAND switch (flight clock seconds)."""
    return 'from LAND' if not offset_s else f'since {-offset_s:g} s before LAND'


def format_result(r: FlightResult) -> str:
    """Summarise a flight in a few human-readable lines."""
    pad = r.pad or {}
    xy = r.touchdown.get('pad_frame_xy_m', (math.nan, math.nan))
    lines = [f'{r.autopilot or "autopilot"}, profile: '
             f'{r.profile or "baseline (no camera, no bridge)"}; pad at '
             f'({pad.get("north", math.nan):g}, {pad.get("east", math.nan):g}) m N/E, yaw '
             f'{pad.get("yaw_deg", math.nan):g} deg at touchdown'
             + (f', {pad["motion"]} {_since(pad.get("moving_since_s"))}'
                if pad.get('motion') else '')
             + (f'; {r.setup}' if r.setup else ''),
             f'LAND from {r.land_start.get("height", math.nan):.1f} m, pad '
             f'{r.land_start.get("horizontal_offset_m", math.nan):.2f} m off the vertical',
             ('' if r.touchdown.get('landed', True) else
              f'NOT LANDED (the descent stalled at {r.touchdown.get("height_m")} m): ')
             + f'touchdown error {r.touchdown.get("error_m", math.nan):.3f} m in the '
             f"pad's frame (x {xy[0]:+.3f}, y {xy[1]:+.3f}; "
             f'N {r.touchdown.get("error_north_m", math.nan):+.3f}, '
             f'E {r.touchdown.get("error_east_m", math.nan):+.3f}); time to land '
             f'{r.time_to_land_s:.1f} s; flight clock / wall {r.speedup_measured:.2f}'
             + (f' (automatic speed-up: {len(r.speedups)} changes within {min(r.speedups):g}..'
                f'{max(r.speedups):g} as the load changed)' if r.speedups else '')]
    if r.profile:
        lat = r.latency_ms
        errors = ', '.join(f'{v * 1000:.0f} mm ({k})' for k, v in r.node_error_m.items())
        lines += [f'frames {r.frames} ({r.frame_rate_hz} Hz during LAND, {r.frames_skipped} '
                  f'skipped), detections {r.detections}, LANDING_TARGET sent {r.targets_sent}',
                  f'node pose against the truth, median: {errors or "no detections"}',
                  f'camera-to-autopilot delay (flight clock): median {lat.get("median")} ms '
                  f'(p90 {lat.get("p90")}, max {lat.get("max")}); render '
                  f'{lat.get("render_wall_median")} ms wall per frame',
                  f'last detection at {r.last_detection_height} m, last LANDING_TARGET from '
                  f'{r.last_target_height} m']
        if r.blind:
            b = r.blind
            counts = ', '.join(f'{k} {v:+d}' for k, v in b['node_counts'].items())
            lines.append(f'longest spell with the H in view and no pose: {b["frames"]} frames, '
                         f'{b["from_s"]:.2f}..{b["to_s"]:.2f} s from {b["height_m"]:.1f} m; the '
                         f'node meanwhile: {counts}; it said: ' + ' | '.join(b['node_said']))
        if r.hidden:
            lines.append(f'pad hidden {r.hidden["start_s"]:.1f}..{r.hidden["end_s"]:.1f} s: '
                         f'{r.hidden["targets_from_hidden_frames"]} targets from '
                         f'{r.hidden["hidden_frames"]} hidden frames; first target '
                         f'{r.hidden["first_target_after_s"]} s after it reappeared')
    lines += list(r.notes)
    return '\n'.join(lines) + '\n'


def write_report(r: FlightResult, out: Path) -> None:
    """``report.json``, ``summary.txt``, ``track.png``, ``altitude.png`` in ``out``.

    And ``pad_frame.png`` for a pad that moves.
    """
    from .figures import plot_altitude, plot_on_pad, plot_track

    (out / 'report.json').write_text(json.dumps(r.to_dict(), indent=1, default=float))
    (out / 'summary.txt').write_text(format_result(r))
    if r.track:
        plot_track(r, out / 'track.png')
        plot_altitude(r, out / 'altitude.png')
    if r.track_on_pad:
        plot_on_pad(r, out / 'pad_frame.png')
