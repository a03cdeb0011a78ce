# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The declared dependencies match what the code imports.

package.xml lists them by rosdep key, setup.py's install_requires by pip name.
"""

import ast
from pathlib import Path
import sys
from xml.etree import ElementTree

import yaml


ROOT = Path(__file__).resolve().parents[1]

# import name -> (pip requirement, rosdep key)
THIRD_PARTY = {
    'numpy': ('numpy', 'python3-numpy'),
    'cv2': ('opencv-python-headless', 'python3-opencv'),
    'yaml': ('PyYAML', 'python3-yaml'),
    'matplotlib': ('matplotlib', 'python3-matplotlib'),
    'pymavlink': ('pymavlink', 'python-pymavlink'),
    'rosbags': ('rosbags', 'python3-rosbags-pip'),
}
# Imported by pymavlink for serial links (the README's main example), not by our code.
INDIRECT = {'pyserial': 'python3-serial'}
# ROS packages: the rosdep key is the package name (launch, launch_ros, ament_index_python:
# the launch file's, installed with a full ROS install).
ROS = {'rclpy', 'builtin_interfaces', 'diagnostic_msgs', 'geometry_msgs', 'rcl_interfaces',
       'rosgraph_msgs', 'sensor_msgs', 'std_msgs', 'visualization_msgs', 'launch', 'launch_ros',
       'ament_index_python'}


def _imported_top_levels() -> set[str]:
    names = set()
    for path in [*(ROOT / 'helipad_pose').rglob('*.py'), *(ROOT / 'launch').glob('*.py')]:
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names.update(a.name.split('.')[0] for a in node.names)
            elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                names.add(node.module.split('.')[0])
    return names - set(sys.stdlib_module_names) - {'helipad_pose', '__future__'}


def _install_requires() -> list[str]:
    tree = ast.parse((ROOT / 'setup.py').read_text())
    call = next(n for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, 'id', '') == 'setup')
    value = next(k.value for k in call.keywords if k.arg == 'install_requires')
    return [ast.literal_eval(e) for e in value.elts]


def test_every_import_is_declared_in_both_manifests():
    imported = _imported_top_levels()
    undeclared = imported - set(THIRD_PARTY) - ROS
    assert not undeclared, f'imports without a declared dependency: {undeclared}'
    exec_deps = {e.text for e in ElementTree.parse(ROOT / 'package.xml').getroot()
                 .iter('exec_depend')}
    requires = set(_install_requires()) - {'setuptools'}
    used_third = {THIRD_PARTY[n] for n in imported if n in THIRD_PARTY}
    assert {pip for pip, _ in used_third} | set(INDIRECT) == requires
    ros_used = (imported & ROS) | {'builtin_interfaces'}   # stamps inside every message
    assert {key for _, key in used_third} | set(INDIRECT.values()) | ros_used == exec_deps


def test_the_missing_rosdep_key_is_defined_here():
    rules = yaml.safe_load((ROOT / 'rosdep' / 'helipad_pose.yaml').read_text())
    assert rules['python3-rosbags-pip']['ubuntu']['pip']['packages'] == ['rosbags']
