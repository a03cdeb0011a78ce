# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""``helipad-pose demo``: the bundled descent through the real node and MAVLink bridge.

Everything runs in this process on the real ROS 2 graph: the bag is played with its recorded
timing (and ``/clock``, the nodes use sim time), ``helipad_pose_node`` detects, the
``mavlink_bridge`` sends LANDING_TARGET over UDP loopback to a pymavlink listener playing the
autopilot. Then the same bag is replayed offline for the accuracy report and plots.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import threading
import time

import numpy as np

from .processes import free_udp_port


os.environ.setdefault('MAVLINK20', '1')


class _Autopilot:
    """A pymavlink listener playing ArduPilot: answers heartbeats, keeps every LANDING_TARGET."""

    def __init__(self, port: int) -> None:
        from pymavlink import mavutil

        self.mavutil = mavutil
        self.conn = mavutil.mavlink_connection(f'udpin:127.0.0.1:{port}', source_system=1,
                                               source_component=1, dialect='common')
        self.targets: list = []
        self._heartbeat_due = 0.0

    def poll(self, wait: float) -> None:
        """Read what arrives for ``wait`` seconds (the player's spin between messages)."""
        mav = self.mavutil.mavlink
        end = time.monotonic() + wait
        while True:
            msg = self.conn.recv_match(blocking=False)
            if msg is not None:
                if msg.get_type() == 'LANDING_TARGET':
                    self.targets.append(msg)
                elif msg.get_type() == 'HEARTBEAT' and time.monotonic() > self._heartbeat_due:
                    self.conn.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR,
                                                 mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0,
                                                 mav.MAV_STATE_ACTIVE)
                    self._heartbeat_due = time.monotonic() + 0.5
                continue
            if time.monotonic() >= end:
                return
            time.sleep(0.002)

    def close(self) -> None:
        self.conn.close()


def _play_live(bag: Path, port: int, autopilot: _Autopilot) -> tuple[int, float]:
    """Play the bag on the graph to the node and the bridge; (messages, wall seconds)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from .recordings import IMAGE_TOPIC, INFO_TOPIC
    from ..ros.bridge import MavlinkBridge
    from ..ros.node import HelipadPoseNode
    from ..ros.player import replay_realtime

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    sim = Parameter('use_sim_time', value=True)
    node = HelipadPoseNode(context=ctx, parameter_overrides=[sim], cli_args=[
        '--ros-args', '-r', f'image:={IMAGE_TOPIC}', '-r', f'camera_info:={INFO_TOPIC}'])
    bridge = MavlinkBridge(context=ctx, parameter_overrides=[
        sim, Parameter('connection', value=f'udpout:127.0.0.1:{port}'),
        Parameter('profile', value='ardupilot_body_frd')])
    player = rclpy.create_node('helipad_pose_replay', context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    for n in (node, bridge, player):
        executor.add_node(n)
    stop = threading.Event()
    spinner = threading.Thread(target=lambda: [executor.spin_once(timeout_sec=0.02)
                                               for _ in iter(stop.is_set, True)], daemon=True)
    spinner.start()
    try:
        autopilot.poll(1.5)  # link up: the bridge's heartbeats reach the listener, it answers
        t0 = time.monotonic()
        n_msgs = replay_realtime(bag, node=player, spin=autopilot.poll)
        autopilot.poll(1.0)
        return n_msgs, time.monotonic() - t0
    finally:
        stop.set()
        spinner.join(timeout=2.0)
        executor.shutdown()
        for n in (player, bridge, node):
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _target_errors(targets: list, result) -> list[float]:
    """Each LANDING_TARGET's error against the bag's truth, as a share of the range."""
    from ..core.frames import FLU_TO_FRD
    from ..core.pipeline import PipelineConfig

    # The stream against the bag's ground truth (the replay has read it, by image stamp).
    truth = {r.stamp_ns // 1000: r.truth.position for r in result.frames
             if r.truth is not None}
    ext = PipelineConfig.default().extrinsics
    errs = []
    for m in targets:
        # The bridge sends the header stamp's integer nanoseconds // 1000: an exact key.
        if m.time_usec in truth:
            true_frd = FLU_TO_FRD @ ext.point_to_vehicle(truth[m.time_usec])
            errs.append(float(np.linalg.norm(np.array([m.x, m.y, m.z]) - true_frd)
                              / np.linalg.norm(true_frd)))
    return errs


def run_demo(bag: Path, out: Path) -> int:
    """Run the demo; returns the exit status."""
    from ..ros.bags import BagError
    from .replay import replay_offline
    from .replay_outputs import format_summary

    if not bag.exists():
        raise BagError(f'bag not found: {bag}')
    port = free_udp_port()
    autopilot = _Autopilot(port)
    try:
        print(f'== live: {bag} -> helipad_pose_node -> mavlink_bridge -> '
              f'udp 127.0.0.1:{port} (listener as ArduPilot)')
        n_msgs, duration = _play_live(bag, port, autopilot)
    finally:
        autopilot.close()
    targets = autopilot.targets
    print(f'played {n_msgs} messages in {duration:.1f} s')
    print(f'LANDING_TARGET received: {len(targets)} '
          f'({len(targets) / max(duration, 1e-9):.1f} Hz), frame BODY_FRD, position_valid 1')
    out.mkdir(parents=True, exist_ok=True)
    print(f'== offline replay of {bag} for the report')
    result = replay_offline(bag, out, progress=True)
    errs = _target_errors(targets, result)
    if targets:
        dists = [m.distance for m in targets]
        print(f'LANDING_TARGET distance {max(dists):.1f} m -> {min(dists):.1f} m; error vs '
              f'truth median {100 * float(np.median(errs)) if errs else math.nan:.2f} % of '
              f'range ({len(errs)} matched by time_usec)')
    print(format_summary(result.summary()), end='')
    print(f'report and plots: {out}/ (summary.txt, position_error_vs_range.png, '
          'orientation_error_vs_tilt.png, trajectory.png, frames.csv, replay_bag)')
    return 0 if targets else 1
