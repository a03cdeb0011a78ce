# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Bag replay: the bundled recordings, output bag, CSV/report, realtime mode, bad bags."""

import csv
import dataclasses
from pathlib import Path
import subprocess
import sys
import time

from geometry_msgs.msg import PoseStamped
from helipad_pose.ros.node import HelipadPoseNode
from helipad_pose.tools.recordings import (IMAGE_TOPIC, INFO_TOPIC, recordings, TRUTH_TOPIC,
                                           write_bag)
from helipad_pose.tools.replay import (CAMERA_POSE_TOPIC, load_params_file, POSE_COV_TOPIC,
                                       POSE_TOPIC, replay_offline, replay_realtime, ReplayError)
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter


ROOT = Path(__file__).resolve().parents[1]
BAGS = ROOT / 'bags'
HELIDECK = ROOT / 'config' / 'helideck.yaml'


def _visibility(result, camera, marker):
    """Return per frame +1 (whole H in the image), -1 (far out of it) or 0 (in between).

    Far out is beyond 10 % of its size; in between, a few pixels are clipped and a detection
    may or may not be possible.
    """
    out = []
    for r in result.frames:
        Xc = marker.grid_points @ r.truth_rotation.T + r.truth_position
        if not np.all(Xc[:, 2] > 0):
            out.append(-1)
            continue
        px = camera.project(Xc)
        beyond = max(-px.min(), px[:, 0].max() - (camera.width - 1),
                     px[:, 1].max() - (camera.height - 1))
        span = np.ptp(px, axis=0).max()
        out.append(1 if beyond <= -1 else (-1 if beyond > 0.1 * span else 0))
    return np.array(out)


@pytest.fixture(scope='module')
def descent(tmp_path_factory):
    out = tmp_path_factory.mktemp('descent')
    return replay_offline(BAGS / 'descent', out, progress=False), out


def test_descent_detections_and_accuracy(descent):
    result, out = descent
    rec = recordings()[0]
    s = result.summary()
    assert s['frames'] == rec.frames == 160
    vis = _visibility(result, rec.camera, rec.scene.marker)
    det = np.array([r.detected for r in result.frames])
    # Every frame with the whole H in view is detected; in the last metres, where the 3 m H no
    # longer fits in the image, tracking keeps estimating from the lines in view.
    assert det[vis == 1].mean() >= 0.97
    assert (vis == -1).sum() >= 40 and det[vis == -1].mean() >= 0.95
    close = [r for r, v in zip(result.frames, vis) if v == -1 and r.detected]
    assert max(r.position_error / np.linalg.norm(r.truth_position) for r in close) < 0.02
    assert max(r.orientation_error_deg for r in close) < 2.0
    assert s['detections'] >= 155                       # measured: 160
    assert s['position_error_pct_median'] < 0.2          # measured: 0.08 %
    assert s['position_error_pct_p95'] < 1.0
    assert s['orientation_error_deg_median'] < 0.25      # measured: 0.09°
    for name in ('summary.txt', 'summary.json', 'frames.csv', 'position_error_vs_range.png',
                 'orientation_error_vs_tilt.png', 'trajectory.png'):
        assert (out / name).stat().st_size > 100, name


def test_final_descent_bag(tmp_path):
    """Replay bags/final: straight down from 6 m to 1 m over the ICAO H (640x480, f = 400).

    A pose on every frame, also in the half where the H no longer fits the frame, within 2 %
    and 2°.
    """
    result = replay_offline(BAGS / 'final', tmp_path, progress=False, write_bag=False)
    rec = next(r for r in recordings() if r.name == 'final')
    assert len(result.frames) == rec.frames == 90
    vis = _visibility(result, rec.camera, rec.scene.marker)
    assert (vis == -1).sum() >= 35
    assert all(r.detected for r in result.frames), [r.rejection for r in result.frames]
    for r in result.frames:
        assert r.position_error <= 0.02 * np.linalg.norm(r.truth_position)
        assert r.orientation_error_deg <= 2.0
    s = result.summary()
    assert s['position_error_pct_p95'] < 0.2             # measured: 0.05 %
    assert s['orientation_error_deg_p95'] < 0.3          # measured: 0.09°
    lowest = min(np.linalg.norm(r.truth_position) for r in result.frames)
    assert lowest == pytest.approx(1.0, abs=0.02)


def test_sqlite3_copy_gives_the_same_answers(descent):
    result, _ = descent
    other = replay_offline(BAGS / 'descent_sqlite3', Path(descent[1]) / 'sqlite3',
                           progress=False, write_bag=False)
    a = [(r.stamp_ns, r.detected) for r in result.frames]
    b = [(r.stamp_ns, r.detected) for r in other.frames]
    assert a == b


def test_harder_bag(tmp_path):
    result = replay_offline(BAGS / 'harder', tmp_path, load_params_file(HELIDECK),
                            progress=False, write_bag=False)
    rec = recordings()[1]
    s = result.summary()
    vis = _visibility(result, rec.camera, rec.scene.marker)
    det = np.array([r.detected for r in result.frames])
    assert (vis == -1).sum() >= 5            # the pan-away: marking partly out of view/absent
    assert not det[vis == -1].any()          # nothing reported then
    assert det[vis == 1].mean() >= 0.95
    assert s['position_error_pct_median'] < 0.2
    assert s['orientation_error_deg_median'] < 0.3
    # With the default (ICAO) marker, the helideck H is rejected rather than mis-measured.
    wrong = replay_offline(BAGS / 'harder', tmp_path / 'icao', progress=False,
                           write_bag=False)
    assert wrong.summary()['detections'] == 0


