# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The package's plots: matplotlib figures written as PNG, one look for all of them.

Every figure has a title above the axes, axis labels with their units, a light grid, and a
legend whose entries show the line or the marker they name. Figures are made with
:class:`matplotlib.figure.Figure` and the Agg canvas, not ``pyplot``: no display, and no global
state, so flights and replays in threads may draw at the same time.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np


#: Colours by index, as the callers number them (tab10's blue, orange, green, red, grey).
COLOURS = ('tab:blue', 'tab:orange', 'tab:green', 'tab:red', 'tab:gray')
DPI = 100


def figure(size: tuple[int, int] = (720, 440), ncols: int = 1) -> tuple[Figure, list]:
    """Return a new figure of ``size`` (width, height) pixels and its ``ncols`` axes."""
    fig = Figure(figsize=(size[0] / DPI, size[1] / DPI), dpi=DPI, layout='constrained')
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, ncols, squeeze=False)[0]
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return fig, list(axes)


def save(fig: Figure, path: str | Path) -> Path:
    """Write ``fig`` as a PNG file; the path."""
    path = Path(path)
    fig.savefig(path, format='png')
    return path


def plot(path: str | Path, series: Sequence[tuple], title: str, xlabel: str, ylabel: str,
         **options: Any) -> Path:
    """Write a PNG plot of lines and points (:func:`line_figure`'s); the path."""
    return save(line_figure(series, title, xlabel, ylabel, **options), path)


def line_figure(series: Sequence[tuple], title: str, xlabel: str, ylabel: str,
                size: tuple[int, int] = (720, 440), equal_aspect: bool = False,
                vlines: tuple[str, Sequence[tuple[float, str]]] | None = None,
                yscale: str = 'linear') -> Figure:
    """Return a figure of lines and points.

    Args:
        series: (label, x, y, style[, colour index]) with style ``'-'`` (a line), ``'o'``
            (points) or ``'O'`` (a few large points: positions to mark); non-finite values are
            left out; an empty label, or nothing finite to draw, keeps it out of the legend.
        title: the title above the axes.
        xlabel: the x axis label, with its unit.
        ylabel: the y axis label, with its unit.
        size: (width, height) of the image, pixels.
        equal_aspect: one unit is as long on both axes (maps, top views).
        vlines: (legend label, [(x, text), ...]): dotted vertical lines, each with its text
            along it at the top, one legend entry for all (events in time).
        yscale: ``'linear'`` or ``'log'``.
    """
    fig, (ax,) = figure(size)
    for k, (label, x, y, style, *ci) in enumerate(series):
        colour = COLOURS[(ci[0] if ci else k) % len(COLOURS)]
        x, y = np.asarray(x, float), np.asarray(y, float)
        keep = np.isfinite(x) & np.isfinite(y)
        label = label if keep.any() else ''   # nothing drawn: nothing to name in the legend
        if style == '-':   # over the points: a track stays visible through its samples
            ax.plot(x[keep], y[keep], '-', color=colour, linewidth=1.5, zorder=2.5,
                    label=label or None)
        elif style == 'O':
            ax.plot(x[keep], y[keep], 'o', color=colour, markersize=9, markeredgecolor='white',
                    zorder=3, label=label or None)
        else:
            ax.plot(x[keep], y[keep], 'o', color=colour, markersize=3.5, label=label or None)
    if vlines is not None:
        for k, (x, text) in enumerate(vlines[1]):
            ax.axvline(x, color='0.5', linestyle=':', linewidth=1.2,
                       label=vlines[0] if k == 0 else None)
            ax.annotate(text, (x, 1.0), xycoords=('data', 'axes fraction'), rotation=90,
                        ha='right', va='top', fontsize='x-small', color='0.35',
                        xytext=(-2, -4), textcoords='offset points')
    ax.set_title(title)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_yscale(yscale)
    if equal_aspect:
        ax.set_aspect('equal', adjustable='datalim')
    if ax.get_legend_handles_labels()[1]:
        ax.legend(loc='best', fontsize='small', framealpha=0.85)
    return fig
