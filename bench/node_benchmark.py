# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""helipad_pose_node benchmark: transport delivery across processes, and end-to-end latency.

Transport: frames received by the node (its /diagnostics 'frames received') and poses
returned, of the frames sent at 30 Hz by a publisher in another process, for 640x480 and
1920x1080, with the default Fast DDS set-up and with the recommended one
(config/fastdds_large_images.xml for both processes, qos_depth 5), plus mono8 and JPEG input
with the defaults.

Latency: image published -> PoseStamped received, at 30 Hz and as fast as possible, in-process
(one executor) and across processes with the recommended set-up. Latency = receipt wall time -
the image's header stamp (the publisher stamps with the wall clock just before publishing).

Runs on the ROS_DOMAIN_ID of the environment.

    python bench/node_benchmark.py [--seconds 5] [--only transport|latency]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import threading
import time


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))   # the source tree's helipad_pose, not an installed copy

import cv2  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from geometry_msgs.msg import PoseStamped  # noqa: E402
from helipad_pose import Camera  # noqa: E402
from helipad_pose.tools.render import Imaging, look_at_pose, render, Scene  # noqa: E402
import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import CameraInfo, CompressedImage, Image  # noqa: E402


PROFILE = ROOT / 'config' / 'fastdds_large_images.xml'
PROFILE_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')

#: name -> (Fast DDS profile or None, node qos_depth)
SETUPS = {
    'no profile, depth 1': (None, 1),        # ROS 2 Jazzy's defaults, and the node's before
    'no profile, depth 5': (None, 5),
    'profile, depth 1': (PROFILE, 1),
    'profile, depth 5': (PROFILE, 5),        # recommended (the node's default depth is 5)
}
RECOMMENDED = 'profile, depth 5'


def frame(size: tuple[int, int], encoding: str = 'bgr8', variants: int = 12):
    """Render a view with the H about 200 px tall; return (image messages, camera_info).

    ``variants`` messages of the view, each with its own pixel noise: the node refuses a
    picture it saw among the last 8 frames (a frozen driver's repeat), so a benchmark that
    sent one picture over and over would measure the refusals.
    """
    cam = Camera.from_fov(size[0], size[1], 60.0)
    R, t = look_at_pose(3.0 * cam.fx / 200, 25.0, 15.0)
    info = CameraInfo()
    info.width, info.height = cam.width, cam.height
    info.k = [float(v) for v in cam.K.ravel()]
    info.distortion_model = 'plumb_bob'
    info.d = [0.0] * 5
    msgs = []
    for k in range(variants):
        img = render(cam, R, t, Scene(), Imaging(blur_sigma=0.8, noise_sigma=3, colour=True),
                     seed=1 + k).image
        if encoding == 'jpeg':
            msg = CompressedImage(format='jpeg')
            msg.data = cv2.imencode('.jpg', img, [cv2.IMWRITE_JPEG_QUALITY, 90])[1].tobytes()
        else:
            if encoding == 'mono8':
                img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
            msg = Image()
            msg.height, msg.width = img.shape[:2]
            msg.encoding = encoding
            msg.step = img.shape[1] * (1 if img.ndim == 2 else img.shape[2])
            msg.data = img.tobytes()
        msg.header.frame_id = 'camera_optical'
        msgs.append(msg)
    return msgs, info


def spin_in_background(ctx, node):
    """Spin ``node`` in a daemon thread; return (executor, stop event, thread)."""
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    stop = threading.Event()
    th = threading.Thread(target=lambda: [ex.spin_once(timeout_sec=0.005)
                                          for _ in iter(stop.is_set, True)], daemon=True)
    th.start()
    return ex, stop, th