def test_output_bag_rereads(descent):
    from rosbags.highlevel import AnyReader

    result, out = descent
    detected = {r.stamp_ns for r in result.frames if r.detected}
    with AnyReader([out / 'replay_bag']) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics[POSE_TOPIC] == 'geometry_msgs/msg/PoseStamped'
        assert topics[POSE_COV_TOPIC] == 'geometry_msgs/msg/PoseWithCovarianceStamped'
        assert topics[CAMERA_POSE_TOPIC] == 'geometry_msgs/msg/PoseStamped'
        for t in (IMAGE_TOPIC, INFO_TOPIC, TRUTH_TOPIC):
            assert t in topics
        stamps, frames = set(), set()
        for conn, _, raw in reader.messages([c for c in reader.connections
                                             if c.topic == POSE_TOPIC]):
            m = reader.deserialize(raw, conn.msgtype)
            stamps.add(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)
            frames.add(m.header.frame_id)
        assert stamps == detected and frames == {'base_link'}
    with open(out / 'frames.csv') as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 160 and sum(int(r['detected']) for r in rows) == len(detected)


def test_realtime_mode_drives_the_node_like_offline(descent, tmp_path):
    result, _ = descent
    offline = {r.stamp_ns: r.vehicle_position for r in result.frames if r.detected}
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = HelipadPoseNode(context=ctx, parameter_overrides=[
        Parameter('use_sim_time', value=True)], cli_args=[
        '--ros-args', '-r', f'image:={IMAGE_TOPIC}', '-r', f'camera_info:={INFO_TOPIC}'])
    player = rclpy.create_node('player', context=ctx)
    got = {}
    player.create_subscription(PoseStamped, '/landing_pad/pose', lambda m: got.__setitem__(
        m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
        np.array([m.pose.position.x, m.pose.position.y, m.pose.position.z])), 50)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    ex.add_node(player)

    def spin(wait):
        end = time.monotonic() + wait
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=max(0.0, min(0.01, end - time.monotonic())))
    try:
        spin(0.5)
        n = replay_realtime(BAGS / 'descent', rate=2.0, node=player, spin=spin)
        spin(1.0)
        assert n == 3 * 160
    finally:
        ex.shutdown()
        node.destroy_node()
        player.destroy_node()
        rclpy.shutdown(context=ctx)
    common = set(got) & set(offline)
    assert len(common) >= 0.2 * len(offline)   # frames may drop under load; none invented
    assert set(got) <= set(offline)
    # Tracking: a dropped frame changes the next frame's prior, so the same frame may be
    # refined from another start: the same pose within the estimate's own accuracy.
    for k in common:
        assert np.linalg.norm(got[k] - offline[k]) <= 0.005 * np.linalg.norm(offline[k])


def _tiny(tmp_path, **kw):
    rec = dataclasses.replace(recordings()[0], frames=3)
    return write_bag(rec, tmp_path / 'tiny', **kw)


@pytest.mark.parametrize('storage, version', [('sqlite3', 8), ('mcap', 8), ('sqlite3', 9)])
def test_bag_formats(tmp_path, storage, version):
    bag = _tiny(tmp_path, storage=storage, version=version)
    result = replay_offline(bag, tmp_path / 'out', progress=False)
    # 40 m and 7.7 m out: detected; 1.5 m above the 3 m H: not in view.
    assert result.summary()['frames'] == 3 and result.summary()['detections'] == 2


def test_bad_bags_give_clear_errors(tmp_path):
    with pytest.raises(ReplayError, match='not found'):
        replay_offline(tmp_path / 'nope', tmp_path / 'o', progress=False)
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 9')
    with pytest.raises(ReplayError, match='cannot open'):
        replay_offline(broken, tmp_path / 'o', progress=False)
    # A bag cut short: the storage file truncated.
    bag = _tiny(tmp_path)
    data = next(bag.glob('*.mcap'))
    data.write_bytes(data.read_bytes()[:2000])
    with pytest.raises(ReplayError):
        replay_offline(bag, tmp_path / 'o', progress=False)
    with pytest.raises(ReplayError, match='image topic /nope'):
        replay_offline(BAGS / 'descent', tmp_path / 'o', progress=False, image_topic='/nope')
    bad_params = tmp_path / 'p.yaml'
    bad_params.write_text('helipad_pose_node:\n  ros__parameters:\n    marker.hieght: 2.0\n')
    with pytest.raises(ReplayError, match='unknown parameters'):
        load_params_file(bad_params)


def test_no_camera_info_needs_a_fallback(tmp_path):
    from rosbags.rosbag2 import Reader, Writer

    src = _tiny(tmp_path)
    dst = tmp_path / 'noinfo'
    with Reader(src) as reader, Writer(dst, version=9) as writer:
        conns = {c.id: writer.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data,
                                             rihs01=c.digest)
                 for c in reader.connections if c.topic != INFO_TOPIC}
        for c, ts, raw in reader.messages():
            if c.id in conns:
                writer.write(conns[c.id], ts, raw)
    with pytest.raises(ReplayError, match='camera_info'):
        replay_offline(dst, tmp_path / 'o', progress=False)
    cam_yaml = tmp_path / 'cam.yaml'
    import yaml
    cam_yaml.write_text(yaml.safe_dump(recordings()[0].camera.to_dict()))
    r = replay_offline(dst, tmp_path / 'o', camera_info=cam_yaml, progress=False)
    assert r.summary()['detections'] == 2
    # The CLI reports the same with a non-zero exit.
    p = subprocess.run([sys.executable, '-m', 'helipad_pose.tools.cli', 'replay', str(dst),
                        '--out', str(tmp_path / 'cli')], capture_output=True, text=True,
                       timeout=120)
    assert p.returncode == 2 and '--camera-info' in p.stderr
