# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The package's plots (matplotlib): titles, labels, legends that show what they name, PNGs."""

import math

import cv2
from helipad_pose.tools.plots import line_figure, plot
import numpy as np
import pytest


SERIES = [('true height', [0.0, 1.0, math.nan, 3.0], [20.0, 15.0, 10.0, 5.0], '-', 0),
          ('frame: H detected', [0.0, 1.0, 2.0], [20.0, 15.0, 10.0], 'o', 2),
          ('', [0.5], [17.0], 'o', 3),
          ('frame: H hidden', [], [], 'o', 1),
          ('touchdown', [3.0], [5.0], 'O', 3)]


def test_a_line_figure_has_its_title_labels_and_a_legend_of_what_it_draws():
    fig = line_figure(SERIES, 'descent', 'time since LAND (s)', 'height (m)',
                      vlines=('events', [(0.5, 'Init Complete'), (2.5, 'Target Lost')]))
    ax, = fig.axes
    assert (ax.get_title(), ax.get_xlabel(), ax.get_ylabel()) == \
        ('descent', 'time since LAND (s)', 'height (m)')
    legend = ax.get_legend()
    texts = [t.get_text() for t in legend.get_texts()]
    # Left out: the unnamed series and the empty one.
    assert texts == ['true height', 'frame: H detected', 'touchdown', 'events']
    handles = dict(zip(texts, legend.legend_handles))
    assert handles['true height'].get_linestyle() == '-'
    assert handles['true height'].get_marker() in ('None', '', None)
    # Points show their marker in the legend, and no line.
    for name in ('frame: H detected', 'touchdown'):
        assert handles[name].get_marker() == 'o' and handles[name].get_linestyle() == 'None'
    assert handles['touchdown'].get_markersize() > handles['frame: H detected'].get_markersize()
    # The line leaves out the non-finite sample rather than drawing through it.
    line = ax.get_lines()[0]
    np.testing.assert_array_equal(line.get_xdata(), [0.0, 1.0, 3.0])
    # Each event line is named where it stands.
    assert sorted(t.get_text() for t in ax.texts) == ['Init Complete', 'Target Lost']


def test_equal_aspect_and_log_scale():
    fig = line_figure([('track', [0, 4], [0, 1], '-')], 'top view', 'east (m)', 'north (m)',
                      equal_aspect=True)
    assert fig.axes[0].get_aspect() == pytest.approx(1.0)
    fig = line_figure([('e', [1, 2], [0.01, 1.0], 'o')], 'errors', 'range (m)', 'error (%)',
                      yscale='log')
    assert fig.axes[0].get_yscale() == 'log'


def test_plot_writes_a_png_of_the_size_asked(tmp_path):
    path = plot(tmp_path / 'p.png', SERIES, 'descent', 'time (s)', 'height (m)', size=(800, 480))
    image = cv2.imread(str(path))
    assert image is not None and image.shape == (480, 800, 3)
    # Not a blank picture: the axes, lines and text darken part of it.
    assert (image.min(axis=2) < 128).mean() > 0.01


def test_no_finite_data_still_gives_a_labelled_figure(tmp_path):
    fig = line_figure([('estimate', [], [], 'o'), ('nan', [math.nan], [math.nan], '-')],
                      'Position error vs range', 'range (m)', 'position error (% of range)')
    assert fig.axes[0].get_title() == 'Position error vs range'
    path = plot(tmp_path / 'e.png', [('estimate', [], [], 'o')], 't', 'x', 'y')
    assert cv2.imread(str(path)) is not None