class _NodeCounter:
    """The node's own count of frames received, from its /diagnostics."""

    def __init__(self, peer) -> None:
        self.lock = threading.Lock()
        self.value: int | None = None
        self.at = 0.0
        peer.create_subscription(DiagnosticArray, '/diagnostics', self._on_diag, 10)

    def _on_diag(self, msg) -> None:
        for st in msg.status:
            for kv in st.values:
                if kv.key == 'frames received':
                    with self.lock:
                        self.value, self.at = int(kv.value), time.monotonic()

    def after(self, t: float, timeout: float = 5.0) -> int | None:
        """Return the first count published after monotonic time ``t`` (None: none came)."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                if self.value is not None and self.at > t:
                    return self.value
            time.sleep(0.05)
        return None


def measure(ctx, size, rate_hz: float | None, seconds: float, encoding: str = 'bgr8') -> dict:
    """Publish from a peer node in ``ctx``; the node under test must be on the same graph."""
    imgs, info = frame(size, encoding)
    peer = rclpy.create_node('bench_peer', context=ctx)
    if encoding == 'jpeg':
        topic, kind = 'image/compressed', CompressedImage
    else:
        topic, kind = 'image', Image
    img_pub = peer.create_publisher(kind, topic, qos_profile_sensor_data)
    info_pub = peer.create_publisher(CameraInfo, 'camera_info', qos_profile_sensor_data)
    lat = []
    peer.create_subscription(PoseStamped, 'landing_pad/pose', lambda m: lat.append(
        time.time() - (m.header.stamp.sec + 1e-9 * m.header.stamp.nanosec)), 100)
    counter = _NodeCounter(peer)
    ex, stop, th = spin_in_background(ctx, peer)
    try:
        end = time.monotonic() + 20
        warm = 0
        while not lat and time.monotonic() < end:          # warm up: discovery, first frame
            info_pub.publish(info)
            img = imgs[warm % len(imgs)]
            warm += 1
            _stamp(img)
            img_pub.publish(img)
            time.sleep(0.1)
        time.sleep(0.2)
        before = counter.after(time.monotonic())
        lat.clear()
        sent = 0
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            if sent % 15 == 0:
                info_pub.publish(info)
            img = imgs[sent % len(imgs)]
            _stamp(img)
            img_pub.publish(img)
            sent += 1
            if rate_hz:
                time.sleep(max(0.0, t0 + sent / rate_hz - time.monotonic()))
            else:
                time.sleep(0.001)
        time.sleep(0.5)
        dur = time.monotonic() - t0
        after = counter.after(time.monotonic())
    finally:
        stop.set()
        th.join(timeout=2)
        ex.shutdown()
        peer.destroy_node()
    ms = np.array(lat) * 1e3
    node_received = (after - before) if before is not None and after is not None else -1
    return {'sent': sent, 'node_received': node_received, 'poses': len(lat),
            'rate': len(lat) / dur,
            'median_ms': float(np.median(ms)) if len(ms) else float('nan'),
            'p99_ms': float(np.percentile(ms, 99)) if len(ms) else float('nan')}


def _stamp(msg) -> None:
    now = time.time_ns()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now, 1_000_000_000)


def _defaults_profile() -> Path:
    """Return a Fast DDS profile file that changes nothing (Jazzy's defaults).

    (One participant profile that is not the default: an empty file is an error.)
    """
    path = Path(tempfile.gettempdir()) / 'helipad_pose_fastdds_defaults.xml'
    if not path.exists():
        path.write_text('<?xml version="1.0" encoding="UTF-8" ?>\n<dds xmlns="http://www.'
                        'eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles><participant '
                        'profile_name="jazzy_defaults"/></profiles></dds>\n')
    return path


def _domain() -> int:
    return int(os.environ.get('ROS_DOMAIN_ID', '0'))


def in_process(size, rate, seconds, encoding='bgr8') -> dict:
    from helipad_pose.ros.node import HelipadPoseNode
    from rclpy.parameter import Parameter
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=_domain())
    node = HelipadPoseNode(context=ctx, parameter_overrides=[
        Parameter('subscribe_compressed', value=encoding == 'jpeg')])
    ex, stop, th = spin_in_background(ctx, node)
    try:
        return measure(ctx, size, rate, seconds, encoding)
    finally:
        stop.set()
        th.join(timeout=2)
        ex.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=ctx)


def cross_process(size, rate, seconds, setup: str, encoding='bgr8') -> dict:
    """Run the node and the publisher each in their own process, with the set-up's profile."""
    profile, depth = SETUPS[setup]
    env = {k: v for k, v in os.environ.items() if k not in PROFILE_VARS}
    env.update(PYTHONPATH=str(ROOT), ROS_DOMAIN_ID=str(_domain()))
    # Without a profile of its own the node loads the shipped one: Jazzy's defaults are a
    # profile that sets nothing.
    env.update({k: str(profile if profile is not None else _defaults_profile())
                for k in PROFILE_VARS})
    node = subprocess.Popen(
        [sys.executable, '-m', 'helipad_pose.ros.node', '--ros-args', '-p',
         f'qos_depth:={depth}', '-p', f'subscribe_compressed:={str(encoding == "jpeg").lower()}'],
        env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        job = json.dumps({'size': size, 'rate': rate, 'seconds': seconds,
                          'encoding': encoding})
        peer = subprocess.run([sys.executable, __file__, '--peer', job], env=env,
                              capture_output=True, text=True, timeout=120)
        if peer.returncode != 0:
            raise RuntimeError(f'benchmark peer failed: {peer.stderr.strip()[-400:]}')
        return json.loads(peer.stdout.strip().splitlines()[-1])
    finally:
        node.terminate()
        node.wait(timeout=10)


def _peer(job: str) -> int:
    """Publish for :func:`cross_process` from this (separate) process; print the result."""
    j = json.loads(job)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=_domain())
    try:
        print(json.dumps(measure(ctx, tuple(j['size']), j['rate'], j['seconds'],
                                 j['encoding'])))
    finally:
        rclpy.shutdown(context=ctx)
    return 0


def transport_table(seconds: float) -> None:
    print('| set-up | size | encoding | sent | received by the node | poses |')
    print('| --- | --- | --- | --- | --- | --- |')
    runs = [(s, size, 'bgr8') for s in SETUPS for size in ((640, 480), (1920, 1080))]
    runs += [('no profile, depth 1', size, enc) for enc in ('mono8', 'jpeg')
             for size in ((640, 480), (1920, 1080))]
    for setup, size, enc in runs:
        r = cross_process(size, 30.0, seconds, setup, enc)
        print(f'| {setup} | {size[0]}x{size[1]} | {enc} | {r["sent"]} | '
              f'{r["node_received"]} ({100 * r["node_received"] / r["sent"]:.0f} %) | '
              f'{r["poses"]} |', flush=True)


def latency_table(seconds: float) -> None:
    print('| mode | size | offered | sent | poses | poses/s | latency median ms | p99 ms |')
    print('| --- | --- | --- | --- | --- | --- | --- | --- |')
    for mode in ('in-process', 'cross-process'):
        for size in ((640, 480), (1920, 1080)):
            for rate in (30.0, None):
                r = (in_process(size, rate, seconds) if mode == 'in-process'
                     else cross_process(size, rate, seconds, RECOMMENDED))
                print(f'| {mode} | {size[0]}x{size[1]} | {"30 Hz" if rate else "max"} | '
                      f'{r["sent"]} | {r["poses"]} | {r["rate"]:.1f} | '
                      f'{r["median_ms"]:.1f} | {r["p99_ms"]:.1f} |', flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--seconds', type=float, default=5.0)
    ap.add_argument('--only', choices=('transport', 'latency'))
    ap.add_argument('--peer', help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.peer:
        return _peer(args.peer)
    if args.only != 'latency':
        transport_table(args.seconds)
        print()
    if args.only != 'transport':
        latency_table(args.seconds)
    return 0


if __name__ == '__main__':
    sys.exit(main())
