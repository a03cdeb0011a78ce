# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The two plots of a flight, drawn from its record alone (any autopilot)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..plots import plot

if TYPE_CHECKING:
    from .report import FlightResult


def plot_track(r: FlightResult, path: Path) -> Path:
    """Top view (east right, north up) of the track, the H outline and the touchdown point."""
    tr = np.array(r.track)
    series = [('true track', tr[:, 2], tr[:, 1], '-', 0)]
    if r.pad.get('outline_ne'):
        outline = np.array(r.pad['outline_ne'])
        series.append(('pad (H)', outline[:, 1], outline[:, 0], '-', 2))
    series += [('pad centre', [r.pad.get('east', np.nan)], [r.pad.get('north', np.nan)], 'O', 4),
               ('touchdown', [r.touchdown['east']], [r.touchdown['north']], 'O', 3),
               ('LAND start', [r.land_start['east']], [r.land_start['north']], 'O', 1)]
    return plot(path, series, f'{_name(r)}\ntouchdown {r.touchdown["error_m"]:.2f} m from the '
                'pad centre', 'east of the take-off point (m)', 'north of the take-off point (m)',
                size=(640, 640), equal_aspect=True)


def _name(r: FlightResult) -> str:
    return f'{r.autopilot or "flight"}, {r.profile or "baseline"}'


def plot_altitude(r: FlightResult, path: Path) -> Path:
    """Height over time since LAND, frames marked detected / not detected / hidden."""
    tr = np.array(r.track)
    series = [('true height', tr[:, 0], tr[:, 3], '-', 0)]
    if r.phases:
        ph = np.array(r.phases, dtype=float)
        det, hid = ph[:, 2] > 0, ph[:, 3] > 0
        series += [('frame: H detected', ph[det, 0], ph[det, 1], 'o', 2),
                   ('frame: no detection', ph[~det & ~hid, 0], ph[~det & ~hid, 1], 'o', 3),
                   ('frame: H hidden', ph[hid, 0], ph[hid, 1], 'o', 1)]
    events = [(t, s.removeprefix('PrecLand: ')) for t, _, s in r.statustexts
              if s.startswith('PrecLand')]
    return plot(path, series, f'{_name(r)}: height and what the camera saw',
                'time since LAND (s)', 'height above the take-off point (m)', size=(800, 480),
                vlines=('PrecLand events (STATUSTEXT)', events))
