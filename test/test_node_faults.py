# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""What the node does with a faulty camera stream: repeated pictures and a clock offset.

In-process (the node and a peer publishing to it), with stamps on the node's own clock.
"""

import time

from diagnostic_msgs.msg import DiagnosticStatus
from helipad_pose.core.repeats import RepeatedFrames
from helipad_pose.ros.stamps import stamp_to_ns
from helipad_pose.ros.stats import MIN_LAG_FRAMES
import numpy as np
import pytest
from rclpy.parameter import Parameter
from test_node import FRAME, Harness, image_msg, info_msg


pytestmark = pytest.mark.ros


@pytest.fixture
def harness(request):
    h = Harness(getattr(request, 'param', ()))
    h.connect()
    h.send_info(info_msg())
    yield h
    h.close()


def _status(h, cond=lambda st, values: True, timeout=10.0):
    """Return the first diagnostics (status, values) from now on that satisfies ``cond``."""
    h.diags.clear()
    found = []

    def seen():
        for arr in h.diags:
            for st in arr.status:
                values = {kv.key: kv.value for kv in st.values}
                if cond(st, values):
                    found.append((st, values))
        h.diags.clear()
        return bool(found)
    assert h.spin_until(seen, timeout), 'no such diagnostics'
    return found[0]


def _send(h, stamp_ns, picture=FRAME.image, fresh=True):
    """Publish one frame (``fresh``: its own picture; else exactly ``picture``'s bytes)."""
    msg = image_msg(picture, 'bgr8', stamp=divmod(stamp_ns, 10**9))
    if not fresh:
        data = np.ascontiguousarray(picture).tobytes()
        msg.data = data
    h.img_pub.publish(msg)


def _until_received(h, n, send, timeout=10.0):
    """Call ``send()`` until the node has received ``n`` more frames (best-effort delivery)."""
    want = h.node.stats.received + n
    deadline = time.monotonic() + timeout
    while h.node.stats.received < want and time.monotonic() < deadline:
        send()
        h.spin_until(lambda: h.node.stats.received >= want, 0.15)
    assert h.node.stats.received >= want


def _clock_judged(h):
    """Send the stream's first frames, stamped now: they wait for the camera's clock."""
    for _ in range(MIN_LAG_FRAMES - 1):
        _until_received(h, 1, lambda: _send(h, h.node.get_clock().now().nanoseconds))
    assert "stream's first" in h.node.stats.last_rejection


def test_repeated_frames_are_fingerprinted_by_their_bytes():
    seen = RepeatedFrames(history=2)
    a, b, c = b'a' * 1000, b'b' * 1000, b'c' * 1000
    assert seen.check(a, 1) is None and seen.check(b, 2) is None
    assert seen.check(a, 3) == 1           # the first frame that carried the picture
    assert seen.check(a, 4) == 1
    assert seen.check(c, 5) is None        # history 2: b is now the oldest, a the newest
    assert seen.check(b, 6) is None        # forgotten
    assert seen.check(b'a' * 999, 7) is None
    assert seen.check(a, 8, (640, 480, 'mono8')) is None   # the same bytes, another shape
    with pytest.raises(ValueError):
        RepeatedFrames(history=0)


def test_a_frozen_camera_sends_no_pose_for_its_repeats_and_diagnostics_say_so(harness):
    """A driver repeating its last picture under new stamps gives one pose, not one per stamp."""
    h = harness
    clock = h.node.get_clock()
    _clock_judged(h)
    first = clock.now().nanoseconds
    _until_received(h, 1, lambda: _send(h, first, fresh=False))
    assert h.spin_until(lambda: len(h.poses) == 1, 10.0)
    assert stamp_to_ns(h.poses[0].header.stamp) == first
    for _ in range(6):                     # the same bytes again under new stamps
        _until_received(h, 1, lambda: _send(h, clock.now().nanoseconds, fresh=False))
    h.spin_until(lambda: len(h.poses) > 1, 1.0)
    assert len(h.poses) == 1
    assert h.node.stats.repeated >= 6
    st, values = _status(h, lambda st, v: 'repeated' in st.message)
    assert st.level == DiagnosticStatus.ERROR          # most recent frames were repeats
    assert 'frozen camera driver' in st.message
    assert int(values['repeated frames']) >= 6
    assert f'repeats the picture of {first * 1e-9:.3f} s' in values['last repeated frame']
    assert 'repeated image' in values['last rejection']
    # A new picture is measured again at once.
    _until_received(h, 1, lambda: _send(h, clock.now().nanoseconds))
    assert h.spin_until(lambda: len(h.poses) == 2, 10.0)


@pytest.mark.parametrize('harness', [[Parameter('reject_repeated_frames', value=False)]],
                         indirect=True)
def test_repeats_are_measured_when_the_check_is_off(harness):
    h = harness
    _clock_judged(h)
    for k in range(3):
        _until_received(h, 1, lambda: _send(h, h.node.get_clock().now().nanoseconds,
                                            fresh=False))
        assert h.spin_until(lambda: len(h.poses) == k + 1, 10.0)
    assert h.node.stats.repeated == 0


def _stream(h, offset_s, frames=8):
    """Send frames stamped ``offset_s`` off the node's clock (negative: behind), 30 Hz.

    Returns the stamps sent.
    """
    stamps = []
    for _ in range(frames):
        stamps.append(h.node.get_clock().now().nanoseconds + int(offset_s * 1e9))
        _until_received(h, 1, lambda: _send(h, stamps[-1]))
        time.sleep(1 / 30)
    return stamps


def test_stamps_behind_the_clock_are_measured_and_reported(harness):
    """Stamps 0.5 s behind the clock: ERROR with the measured offset, and nothing else changes.

    The poses still carry the image stamp (the bridge judges their age and refuses them).
    """
    h = harness
    _stream(h, -0.5)
    st, values = _status(h, lambda st, v: 'behind the clock' in st.message)
    assert st.level == DiagnosticStatus.ERROR
    least = float(values['image stamp lag, least (s)'])
    assert 0.5 <= least < 0.6
    assert f'{least:.3f} s behind' in st.message and 'stamp_offset_s' in st.message
    assert h.spin_until(lambda: len(h.poses) >= 1, 5.0)
    lag = (h.node.get_clock().now().nanoseconds - stamp_to_ns(h.poses[-1].header.stamp)) * 1e-9
    assert lag > 0.5


@pytest.mark.parametrize('harness', [[Parameter('stamp_offset_s', value=0.5)]], indirect=True)
def test_stamp_offset_corrects_a_camera_clock(harness):
    """With stamp_offset_s, the lag is the transport's and the poses carry the true time."""
    h = harness
    sent = _stream(h, -0.5)
    st, values = _status(h)
    assert 'behind the clock' not in st.message
    assert -0.05 < float(values['image stamp lag, least (s)']) < 0.1
    assert values['stamp offset applied (s)'] == '0.5'
    assert h.spin_until(lambda: len(h.poses) >= 1, 5.0)
    corrected = {s + 500_000_000 for s in sent}
    assert {stamp_to_ns(p.header.stamp) for p in h.poses} <= corrected


def test_stamps_ahead_of_the_clock_are_reported_and_not_measured(harness):
    """Measure no frame stamped after it arrived: its age is unknown.

    (The bridge would take its pose for that much younger than it is.)
    """
    h = harness
    _stream(h, +0.3)
    st, values = _status(h, lambda st, v: 'ahead of the clock' in st.message)
    assert st.level == DiagnosticStatus.ERROR
    assert float(values['image stamp lag, least (s)']) == pytest.approx(-0.3, abs=0.05)
    assert 'after it arrived' in values['last rejection']
    h.spin_until(lambda: h.poses, 0.5)
    assert not h.poses


def test_the_first_frames_wait_for_the_cameras_clock(harness):
    """A stream's first frames that look fresh are measured once its clock is judged.

    One frame's lag cannot tell a fresh frame from a late one of a camera clock ahead (a SITL
    was sent a target 0.33 s old from a camera 0.2 s ahead: its first frame, late).
    """
    h = harness
    sent = _stream(h, -0.01, frames=MIN_LAG_FRAMES + 2)
    # (The worker takes the latest frame: on a busy machine some of the last three are
    # replaced before it does.)
    assert h.spin_until(lambda: len(h.poses) >= 1, 10.0)
    assert {stamp_to_ns(p.header.stamp) for p in h.poses} <= set(sent[MIN_LAG_FRAMES - 1:])
    assert h.node.stats.rejected == MIN_LAG_FRAMES - 1
    st, _ = _status(h)
    assert 'clock' not in st.message, st.message


def test_a_first_frame_already_old_is_measured(harness):
    """A frame stamped 2 s before its arrival cannot pass for fresh, whatever the clock."""
    h = harness
    old = h.node.get_clock().now().nanoseconds - 2 * 10**9
    _until_received(h, 1, lambda: _send(h, old))
    assert h.spin_until(lambda: len(h.poses) == 1, 10.0)
    assert stamp_to_ns(h.poses[0].header.stamp) == old


def test_a_camera_clock_ahead_has_no_frame_measured_however_near_its_stamp_arrives(harness):
    """Once the frames say the camera's clock is ahead, none is measured.

    A simulator's clock steps: a frame of a camera 0.3 s ahead may arrive within the 50 ms
    one frame is allowed (three such targets reached a SITL before).
    """
    h = harness
    _stream(h, +0.3)
    _stream(h, +0.02, frames=3)
    assert 'median lag -0.' in h.node.stats.last_rejection
    h.spin_until(lambda: h.poses, 2.0)
    assert not h.poses
