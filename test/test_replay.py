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
from helipad_pose.ros import bags
from helipad_pose.ros.bags import BagError
from helipad_pose.ros.node import HelipadPoseNode
from helipad_pose.ros.player import replay_realtime
from helipad_pose.tools.recordings import (IMAGE_TOPIC, INFO_TOPIC, recordings, TRUTH_TOPIC,
                                           write_bag)
from helipad_pose.tools.replay import load_params_file, replay_offline, ReplayError
from helipad_pose.tools.replay_outputs import CAMERA_POSE_TOPIC, POSE_COV_TOPIC, POSE_TOPIC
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
        Xc = marker.grid_points @ r.truth.rotation.T + r.truth.position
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


@pytest.mark.slow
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
    assert max(r.relative_position_error for r in close) < 0.02
    assert max(r.orientation_error_deg for r in close) < 2.0
    assert s['detections'] >= 155                       # measured: 160
    assert s['position_error_pct_median'] < 0.2          # measured: 0.08 %
    assert s['position_error_pct_p95'] < 1.0
    assert s['orientation_error_deg_median'] < 0.25      # measured: 0.09°
    for name in ('summary.txt', 'summary.json', 'frames.csv', 'position_error_vs_range.png',
                 'orientation_error_vs_tilt.png', 'trajectory.png'):
        assert (out / name).stat().st_size > 100, name


@pytest.mark.slow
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
        assert r.relative_position_error <= 0.02
        assert r.orientation_error_deg <= 2.0
    s = result.summary()
    assert s['position_error_pct_p95'] < 0.2             # measured: 0.05 %
    assert s['orientation_error_deg_p95'] < 0.3          # measured: 0.09°
    lowest = min(np.linalg.norm(r.truth.position) for r in result.frames)
    assert lowest == pytest.approx(1.0, abs=0.02)


@pytest.mark.slow
def test_sqlite3_copy_gives_the_same_answers(descent):
    result, _ = descent
    other = replay_offline(BAGS / 'descent_sqlite3', Path(descent[1]) / 'sqlite3',
                           progress=False, write_bag=False)
    a = [(r.stamp_ns, r.detected) for r in result.frames]
    b = [(r.stamp_ns, r.detected) for r in other.frames]
    assert a == b


@pytest.mark.slow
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
    result, out = descent
    detected = {r.stamp_ns for r in result.frames if r.detected}
    with bags.open_reader(out / 'replay_bag') as reader:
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


@pytest.mark.ros
@pytest.mark.slow
def test_realtime_mode_drives_the_node_like_offline(descent, tmp_path):
    result, _ = descent
    offline = {r.stamp_ns: r.estimate.vehicle_position for r in result.frames if r.detected}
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

    def spin_until(done, timeout):
        end = time.monotonic() + timeout
        while not done() and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        return done()

    # Paced by conditions, not by the clock: before each message the player is due to send,
    # the pose of the last image the offline replay detected must have arrived (bounded), so
    # a busy machine slows the playback down instead of making the node drop frames.
    with bags.open_reader(BAGS / 'descent') as reader:
        order = [(c.topic, ts) for c, ts, _ in bags.messages(reader)]
    stamps = iter(r.stamp_ns for r in result.frames)
    sent = []

    def matched():
        pubs = [p for p in player.publishers if p.topic_name in (IMAGE_TOPIC, INFO_TOPIC)]
        return len(pubs) == 2 and all(p.get_subscription_count() > 0 for p in pubs)

    def pace(delay):
        if not sent:  # the node's subscriptions match the player's new publishers first
            assert spin_until(matched, 10.0)
        if sent and sent[-1] in offline:
            spin_until(lambda: sent[-1] in got, 5.0)
        spin_until(lambda: False, max(delay, 0.0))
        topic, _ = order[len(sent)]
        sent.append(next(stamps) if topic == IMAGE_TOPIC else None)
    try:
        n = replay_realtime(BAGS / 'descent', rate=2.0, node=player, spin=pace)
        if sent[-1] in offline:
            spin_until(lambda: sent[-1] in got, 5.0)
        assert n == 3 * 160
    finally:
        ex.shutdown()
        node.destroy_node()
        player.destroy_node()
        rclpy.shutdown(context=ctx)
    common = set(got) & set(offline)
    assert len(common) >= 0.95 * len(offline)  # paced: a lost best-effort frame is tolerated
    assert set(got) <= set(offline)
    # Tracking: a dropped frame changes the next frame's prior, so the same frame may be
    # refined from another start: the same pose within the estimate's own accuracy.
    for k in common:
        assert np.linalg.norm(got[k] - offline[k]) <= 0.005 * np.linalg.norm(offline[k])


