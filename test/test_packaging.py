# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The ament_python layout `ros2 run` relies on.

Build with colcon, resolve the executable through the ament index, start it as a process,
and receive a pose from it.
"""

import os
from pathlib import Path
import shutil
import subprocess
import sys
import threading
import time

from geometry_msgs.msg import PoseStamped
from helipad_pose import Camera
from helipad_pose.tools.render import Imaging, render, Scene
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image
from test_node import image_msg, info_msg, R_TRUE, T_TRUE


pytestmark = [pytest.mark.ros, pytest.mark.slow]   # a colcon build, then a node process


ROOT = Path(__file__).resolve().parents[1]
# Across processes a best-effort image larger than the socket's receive buffer (about 200 kB by
# default) arrives only if every fragment does: on a loaded machine, seldom. 320x240 mono8: 77 kB.
SMALL_CAMERA = Camera.from_intrinsics(260.0, 260.0, 159.5, 119.5, 320, 240)
SMALL_FRAME = render(SMALL_CAMERA, R_TRUE, T_TRUE, Scene(), Imaging(blur_sigma=0.7, noise_sigma=2),
                     seed=3)
PACKAGE_FILES = ('package.xml', 'setup.py', 'setup.cfg', 'resource', 'helipad_pose', 'config',
                 'launch', 'README.md')


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    colcon = shutil.which('colcon') or str(Path(sys.executable).parent / 'colcon')
    if not Path(colcon).exists():
        pytest.skip('colcon is not installed (pip install colcon-core colcon-ros '
                    'ros-jazzy-ament-package)')
    ws = tmp_path_factory.mktemp('ws')
    src = ws / 'src' / 'helipad_pose'
    src.mkdir(parents=True)
    for name in PACKAGE_FILES:
        p = ROOT / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns('__pycache__'))
        else:
            shutil.copy(p, src / name)
    env = dict(os.environ, PATH=f'{Path(sys.executable).parent}{os.pathsep}{os.environ["PATH"]}')
    proc = subprocess.run([colcon, 'build', '--base-paths', 'src'], cwd=ws, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return ws


def test_install_layout(workspace):
    prefix = workspace / 'install' / 'helipad_pose'
    assert (prefix / 'share' / 'ament_index' / 'resource_index' / 'packages' /
            'helipad_pose').exists()
    assert (prefix / 'share' / 'helipad_pose' / 'package.xml').exists()
    assert (prefix / 'share' / 'helipad_pose' / 'config' / 'helipad_pose.yaml').exists()
    assert (prefix / 'share' / 'helipad_pose' / 'launch' / 'landing.launch.py').exists()
    for exe in ('helipad_pose_node', 'helipad-pose'):
        path = prefix / 'lib' / 'helipad_pose' / exe
        assert path.exists() and os.access(path, os.X_OK), exe


def test_ros2_run_resolution_starts_a_working_node(workspace, monkeypatch):
    from ament_index_python.packages import get_package_prefix

    install = workspace / 'install' / 'helipad_pose'
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(install))
    # What `ros2 run helipad_pose helipad_pose_node` does: package prefix from the ament
    # index, then the executable under lib/<package>.
    prefix = Path(get_package_prefix('helipad_pose'))
    exe = prefix / 'lib' / 'helipad_pose' / 'helipad_pose_node'
    assert exe.exists()
    site = next((install / 'lib').glob('python3*/site-packages'))
    # A domain and topics of its own, so the nodes of a concurrent run on the machine stay
    # apart (a domain alone can be shared: 1-101, where the DDS ports stay below Linux's
    # ephemeral range).
    domain = 1 + os.getpid() % 101
    ns = f'/packaging_{os.getpid()}'
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain),
               PYTHONPATH=f'{site}{os.pathsep}{os.environ.get("PYTHONPATH", "")}')
    proc = subprocess.Popen(
        [str(exe), '--ros-args', '-r', f'__ns:={ns}', '-r', f'image:={ns}/cam/image_raw',
         '-r', f'camera_info:={ns}/cam/info',
         '--params-file', str(install / 'share' / 'helipad_pose' / 'config' /
                              'helipad_pose.yaml'),
         '-p', 'vehicle_frame:=vehicle'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    # Drained as it comes: a full pipe would block the node, and its log explains a failure.
    output = []
    reader = threading.Thread(target=lambda: output.extend(proc.stdout), daemon=True)
    reader.start()

    def log() -> str:
        if proc.poll() is not None:
            reader.join(timeout=5)
        return ''.join(output)

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node('packaging_peer', context=ctx)
    try:
        img_pub = node.create_publisher(Image, f'{ns}/cam/image_raw', qos_profile_sensor_data)
        info_pub = node.create_publisher(CameraInfo, f'{ns}/cam/info', qos_profile_sensor_data)
        poses = []
        node.create_subscription(PoseStamped, f'{ns}/landing_pad/pose', poses.append, 10)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        deadline = time.monotonic() + 60
        sent = 0
        while not poses and time.monotonic() < deadline:
            assert proc.poll() is None, 'node exited:\n' + log()
            info_pub.publish(info_msg(SMALL_CAMERA))
            # A new stamp each time, hence a new picture (image_msg writes it into a corner):
            # the node measures no picture twice.
            sent += 1
            img_pub.publish(image_msg(SMALL_FRAME.image, 'mono8', stamp=(100 + sent, 0)))
            for _ in range(10):
                ex.spin_once(timeout_sec=0.05)
        assert poses, 'no pose from the node process in 60 s; its log:\n' + log()
        assert poses[0].header.frame_id == 'vehicle'
        ex.shutdown()
    finally:
        node.destroy_node()
        rclpy.shutdown(context=ctx)
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
