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
    series = [('track', tr[:, 2], tr[:, 1], '-', 0)]
    if r.pad.get('outline_ne'):
        outline = np.array(r.pad['outline_ne'])
        series.append(('pad (H)', outline[:, 1], outline[:, 0], '-', 2))
    series += [('touchdown', [r.touchdown['east']], [r.touchdown['north']], 'o', 3),
               ('LAND start', [r.land_start['east']], [r.land_start['north']], 'o', 1)]
    return plot(path, series, f'top view: touchdown {r.touchdown["error_m"]:.2f} m from the '
                f'pad centre', 'east (m)', 'north (m)', size=(640, 640), equal_aspect=True)


def plot_altitude(r: FlightResult, path: Path) -> Path:
    """Height over time since LAND, frames marked detected / not detected / hidden."""
    tr = np.array(r.track)
    series = [('height', tr[:, 0], tr[:, 3], '-', 0)]
    if r.phases:
        ph = np.array(r.phases, dtype=float)
        det, hid = ph[:, 2] > 0, ph[:, 3] > 0
        series += [('frame: detected', ph[det, 0], ph[det, 1], 'o', 2),
                   ('frame: no detection', ph[~det & ~hid, 0], ph[~det & ~hid, 1], 'o', 3),
                   ('frame: H hidden', ph[hid, 0], ph[hid, 1], 'o', 1)]
    events = [(t, h, s) for t, h, s in r.statustexts if s.startswith('PrecLand')]
    for k, (t, h, s) in enumerate(events):   # grey lines, one legend row for all
        label = 'PrecLand events' if k == 0 else ''
        series.append((label, [t, t], [0, max(tr[:, 3])], '-', 4))
    return plot(path, series, 'descent: height and detection phases', 'time since LAND (s)',
                'height (m)', size=(800, 480))