def _tiny(tmp_path, **kw):
    # Three frames of the descent (40 m, 7.7 m, 1.5 m out) 20 s apart: a camera jumping 30 m
    # in one frame period would be another pad's (the pad lock refuses it; see core.tracking).
    rec = dataclasses.replace(recordings()[0], frames=3, rate_hz=0.05)
    return write_bag(rec, tmp_path / 'tiny', **kw)


@pytest.mark.parametrize('storage, version', [('sqlite3', 8), ('mcap', 8), ('sqlite3', 9)])
def test_bag_formats(tmp_path, storage, version):
    bag = _tiny(tmp_path, storage=storage, version=version)
    result = replay_offline(bag, tmp_path / 'out', progress=False)
    # 40 m and 7.7 m out: detected; 1.5 m above the 3 m H: not in view.
    assert result.summary()['frames'] == 3 and result.summary()['detections'] == 2


def test_bags_of_jazzy_types_share_one_typestore(tmp_path):
    """Read a bag of Jazzy types with the shared typestore; a bag's other definitions win.

    The shared store's deserialisers are generated once a process instead of once a bag.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import get_types_from_msg, get_typestore, Stores

    with bags.open_reader(BAGS / 'descent') as reader:
        assert reader.typestore is bags.typestore()
    # A Point of two fields under the Jazzy name: read as the bag defines it.
    own = get_typestore(Stores.EMPTY)
    own.register(get_types_from_msg('float64 x\nfloat64 y', 'geometry_msgs/msg/Point'))
    path = tmp_path / 'own_point'
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/point', 'geometry_msgs/msg/Point', typestore=own)
        msg = own.types['geometry_msgs/msg/Point'](x=1.5, y=-2.0)
        w.write(conn, 1, own.serialize_cdr(msg, 'geometry_msgs/msg/Point'))
    with bags.open_reader(path) as reader:
        assert reader.typestore is not bags.typestore()
        (conn, _, raw), = bags.messages(reader)
        point = reader.deserialize(raw, conn.msgtype)
        assert (point.x, point.y) == (1.5, -2.0) and not hasattr(point, 'z')


def test_frame_errors_follow_a_truth_attached_later():
    """A frame's errors, read before and after its truth is attached, are those of the truth."""
    from helipad_pose.tools.replay_results import Estimate, FrameResult, Truth
    est = Estimate(np.array([0.0, 0.0, 10.1]), np.eye(3), np.zeros(3), np.eye(3), np.eye(6), 0.2)
    frame = FrameResult(1, estimate=est)
    assert np.isnan(frame.position_error) and np.isnan(frame.orientation_error_deg)
    frame.truth = Truth(np.array([0.0, 0.0, 10.0]), np.eye(3))
    assert frame.position_error == pytest.approx(0.1)
    assert frame.relative_position_error == pytest.approx(0.01)
    assert frame.orientation_error_deg == pytest.approx(0.0, abs=1e-6)
    frame.estimate = dataclasses.replace(est, camera_position=np.array([0.0, 0.3, 10.0]))
    assert frame.position_error == pytest.approx(0.3)


def test_bad_bags_give_clear_errors(tmp_path):
    with pytest.raises(BagError, match='not found'):
        replay_offline(tmp_path / 'nope', tmp_path / 'o', progress=False)
    broken = tmp_path / 'broken'
    broken.mkdir()
    (broken / 'metadata.yaml').write_text('rosbag2_bagfile_information: {version: 9')
    with pytest.raises(BagError, match='cannot open'):
        replay_offline(broken, tmp_path / 'o', progress=False)
    # A bag cut short: the storage file truncated.
    bag = _tiny(tmp_path)
    data = next(bag.glob('*.mcap'))
    data.write_bytes(data.read_bytes()[:2000])
    with pytest.raises(BagError):
        replay_offline(bag, tmp_path / 'o', progress=False)
    with pytest.raises(ReplayError, match='image topic /nope'):
        replay_offline(BAGS / 'descent', tmp_path / 'o', progress=False, image_topic='/nope')
    bad_params = tmp_path / 'p.yaml'
    bad_params.write_text('helipad_pose_node:\n  ros__parameters:\n    marker.hieght: 2.0\n')
    with pytest.raises(ReplayError, match='unknown parameters'):
        load_params_file(bad_params)


