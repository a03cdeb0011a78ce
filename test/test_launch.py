# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""launch/landing.launch.py, read from its syntax tree (``launch`` has no wheels to run it).

It must compile, start only executables the package installs (setup.py's console scripts),
set only parameters those executables declare (the one table), remap only topics the node
subscribes, name only files the package installs, and use every launch argument it declares.
"""

import ast
from pathlib import Path

from helipad_pose.core.params import BRIDGE_PARAMS, NODE_PARAMS
import pytest


ROOT = Path(__file__).resolve().parents[1]
LAUNCH = ROOT / 'launch' / 'landing.launch.py'
#: What each executable declares (rclpy adds use_sim_time to every node).
DECLARED = {'helipad_pose_node': set(NODE_PARAMS) | {'use_sim_time'},
            'mavlink_bridge': set(BRIDGE_PARAMS) | {'use_sim_time'}}


def _tree(path: Path) -> ast.Module:
    return ast.parse(path.read_text(), filename=str(path))


def _calls(tree: ast.AST, name: str) -> list[ast.Call]:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and (getattr(n.func, 'id', None) == name or getattr(n.func, 'attr', None) == name)]


def _keyword(call: ast.Call, name: str) -> ast.expr | None:
    return next((k.value for k in call.keywords if k.arg == name), None)


def _setup_keyword(name: str):
    setup = _calls(_tree(ROOT / 'setup.py'), 'setup')[0]
    return _keyword(setup, name)


@pytest.fixture(scope='module')
def tree():
    source = LAUNCH.read_text()
    compile(source, str(LAUNCH), 'exec')   # a syntax error fails here
    return ast.parse(source)


def _nodes(tree):
    nodes = _calls(tree, 'Node')
    assert nodes, 'no launch_ros Node in the launch file'
    return nodes


def test_it_starts_the_installed_node_and_bridge(tree):
    entry_points = ast.literal_eval(_setup_keyword('entry_points'))
    scripts = {line.split('=')[0].strip() for line in entry_points['console_scripts']}
    executables = []
    for node in _nodes(tree):
        assert ast.literal_eval(_keyword(node, 'package')) == 'helipad_pose'
        executables.append(ast.literal_eval(_keyword(node, 'executable')))
    assert sorted(executables) == ['helipad_pose_node', 'mavlink_bridge']
    assert set(executables) <= scripts


def test_it_sets_only_declared_parameters(tree):
    for node in _nodes(tree):
        executable = ast.literal_eval(_keyword(node, 'executable'))
        given = [e for e in _keyword(node, 'parameters').elts if isinstance(e, ast.Dict)]
        names = {ast.literal_eval(k) for d in given for k in d.keys}
        assert names and names <= DECLARED[executable], (executable, names)
    bridge = next(n for n in _nodes(tree)
                  if ast.literal_eval(_keyword(n, 'executable')) == 'mavlink_bridge')
    assert 'connection' in {ast.literal_eval(k) for e in _keyword(bridge, 'parameters').elts
                            if isinstance(e, ast.Dict) for k in e.keys}


def test_it_remaps_only_topics_the_node_subscribes(tree):
    subscribed = {ast.literal_eval(c.args[1])
                  for c in _calls(_tree(ROOT / 'helipad_pose' / 'ros' / 'node.py'),
                                  'create_subscription')}
    for node in _nodes(tree):
        remaps = _keyword(node, 'remappings')
        if remaps is None:
            continue
        sources = {ast.literal_eval(pair.elts[0]) for pair in remaps.elts}
        assert sources == {'image', 'image/compressed', 'camera_info'} <= subscribed


def _installed_files() -> set[str]:
    """Return the files setup.py installs under share/helipad_pose, relative to it.

    Each data_files entry is (destination, sources): the destination is evaluated with the
    package name, the sources' glob() patterns are expanded in the source tree.
    """
    installed = set()
    for pair in _setup_keyword('data_files').elts:
        destination = eval(compile(ast.Expression(pair.elts[0]), 'setup.py', 'eval'),
                           {'package_name': 'helipad_pose'})
        if not destination.startswith('share/helipad_pose'):
            continue
        folder = destination[len('share/helipad_pose'):].strip('/')
        for glob in _calls(pair.elts[1], 'glob'):
            for path in ROOT.glob(ast.literal_eval(glob.args[0])):
                installed.add(f'{folder}/{path.name}' if folder else path.name)
    return installed


def test_it_names_installed_files_only(tree):
    installed = _installed_files()
    assert 'launch/landing.launch.py' in installed
    joins = _calls(tree, 'join')
    assert joins
    for join in joins:
        parts = [ast.literal_eval(a) for a in join.args[1:]]
        assert '/'.join(parts) in installed, parts
    shares = _calls(tree, 'get_package_share_directory')
    assert [ast.literal_eval(c.args[0]) for c in shares] == ['helipad_pose']


def test_every_launch_argument_is_declared_and_used(tree):
    declared = {ast.literal_eval(c.args[0]) for c in _calls(tree, 'DeclareLaunchArgument')}
    used = {ast.literal_eval(c.args[0]) for c in _calls(tree, 'LaunchConfiguration')}
    assert declared == used == {'image', 'camera_info', 'connection', 'params_file',
                                'use_sim_time'}
    for arg in _calls(tree, 'DeclareLaunchArgument'):
        assert _keyword(arg, 'description') is not None
    defaults = {ast.literal_eval(c.args[0]): _keyword(c, 'default_value')
                for c in _calls(tree, 'DeclareLaunchArgument')}
    # The connection's default is the bridge's own.
    assert ast.literal_eval(defaults['connection']) == BRIDGE_PARAMS['connection'].default
