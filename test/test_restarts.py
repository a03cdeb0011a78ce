# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Restarted processes get their stream back (the fault campaign: ``pytest -m faults``).

A camera in this process (640x480 mono8 at 10 Hz, the shipped Fast DDS profile, as conftest
sets it), the installed node and bridge as processes, and a pymavlink peer playing the
autopilot. The node is SIGKILLed and started again four times. With Jazzy's default 512 KB
shared-memory segment on the camera's side, 7 of 12 such restarts lost 47-90 % of the frames
for good; and a restarted node was heard by a subscriber up to 2.4 s late (the README:
transport). Then the bridge, four times: over shared memory a restarted subscriber heard its
publisher up to 2.2 s late; the bridge's own profile is UDP only.
"""

import math
import os
import signal
import subprocess
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from helipad_pose.tools.processes import executable, ProcessError
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene
from helipad_pose.tools.sim.camera import camera_info_message, image_message, wide_camera
from helipad_pose.tools.sim.ros_side import RosSide
import numpy as np
from pymavlink import mavutil
import pytest
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, Image
from test_bridge import free_port


pytestmark = [pytest.mark.faults, pytest.mark.slow, pytest.mark.ros]

NS = f'/restarts_{os.getpid()}'
RESTARTS = 4
RATE_HZ = 30.0


class World:
    """The camera, a pose and diagnostics listener, and the autopilot's side of the link.

    As in a flight: the camera publishes from its own thread while its node spins in another
    (the flight's RosSide), with ``/clock`` at 200 Hz (the node and the bridge on it).
    """

    def __init__(self, port: int, heartbeat_s: float = 1.0) -> None:
        self.heartbeat_s = heartbeat_s
        self.ros = RosSide('restarts_camera', clock=True)
        node = self.ros.node
        self.img_pub = node.create_publisher(Image, f'{NS}/camera/image_raw',
                                             qos_profile_sensor_data)
        self.info_pub = node.create_publisher(CameraInfo, f'{NS}/camera/camera_info',
                                              qos_profile_sensor_data)
        self.poses, self.reports, self.targets = [], [], []
        node.create_subscription(PoseStamped, f'{NS}/landing_pad/pose',
                                 lambda m: self.poses.append(time.monotonic()), 50)
        node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 50)
        self.ap = mavutil.mavlink_connection(f'udpout:127.0.0.1:{port}', source_system=1,
                                             source_component=1, dialect='common')
        self.camera = wide_camera()
        R, t = look_at_pose(14.0, 10.0, 20.0)
        self.pictures = [render(self.camera, R, t, Scene(), Imaging(noise_sigma=2.0),
                                seed=k).image for k in range(10)]
        self._stop = threading.Event()
        self._threads = [threading.Thread(target=f, daemon=True)
                         for f in (self._publish, self._autopilot)]
        for th in self._threads:
            th.start()

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            if 'helipad_pose_node' in st.name:
                self.reports.append({kv.key: kv.value for kv in st.values})

    def _publish(self) -> None:
        k, t0 = 0, time.monotonic()
        while not self._stop.is_set():
            now_ns = time.time_ns()
            self.ros.publish_clock(now_ns)
            if time.monotonic() >= t0 + k / RATE_HZ:
                self.info_pub.publish(camera_info_message(self.camera, 'camera_optical_frame',
                                                          now_ns))
                self.img_pub.publish(image_message(self.pictures[k % 10],
                                                   'camera_optical_frame', now_ns))
                k += 1
            self._stop.wait(0.005)

    def _autopilot(self) -> None:
        next_hb = 0.0
        while not self._stop.is_set():
            if time.monotonic() > next_hb:
                self.ap.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_QUADROTOR,
                                           mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                           0, 0, mavutil.mavlink.MAV_STATE_ACTIVE)
                next_hb = time.monotonic() + self.heartbeat_s
            m = self.ap.recv_match(type='LANDING_TARGET', blocking=True, timeout=0.05)
            if m is not None:
                self.targets.append(time.monotonic())

    def close(self) -> None:
        self._stop.set()
        for th in self._threads:
            th.join(timeout=5.0)
        self.ros.close()
        self.ap.close()


def _start(name, args, log):
    return subprocess.Popen([executable(name), '--ros-args', *args], stdout=log,
                            stderr=subprocess.STDOUT, start_new_session=True)


def _kill(proc):
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)


def _close(procs, log, world):
    for proc in procs:
        if proc is not None and proc.poll() is None:
            _kill(proc)
    log.close()
    world.close()


def _first_after(times, started, timeout_s=30.0):
    """Return the first of ``times`` after ``started``, waiting up to ``timeout_s``, or None.

    ``times``: monotonic seconds, appended by the world's threads.
    """
    end = time.monotonic() + timeout_s
    while not [t for t in times if t > started] and time.monotonic() < end:
        time.sleep(0.02)
    return min((t for t in times if t > started), default=None)


def test_a_restarted_node_gets_every_frame_and_is_heard_by_the_bridge_at_once(
        tmp_path, private_ros_domain):
    try:
        executable('helipad_pose_node')
    except ProcessError as err:
        pytest.skip(str(err))
    port = free_port()
    world = World(port)
    node_args = ['-r', f'__ns:={NS}', '-r', f'image:={NS}/camera/image_raw',
                 '-r', f'camera_info:={NS}/camera/camera_info', '-p', 'use_sim_time:=true']
    log = open(tmp_path / 'processes.log', 'wb')
    bridge = _start('mavlink_bridge', ['-r', f'__ns:={NS}', '-p', 'use_sim_time:=true', '-p',
                                       f'connection:=udpin:127.0.0.1:{port}'], log)
    node = None
    delivery, heard = [], []
    try:
        for k in range(RESTARTS + 1):
            started, n_reports = time.monotonic(), len(world.reports)
            node = _start('helipad_pose_node', node_args, log)
            first_pose = _first_after(world.poses, started)
            assert first_pose is not None, f'no pose from node {k} in 30 s'
            time.sleep(6.0)
            first_target = min((t for t in world.targets if t > started), default=None)
            assert first_target is not None, f'the bridge sent nothing from node {k}'
            heard.append(first_target - first_pose)
            last = world.reports[-1]
            assert len(world.reports) > n_reports
            received = int(last['frames received'])
            lost = int(last['frames lost before the node (from stamp gaps)'])
            delivery.append(received / (received + lost))
            _kill(node)
            time.sleep(0.5)
    finally:
        _close((node, bridge), log, world)
    print('delivery per node instance', np.round(delivery, 3), 'bridge heard after (s)',
          np.round(heard, 3))
    assert min(delivery) >= 0.95, delivery
    assert max(heard) <= 0.5, heard


def test_a_restarted_bridge_sends_again_within_a_second(tmp_path, private_ros_domain):
    # Fault 1 without the flight: the bridge SIGKILLed while the node publishes and started
    # again 1 s later, an autopilot whose heartbeat (10 Hz here; ArduPilot answers the
    # bridge's SYSTEM_TIME request as fast) is the first message the bridge can lock onto.
    try:
        executable('mavlink_bridge')
    except ProcessError as err:
        pytest.skip(str(err))
    port = free_port()
    world = World(port, heartbeat_s=0.1)
    log = open(tmp_path / 'processes.log', 'wb')
    node = _start('helipad_pose_node', ['-r', f'__ns:={NS}', '-r', f'image:={NS}/camera/image_raw',
                                        '-r', f'camera_info:={NS}/camera/camera_info', '-p',
                                        'use_sim_time:=true'], log)
    bridge_args = ['-r', f'__ns:={NS}', '-p', 'use_sim_time:=true', '-p',
                   f'connection:=udpin:127.0.0.1:{port}']
    bridge, resumed = None, []
    try:
        assert _first_after(world.poses, -math.inf) is not None, 'no pose from the node in 30 s'
        for k in range(RESTARTS + 1):
            started = time.monotonic()
            bridge = _start('mavlink_bridge', bridge_args, log)
            first = _first_after(world.targets, started)
            assert first is not None, f'bridge {k} sent nothing in 30 s'
            if k:                       # the first start is not a restart
                resumed.append(first - started)
            _kill(bridge)
            time.sleep(1.0)             # the fault: started again 1 s after the kill
    finally:
        _close((node, bridge), log, world)
    print('first target after each restart (s)', np.round(resumed, 3))
    assert max(resumed) <= 1.0, resumed