def _rewrite(src, dst, edit):
    """Copy bag ``src`` to ``dst``, every message passed through ``edit(topic, k, msg)``.

    k is the message's index on its topic; ``edit`` returns [(topic, msgtype, msg or raw
    bytes)] to write instead.
    """
    conns = {}
    with bags.open_reader(src) as reader, bags.BagWriter(dst) as writer:
        counts = {}
        for c, ts, raw in bags.messages(reader):
            k = counts[c.topic] = counts.get(c.topic, -1) + 1
            for topic, msgtype, out in edit(c.topic, k, reader.deserialize(raw, c.msgtype)):
                if topic not in conns:
                    conns[topic] = writer.add(topic, msgtype)
                if isinstance(out, bytes):
                    writer.write_raw(conns[topic], ts, out)
                else:
                    writer.write(conns[topic], ts, out)
    return dst


def _same(topic, msg):
    return [(topic, msg.__msgtype__, msg)]


def test_no_camera_info_needs_a_fallback(tmp_path):
    src = _tiny(tmp_path)
    dst = _rewrite(src, tmp_path / 'noinfo',
                   lambda topic, k, m: [] if topic == INFO_TOPIC else _same(topic, m))
    with pytest.raises(ReplayError, match='camera_info'):
        replay_offline(dst, tmp_path / 'o', progress=False)
    cam_yaml = tmp_path / 'cam.yaml'
    import yaml
    cam_yaml.write_text(yaml.safe_dump(recordings()[0].camera.to_dict()))
    r = replay_offline(dst, tmp_path / 'o', camera_info=cam_yaml, progress=False)
    assert r.summary()['detections'] == 2
    # The CLI reports the same with a non-zero exit.
    p = _replay_cli(str(dst), '--out', str(tmp_path / 'cli'))
    assert p.returncode == 2 and '--camera-info' in p.stderr


# Issue 10 case 15: hostile bags and arguments. One bad message is one row of frames.csv (or one
# skipped message), never the end of the replay; a bad argument is one line and exit 2.

def test_one_bad_message_is_one_row(tmp_path):
    import cv2

    from test_image import _png_declaring

    T = bags.typestore().types
    compressed = '/camera/image_raw/compressed'

    def edit(topic, k, m):
        if topic == IMAGE_TOPIC:
            img = np.asarray(m.data, np.uint8).reshape(m.height, m.width)
            data = cv2.imencode('.png', img)[1].ravel()
            if k == 1:  # declares 40000x40000: used to abort the replay with a traceback
                data = np.frombuffer(_png_declaring(40000, 40000), np.uint8)
            out = [(compressed, 'sensor_msgs/msg/CompressedImage',
                    T['sensor_msgs/msg/CompressedImage'](header=m.header, format='png',
                                                         data=data))]
            if k == 3:  # CDR that does not deserialise
                out = [(compressed, out[0][1], b'\x00\x01\x00\x00\xff')]
            return out
        if topic == TRUTH_TOPIC and k == 0:  # a zero quaternion: used to abort everything
            m.pose.orientation.x = m.pose.orientation.y = 0.0
            m.pose.orientation.z = m.pose.orientation.w = 0.0
        return _same(topic, m)
    # 40, 25, 16, 10 m ... out, 20 s apart (see _tiny)
    rec = dataclasses.replace(recordings()[0], frames=8, rate_hz=0.05)
    src = write_bag(rec, tmp_path / 'eight')
    bag = _rewrite(src, tmp_path / 'hostile', edit)
    result = replay_offline(bag, tmp_path / 'out', progress=False)
    rows = result.frames
    assert len(rows) == 8
    assert rows[0].detected and rows[0].truth is None
    assert 'zero' in rows[0].truth_rejection.reason
    assert rows[1].rejection.stage == 'image' and '40000x40000' in rows[1].rejection.reason
    assert rows[2].detected and rows[2].truth is not None and rows[2].position_error < 0.05
    assert rows[3].rejection.stage == 'message'
    with open(tmp_path / 'out' / 'frames.csv') as fh:
        csv_rows = list(csv.DictReader(fh))
    assert [r['detected'] for r in csv_rows[:4]] == ['1', '0', '1', '0']
    assert '40000x40000' in csv_rows[1]['rejection'] and 'zero' in csv_rows[0]['truth_rejection']
    assert result.summary()['messages_skipped'] == 1
    assert (tmp_path / 'out' / 'summary.txt').exists()


