# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The moving-deck flights, one at a time, and their table for the README.

ArduCopter SITL and PX4 SITL landing on a pad that drives straight at 1.5, 3 and 5 m/s, on a
30 m circle at 2 m/s, and on a ship's deck that heaves, rolls and pitches; each with the
PLND_OPTIONS ``helipad-pose sim`` applies to a moving pad (5: moving target and the final
descent at LAND_SPEED) and without bit 0 (0), the circle also with bit 0 alone (1); the
vehicle flying along with the pad before LAND, or hovering while the pad drives off at the
LAND switch (with and without a gimbal); and PX4 at 1 m/s through both of its profiles. Two
of them are in the test suite (``test/test_sitl_deck.py``); this script flies them all (1-2
minutes each on two idle cores) and writes ``results.json`` and ``results.md`` (the README's
table) into ``--out``; ``--only`` flies some again and replaces their rows there.

    python scripts/deck_flights.py [--out out/deck_flights] [--only NAME ...] [--list]

Each flight's folder keeps its report, plots (``pad_frame.png``: the top view in the pad's
frame) and logs. Fly it alone on its ROS domain (``ROS_DOMAIN_ID``): the flights use
``/clock``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys

from helipad_pose.core.errors import HelipadError
from helipad_pose.tools.sim.fly_ardupilot import run_flight, SimOptions
from helipad_pose.tools.sim.fly_px4 import FlightOptions, fly_px4


SIX_AHEAD = {'pad_offset': (6.0, 0.0), 'pad_yaw_deg': 30.0, 'rate_hz': 10.0}
DECK = {'deck_heave': (0.5, 8.0), 'deck_roll': (5.0, 10.0), 'deck_pitch': (3.0, 7.0)}


def _copter(what: str, start: str, options: int, **kw) -> tuple[str, str, int, SimOptions]:
    follow = 10.0 if start == 'along' else 0.0
    return what, start, options, SimOptions(**SIX_AHEAD, follow_s=follow,
                                            extra_params={'PLND_OPTIONS': options}, **kw)


def flights() -> dict[str, tuple]:
    """Return name -> (what, start, PLND_OPTIONS or PX4 profile, options)."""
    out = {}
    for speed in (1.5, 3.0, 5.0):
        for opt in (5, 0):
            out[f'straight_{speed:g}_opt{opt}'] = _copter(
                f'straight {speed:g} m/s', 'along', opt, pad_velocity=(speed, 0.0))
    for opt in (5, 1, 0):
        out[f'circle_opt{opt}'] = _copter('30 m circle, 2 m/s', 'along', opt,
                                          pad_circle=(30.0, 2.0))
    for opt in (5, 0):
        out[f'deck_opt{opt}'] = _copter('1.5 m/s, heave 0.5 m, roll 5 deg, pitch 3 deg',
                                        'along', opt, pad_velocity=(1.5, 0.0), **DECK)
    for speed in (1.5, 3.0, 5.0):
        out[f'hover_{speed:g}'] = _copter(f'straight {speed:g} m/s', 'hovering', 5,
                                          pad_velocity=(speed, 0.0))
    out['hover_5_gimbal'] = _copter('straight 5 m/s, gimbal', 'hovering', 5,
                                    pad_velocity=(5.0, 0.0), gimbal=True)
    out['px4_local_ned'] = ('straight 1 m/s', 'hovering', 'px4_local_ned',
                            FlightOptions(pad_velocity=(1.0, 0.0)))
    out['px4_angles'] = ('straight 1 m/s', 'hovering', 'px4_angles, LTEST_MODE 0',
                         FlightOptions(pad_velocity=(1.0, 0.0), profile='px4_angles'))
    out['px4_hacc_4'] = ('straight 1 m/s, PLD_HACC_RAD 4', 'hovering', 'px4_local_ned',
                         FlightOptions(pad_velocity=(1.0, 0.0), px4_params={'PLD_HACC_RAD': 4}))
    return out


def fly(name: str, spec: tuple, out: Path) -> dict:
    """Fly one; its row (or the error that stopped it)."""
    what, start, setting, options = spec
    folder = out / name
    row = {'name': name, 'what': what, 'start': start, 'setting': setting}
    try:
        if isinstance(options, FlightOptions):
            r = fly_px4(options, folder, progress=lambda s: print(f'  {s}', flush=True))
        else:
            r = run_flight(options, folder, progress=lambda s: print(f'  {s}', flush=True))
    except HelipadError as err:
        return {**row, 'error': str(err)}
    td = r.touchdown
    lost = [t for t, _, s in r.statustexts if 'Target Lost' in s]
    return {**row, 'landed': td.get('landed', True), 'error_m': td['error_m'],
            'pad_frame_xy_m': td['pad_frame_xy_m'], 'height_m': td.get('height_m'),
            'time_to_land_s': r.time_to_land_s, 'last_detection_m': r.last_detection_height,
            'target_lost': len(lost), 'speedup': round(r.speedup_measured, 2)}


def table(rows: list[dict]) -> str:
    """Return the rows as the README's Markdown table."""
    lines = ['| flight | start | setting | touchdown, pad frame | H last seen | Target Lost |',
             '| --- | --- | --- | --- | --- | --- |']
    for r in rows:
        if 'error' in r:
            result = f'failed: {r["error"]}'
        elif not r['landed']:
            result = f'not landed: hovered at {r["height_m"]:.1f} m, {r["error_m"]:.2f} m off'
        else:
            result = f'{r["error_m"]:.3f} m'
        setting = r['setting'] if isinstance(r['setting'], str) \
            else f'PLND_OPTIONS {r["setting"]}'
        lines.append(f'| {r["what"]} | {r["start"]} | {setting} | {result} | '
                     f'{r.get("last_detection_m")} m | {r.get("target_lost", "")} |')
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    """Fly the flights (``--only``: those named) and write their table; 1 if one of them failed."""
    p = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    p.add_argument('--out', default='out/deck_flights', type=Path)
    p.add_argument('--only', nargs='+', metavar='NAME', help='fly these alone')
    p.add_argument('--list', action='store_true', help='name the flights and stop')
    args = p.parse_args(argv)
    specs = flights()
    if args.list:
        print('\n'.join(specs))
        return 0
    unknown = sorted(set(args.only or ()) - set(specs))
    if unknown:
        p.error(f'no flight named {", ".join(unknown)} (--list names them)')
    args.out.mkdir(parents=True, exist_ok=True)
    done = _earlier(args.out / 'results.json')
    for name in args.only or specs:
        print(f'{name}: {specs[name][0]}, {specs[name][1]}', flush=True)
        done[name] = fly(name, specs[name], args.out)
        print(table([done[name]]).splitlines()[-1], flush=True)
        # Written after each flight, so that an interrupted series keeps what it flew.
        rows = [done[n] for n in specs if n in done]
        (args.out / 'results.json').write_text(json.dumps(rows, indent=1))
        (args.out / 'results.md').write_text(table(rows))
    print(table([done[n] for n in specs if n in done]), end='')
    return 1 if any('error' in done[n] for n in args.only or specs) else 0


def _earlier(path: Path) -> dict[str, dict]:
    """Return the rows of an earlier run in the same folder (``--only`` replaces its rows)."""
    if not path.exists():
        return {}
    return {row['name']: row for row in json.loads(path.read_text())}


if __name__ == '__main__':
    sys.exit(main())
