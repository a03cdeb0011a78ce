# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The plots of a flight, drawn from its record alone (any autopilot)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..plots import figure, plot, save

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


def plot_on_pad(r: FlightResult, path: Path, zoom_m: float = 0.6) -> Path:
    """Top view in a moving pad's frame: the descent as the deck sees it, and its last metres.

    The pad's levelled axes (its cross arm x to the right, its heading y up), the H's outline,
    the vehicle's track relative to it from LAND to the touchdown; beside it the last 2 m of
    the descent within ``zoom_m`` of the centre, the points coloured by height.
    """
    tr = np.array(r.track_on_pad)
    outline = np.array(r.pad['outline_xy'])
    x, y = r.touchdown['pad_frame_xy_m']
    fig, (whole, near) = figure((1040, 540), ncols=2)
    for ax in (whole, near):
        ax.plot(outline[:, 0], outline[:, 1], '-', color='tab:green', linewidth=1.5,
                label='the H')
        ax.set_xlabel("along the pad's cross arm, x (m)")
        ax.set_ylabel('along its heading, y (m)')
    whole.plot(tr[:, 1], tr[:, 2], '-', color='tab:blue', linewidth=1.5,
               label='vehicle, from LAND')
    whole.plot(tr[:1, 1], tr[:1, 2], 'o', color='tab:orange', markersize=9,
               markeredgecolor='white', label='LAND start')
    low = tr[:, 3] <= 2.0
    dots = near.scatter(tr[low, 1], tr[low, 2], c=tr[low, 3], s=8, cmap='viridis',
                        label='vehicle, below 2 m')
    for ax, where in ((whole, 'best'), (near, 'lower left')):
        ax.plot([x], [y], 'o', color='tab:red', markersize=9, markeredgecolor='white',
                label=f'touchdown, {r.touchdown["error_m"]:.3f} m off')
        ax.legend(loc=where, fontsize='small', framealpha=0.85)
    whole.set_aspect('equal', adjustable='datalim')
    near.set_xlim(-zoom_m, zoom_m)
    near.set_ylim(-zoom_m, zoom_m)
    near.set_aspect('equal', adjustable='box')
    fig.colorbar(dots, ax=near, label='height above the take-off point (m)')
    fig.suptitle(f"{_name(r)}, in the moving pad's frame: {r.pad.get('motion', '')}",
                 fontsize='medium')
    whole.set_title('from LAND to the touchdown', fontsize='medium')
    near.set_title(f'the last 2 m, within {zoom_m:g} m of the centre', fontsize='medium')
    return save(fig, path)
