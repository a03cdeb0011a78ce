# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The one parameter table.

Its checks, the shipped parameter files, and one file for both executables (a ``/**``
section) in the node, the bridge and replay.
"""

import math
from pathlib import Path

from helipad_pose import HMarker, MarkerError
from helipad_pose.core.params import (BRIDGE_PARAMS, checked_values, default_values,
                                      marker_from_values, MARKER_PARAMS, NODE_PARAMS, Param,
                                      unknown_names)
from helipad_pose.core.pipeline import PipelineConfig
import pytest
import yaml


CONFIG = Path(__file__).resolve().parents[1] / 'config'


def _section(data: dict, name: str) -> dict:
    return data.get(name, {}).get('ros__parameters', {})


def test_shipped_parameter_file_states_every_default_once():
    data = yaml.safe_load((CONFIG / 'helipad_pose.yaml').read_text())
    assert list(data) == ['/**']   # no node-name section: it would win over -p overrides
    values = _section(data, '/**')
    assert set(values) == set(NODE_PARAMS) | set(BRIDGE_PARAMS)
    for table in (NODE_PARAMS, BRIDGE_PARAMS):
        for name, default in default_values(table).items():
            assert values[name] == (pytest.approx(default) if isinstance(default, list)
                                    else default), name


def test_marker_defaults_are_the_icao_h():
    assert marker_from_values({}) == HMarker()
    deck = yaml.safe_load((CONFIG / 'helideck.yaml').read_text())
    assert marker_from_values(_section(deck, '/**')) == HMarker.helideck()


@pytest.mark.parametrize('name, value, words', [
    ('marker.height', -1.0, 'marker.height must be in [0.005, 100]'),
    ('marker.stroke', 0.0, 'marker.stroke must be in [0.0005, 50]'),
    ('max_reprojection_px', math.nan, 'max_reprojection_px must be in'),
    ('method', 'magic', 'method must be one of robust, paper'),
    ('heading_hint', [0.0, 1.0], 'heading_hint must be 3 finite numbers'),
    ('camera.rpy', [0.0, math.inf, 0.0], 'camera.rpy must be 3 finite numbers'),
    ('qos_depth', 2.5, 'qos_depth must be an integer'),
    ('subscribe_compressed', 1, 'subscribe_compressed must be true or false'),
])
def test_node_values_are_checked_with_their_name(name, value, words):
    with pytest.raises(ValueError, match=words.replace('[', r'\[').replace(']', r'\]')):
        checked_values(NODE_PARAMS, {name: value})


@pytest.mark.parametrize('name, value', [('baud', 'fast'), ('max_age_s', -1.0),
                                         ('max_rate_hz', math.nan), ('profile', 'px5'),
                                         ('target_system', 256)])
def test_bridge_values_are_checked(name, value):
    with pytest.raises(ValueError, match=name):
        checked_values(BRIDGE_PARAMS, {name: value})


def test_checks_normalise_and_ignore_names_of_others():
    v = checked_values(NODE_PARAMS, {'camera.translation': (1, 2, 3), 'use_sim_time': True})
    assert v['camera.translation'] == [1.0, 2.0, 3.0]
    assert 'use_sim_time' not in v
    assert unknown_names(['marker.height', 'connection', 'use_sim_time', 'markr.height']) == [
        'markr.height']


def test_inconsistent_marker_is_refused():
    with pytest.raises(MarkerError):
        marker_from_values({'marker.width': 0.7})   # two 0.4 m legs do not fit in 0.7 m


def test_any_marker_size_from_a_centimetre():
    """Take any H from 1 cm to 100 m; smaller, or with strokes that do not fit, say why."""
    for height in (0.01, 0.04877, 100.0):
        dims = {'marker.height': height, 'marker.width': 0.6 * height,
                'marker.stroke': height * 0.4 / 3, 'marker.crossbar': height * 0.4 / 3}
        assert marker_from_values(dims) == HMarker(height, 0.6 * height, height * 0.4 / 3,
                                                   height * 0.4 / 3)
        assert PipelineConfig.from_values(dims).marker.height == height
    with pytest.raises(ValueError, match=r'marker.height must be in \[0.005, 100\]'):
        marker_from_values({'marker.height': 0.004, 'marker.width': 0.003,
                            'marker.stroke': 0.0005, 'marker.crossbar': 0.0005})
    with pytest.raises(MarkerError, match='narrower than the width'):
        marker_from_values({'marker.height': 0.04877, 'marker.width': 0.03,
                            'marker.stroke': 0.016, 'marker.crossbar': 0.0065})


def test_every_number_has_a_range_and_every_string_choice_is_stated():
    for table in (NODE_PARAMS, BRIDGE_PARAMS):
        for p in table.values():
            assert isinstance(p, Param) and p.description
            if isinstance(p.default, (int, float)) and not isinstance(p.default, bool):
                assert p.bounds is not None, p.name
                assert p.bounds[0] <= p.default <= p.bounds[1], p.name
            if p.choices is not None:
                assert p.default in p.choices, p.name


def test_choices_are_the_cores_own():
    from helipad_pose.core.detection import DetectorConfig
    from helipad_pose.core.autopilot import PROFILES
    from helipad_pose.core.pose import METHODS
    assert NODE_PARAMS['method'].choices == METHODS
    assert BRIDGE_PARAMS['profile'].choices == PROFILES
    for polarity in NODE_PARAMS['polarity'].choices:
        DetectorConfig(polarity=polarity)
    with pytest.raises(ValueError):
        DetectorConfig(polarity='grey')


def test_replay_reads_the_shared_file_and_refuses_typos(tmp_path):
    from helipad_pose.tools.replay import load_params_file, ReplayError
    params = load_params_file(CONFIG / 'helipad_pose.yaml')
    assert set(params) == set(NODE_PARAMS)
    assert load_params_file(CONFIG / 'helideck.yaml')['marker.width'] == 3.0
    typo = tmp_path / 'typo.yaml'
    typo.write_text('/**:\n  ros__parameters:\n    marker.hieght: 4.0\n')
    with pytest.raises(ReplayError, match='marker.hieght'):
        load_params_file(typo)


@pytest.mark.ros
def test_one_file_configures_the_node_and_the_bridge():
    """Check that config/helideck.yaml's /** section reaches both executables.

    The node measures and the bridge reports the size of the same H.
    """
    from helipad_pose.ros.bridge import MavlinkBridge
    from helipad_pose.ros.node import HelipadPoseNode
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx, args=['--ros-args', '--params-file', str(CONFIG / 'helideck.yaml')])
    nodes = []
    try:
        nodes.append(HelipadPoseNode(context=ctx))
        nodes.append(MavlinkBridge(context=ctx))
        assert nodes[0].config.marker == HMarker.helideck()
        deck = HMarker.helideck()
        bridge_marker = {n: nodes[1].get_parameter(n).value for n in MARKER_PARAMS}
        assert bridge_marker == {'marker.height': deck.height, 'marker.width': deck.width,
                                 'marker.stroke': deck.stroke, 'marker.crossbar': deck.crossbar}
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.shutdown(context=ctx)