def test_version_8_bag_without_type_hashes_and_a_bare_mcap(tmp_path):
    """Both used to end in rosbags' WriterError when the output bag copied their topics."""
    import shutil

    import yaml

    bag = _tiny(tmp_path, version=8)
    meta = bag / 'metadata.yaml'
    info = yaml.safe_load(meta.read_text())
    for t in info['rosbag2_bagfile_information']['topics_with_message_count']:
        t['topic_metadata'].pop('type_description_hash', None)   # as older writers leave it
    meta.write_text(yaml.safe_dump(info))
    # A bare .mcap (no metadata.yaml): the storage file of an uncompressed bag.
    plain = _rewrite(_tiny(tmp_path / 'plain'), tmp_path / 'plain_bag',
                     lambda topic, k, m: _same(topic, m))
    bare = tmp_path / 'bare.mcap'
    shutil.copy(next(plain.glob('*.mcap')), bare)
    for source in (bag, bare):
        out = tmp_path / f'out_{source.name}'
        result = replay_offline(source, out, progress=False)
        assert result.summary()['detections'] == 2
        with bags.open_reader(out / 'replay_bag') as reader:
            topics = {c.topic for c in reader.connections}
            assert {IMAGE_TOPIC, INFO_TOPIC, TRUTH_TOPIC, POSE_TOPIC} <= topics
            assert all(c.digest.startswith('RIHS01') for c in reader.connections)


def _replay_cli(*args):
    return subprocess.run([sys.executable, '-m', 'helipad_pose.tools.cli', 'replay', *args],
                          capture_output=True, text=True, timeout=120)


def test_bad_replay_arguments_are_one_line_and_exit_2(tmp_path):
    bag = _tiny(tmp_path)
    binary = tmp_path / 'binary.yaml'
    binary.write_bytes(bytes(range(256)) * 4)
    listed = tmp_path / 'listed.yaml'
    listed.write_text('helipad_pose_node:\n  ros__parameters:\n    - marker.height\n')
    a_file = tmp_path / 'a_file'
    a_file.write_text('')
    cases = [
        (['--params-file', str(binary)], 'binary.yaml'),
        (['--params-file', str(listed)], 'ros__parameters'),
        (['--params-file', str(tmp_path / 'missing.yaml')], 'missing.yaml'),
        (['--out', str(a_file)], 'a_file'),
        (['--realtime', '--rate', '-1'], '--rate'),
        (['--rate', 'fast'], '--rate'),
    ]
    for extra, says in cases:
        p = _replay_cli(str(bag), '--out', str(tmp_path / 'o'), *extra)
        lines = p.stderr.splitlines()
        assert p.returncode == 2 and len(lines) == 1 and says in lines[0], (extra, p.stderr)
    # The bad message and the bad argument are both reported, the good one still works.
    p = _replay_cli(str(bag), '--out', str(tmp_path / 'o'), '--quiet')
    assert p.returncode == 0 and 'detections' in p.stdout


def test_params_file_sections_and_nesting(tmp_path):
    f = tmp_path / 'p.yaml'
    f.write_text('/**:\n  ros__parameters:\n    marker:\n      height: 4.0\n      width: 3.0\n'
                 '    connection: udpout:127.0.0.1:14550\n'
                 'helipad_pose_node:\n  ros__parameters:\n    method: paper\n')
    assert load_params_file(f) == {'marker.height': 4.0, 'marker.width': 3.0,
                                   'method': 'paper'}


def test_binned_images_use_the_camera_info_binning(tmp_path):
    """Replay pairs images with camera_info as the node does: binning_x/y honoured."""
    import cv2
    from helipad_pose.core.image import message_to_array

    def edit(topic, k, m):
        if topic == INFO_TOPIC:
            return _same(topic, dataclasses.replace(m, binning_x=2, binning_y=2))
        if topic == IMAGE_TOPIC:
            image, _ = message_to_array(m)
            small = cv2.resize(image, (m.width // 2, m.height // 2),
                               interpolation=cv2.INTER_AREA)
            return _same(topic, dataclasses.replace(
                m, width=small.shape[1], height=small.shape[0],
                step=small.shape[1] * (small.shape[2] if small.ndim == 3 else 1),
                data=np.ascontiguousarray(small).reshape(-1)))
        return _same(topic, m)

    src = _tiny(tmp_path)
    full = replay_offline(src, tmp_path / 'full', progress=False, write_bag=False)
    binned = replay_offline(_rewrite(src, tmp_path / 'binned', edit), tmp_path / 'o',
                            progress=False, write_bag=False)
    # Every binned frame is calibrated; the H 40 m out is too small at half resolution.
    assert not [f for f in binned.frames if f.rejection and f.rejection.stage == 'calibration']
    assert binned.summary()['detections'] >= 1
    for a, b in zip(full.frames, binned.frames):
        if b.estimate is not None:
            pa, pb = a.estimate.camera_position, b.estimate.camera_position
            assert np.linalg.norm(pb - pa) < 0.01 * np.linalg.norm(pa)
