# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""End-to-end latency of helipad_pose_node: image published -> PoseStamped received.

At 30 Hz for 640×480 and 1920×1080, in-process (one executor) and across processes (the node
started as its own process), plus the highest rate the node sustains (images published as fast
as possible; poses received per second). Latency = receipt wall time - the image's header stamp
(the publisher stamps with the wall clock just before publishing).

    python bench/node_benchmark.py [--seconds 5]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import subprocess
import sys
import threading
import time

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))   # the source tree's helipad_pose, not an installed copy

from geometry_msgs.msg import PoseStamped  # noqa: E402
from helipad_pose import Camera  # noqa: E402
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene  # noqa: E402
import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402


def frame(size: tuple[int, int]):
    cam = Camera.from_fov(size[0], size[1], 60.0)
    R, t = look_at_pose(3.0 * cam.fx / 200, 25.0, 15.0)   # the H about 200 px tall
    img = render(cam, R, t, Scene(), Imaging(blur_sigma=0.8, noise_sigma=3, colour=True),
                 seed=1).image
    info = CameraInfo()
    info.width, info.height = cam.width, cam.height
    info.k = [float(v) for v in cam.K.ravel()]
    info.distortion_model = 'plumb_bob'
    info.d = [0.0] * 5
    msg = Image()
    msg.height, msg.width = img.shape[:2]
    msg.encoding, msg.step = 'bgr8', img.shape[1] * 3
    msg.header.frame_id = 'camera_optical'
    msg.data = img.tobytes()
    return msg, info


def spin_in_background(ctx, node):
    """Spin ``node`` in a daemon thread; return (executor, stop event, thread)."""
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stop = threading.Event()
    th = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.005)
                                          for _ in iter(stop.is_set, True)], daemon=True)
    th.start()
    return ex, stop, th


def measure(ctx, size, rate_hz: float | None, seconds: float) -> dict:
    """Publish from a peer node in ``ctx``; the node under test must be on the same graph."""
    img, info = frame(size)
    peer = rclpy.create_node('bench_peer', context=ctx)
    img_pub = peer.create_publisher(Image, 'image', qos_profile_sensor_data)
    info_pub = peer.create_publisher(CameraInfo, 'camera_info', qos_profile_sensor_data)
    lat = []
    peer.create_subscription(PoseStamped, 'landing_pad/pose', lambda m: lat.append(
        time.time() - (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)), 100)
    ex, stop, th = spin_in_background(ctx, peer)
    try:
        end = time.monotonic() + 10
        while not lat and time.monotonic() < end:          # warm up: discovery, first frame
            info_pub.publish(info)
            _stamp(img)
            img_pub.publish(img)
            time.sleep(0.1)
        lat.clear()
        sent = 0
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            if sent % 15 == 0:
                info_pub.publish(info)
            _stamp(img)
            img_pub.publish(img)
            sent += 1
            if rate_hz:
                nxt = t0 + sent / rate_hz
                time.sleep(max(0.0, nxt - time.monotonic()))
            else:
                time.sleep(0.001)
        time.sleep(0.5)
        dur = time.monotonic() - t0
    finally:
        stop.set()
        th.join(timeout=2)
        ex.shutdown()
        peer.destroy_node()
    ms = np.array(lat) * 1e3
    return {'sent': sent, 'received': len(lat), 'rate': len(lat) / dur,
            'median_ms': float(np.median(ms)) if len(ms) else float('nan'),
            'p99_ms': float(np.percentile(ms, 99)) if len(ms) else float('nan')}


def _stamp(msg) -> None:
    now = time.time_ns()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 1_000_000_000)


def in_process(size, rate, seconds) -> dict:
    from helipad_pose.ros.node import HelipadPoseNode
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=77)
    node = HelipadPoseNode(context=ctx)
    ex, stop, th = spin_in_background(ctx, node)
    try:
        return measure(ctx, size, rate, seconds)
    finally:
        stop.set()
        th.join(timeout=2)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def cross_process(size, rate, seconds) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID='78', PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, '-m', 'helipad_pose.ros.node'], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=78)
    try:
        time.sleep(1.0)
        return measure(ctx, size, rate, seconds)
    finally:
        rclpy.shutdown(context=ctx)
        proc.terminate()
        proc.wait(timeout=10)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=5.0)
    args = ap.parse_args(argv)
    print('| mode | size | offered | sent | received | poses/s | latency median ms | p99 ms |')
    print('| --- | --- | --- | --- | --- | --- | --- | --- |')
    for mode, fn in (('in-process', in_process), ('cross-process', cross_process)):
        for size in ((640, 480), (1920, 1080)):
            for rate in (30.0, None):
                r = fn(size, rate, args.seconds)
                print(f'| {mode} | {size[0]}x{size[1]} | {"30 Hz" if rate else "max"} | '
                      f'{r["sent"]} | {r["received"]} | {r["rate"]:.1f} | '
                      f'{r["median_ms"]:.1f} | {r["p99_ms"]:.1f} |', flush=True)
    return 0


if __name__ == '__main__':
    sys.exit(main())
