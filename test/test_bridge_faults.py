# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The bridge on a faulty link: a restart, lost datagrams, an autopilot that reboots."""

import re
import time

from diagnostic_msgs.msg import DiagnosticStatus
from helipad_pose.ros.link_health import LinkHealth
import pytest
from rcl_interfaces.msg import Log
from test_bridge import free_port, mavlink, P_FLU, Rig, STATE


pytestmark = pytest.mark.ros


def test_loss_and_reboots_from_sequence_numbers_and_boot_time():
    h = LinkHealth(window_s=10.0)
    # 252, 255, 1 and 2 lost (the number wraps at 256)
    for k, seq in enumerate([250, 251, 253, 254, 0, 3]):
        assert not h.heard(seq, 1000 + 100 * k, float(k))
    assert h.loss(5.0) == (6, 4) and h.loss_ratio(5.0) == pytest.approx(4 / 10)
    assert not h.heard(2, 1700, 6.0)                         # late: behind the last one
    assert h.reordered == 1 and h.loss(6.0) == (7, 4)
    assert not h.heard(4, 1650, 7.0)                         # 50 ms back: reordered, no reboot
    assert h.heard(9, 120, 8.0) and h.reboots == 1           # the boot clock went back 1.6 s
    assert not h.heard(10, 220, 9.0) and h.loss(9.0) == (10, 4)
    assert h.loss(20.0) == (0, 0)                             # the window moved on
    h.resync()
    assert not h.heard(200, 320, 21.0) and h.loss(21.0) == (1, 0)


def test_an_autopilot_numbering_afresh_without_a_silence_is_no_loss():
    # A SITL restarted quicker than the silence limit: its heartbeats (no boot time) come
    # first, numbered from 0. Behind the last number, three in a row are a fresh numbering,
    # not late datagrams; ahead of it, the gap is taken back once a boot time tells the
    # reboot. (Counted, they were "30 % of its messages lost" for the window's 10 s.)
    h = LinkHealth(window_s=10.0, silence_s=3.0)
    for k in range(20):
        h.heard(100 + k, 5000 + 100 * k, 0.1 * k)          # 100-119, boot clock 5-7 s
    h.heard(3, None, 2.5)                                  # one late datagram: reordered
    assert h.reordered == 1 and h.loss(2.5) == (21, 0)
    for k, seq in enumerate((0, 1, 2, 3, 4)):
        h.heard(seq, None, 3.0 + 0.1 * k)                  # behind 119: a fresh numbering
    assert h.reordered == 1 and h.loss(3.5) == (26, 0)
    h2 = LinkHealth(window_s=10.0, silence_s=3.0)
    for k in range(20):
        h2.heard(k, 5000 + 100 * k, 0.1 * k)               # 0-19
    h2.heard(60, None, 2.2)                                # numbered afresh from 60
    h2.heard(61, None, 2.3)
    assert h2.loss(2.3) == (22, 0)                         # 40 'lost': not yet counted
    assert h2.heard(62, 300, 2.4) and h2.reboots == 1      # the boot clock went back
    assert h2.loss(2.4) == (23, 0)
    # The same gap within one boot (a 40-message outage): counted at the next boot time.
    h2.heard(103, None, 2.5)
    h2.heard(104, 400, 2.6)
    assert h2.loss(2.6) == (25, 40)


def test_a_message_after_a_silence_is_not_numbered_against_the_last_one():
    # A SITL restarted 40 s later: its first messages (no boot time, no heartbeat first)
    # number afresh from 0; counted against the last one they were 199 messages lost.
    h = LinkHealth(window_s=10.0, silence_s=3.0)
    for k, seq in enumerate(range(50, 60)):
        h.heard(seq, None, 0.1 * k)
    for k, seq in enumerate(range(0, 10)):
        h.heard(seq, None, 41.0 + 0.1 * k)
    assert h.loss(42.0) == (10, 0) and h.loss_ratio(42.0) == 0.0
    # Inside the silence limit a gap still counts: 3 lost over 2.5 s.
    h.heard(13, None, 44.4)
    assert h.loss(44.5) == (11, 3)


def _streaming(rig, hz=10.0, heartbeats=True, skip_every=0):
    """Let the autopilot send SYSTEM_TIME at ``hz`` (each ``skip_every``-th one lost)."""
    ap, state = rig.ap, {'next': 0.0, 'k': 0}
    if not heartbeats:
        ap.heartbeat = lambda: None

    def stream():
        if time.monotonic() < state['next']:
            return
        state['next'] = time.monotonic() + 1.0 / hz
        state['k'] += 1
        if skip_every and state['k'] % skip_every == 0:
            ap.conn.mav.seq = (ap.conn.mav.seq + 1) % 256     # lost on the way
            return
        ap.conn.mav.system_time_send(0, ap.time_boot_ms())
    rig.each_spin = stream


def test_a_restarted_bridge_finds_the_autopilot_from_its_stream_not_its_heartbeat():
    """Lock onto the autopilot from the stream it was asked for, without its heartbeat.

    Udpin, the autopilot speaking first: its SYSTEM_TIME (which the bridge asked for before
    it restarted) locks the bridge and gives it the address to send to: the first target goes
    out before any heartbeat (1 Hz: a restarted bridge waited up to a second).
    """
    port = free_port()
    rig = Rig({'profile': 'ardupilot_body_frd'}, connection=f'udpin:127.0.0.1:{port}')
    rig.ap.close()
    rig.ap = type(rig.ap)(port, connection=f'udpout:127.0.0.1:{port}')
    try:
        _streaming(rig, heartbeats=False)
        assert rig.spin(5.0, until=lambda: rig.bridge.autopilot == (1, 1))
        assert rig.bridge.last_heartbeat is None
        assert rig.targets_from_poses(1)
        assert rig.bridge.last_heartbeat is None               # none heard all along
    finally:
        rig.close()


def test_messages_outside_the_dialect_are_not_taken_for_loss():
    """Number the autopilot's messages the bridge's dialect cannot decode too.

    An ArduPilot streams messages of its own dialect (AHRS2 here) between the common ones;
    pymavlink leaves their header at 0, and their sequence numbers, skipped, counted as loss
    (38 of 82 in this test).
    """
    from pymavlink.dialects.v20 import ardupilotmega
    from helipad_pose.ros.mavlink_link import raw_header
    rig = Rig({})
    try:
        rig.linked()
        ap = rig.ap
        own = ardupilotmega.MAVLink(None, srcSystem=1, srcComponent=1)
        packed = own.ahrs2_encode(0.0, 0.0, 0.0, 0.0, 0, 0)
        state = {'next': 0.0, 'sent': 0}

        def stream():
            if time.monotonic() < state['next']:
                return
            state['next'] = time.monotonic() + 0.05
            ap.conn.mav.system_time_send(0, ap.time_boot_ms())
            own.seq = ap.conn.mav.seq
            buf = packed.pack(own)
            assert raw_header(type('M', (), {'get_msgbuf': lambda self: buf})()) == \
                (own.seq, 1, 1)
            ap.conn.write(buf)
            ap.conn.mav.seq = (ap.conn.mav.seq + 1) % 256
            state['sent'] += 1
        rig.each_spin = stream
        assert rig.spin(10.0, until=lambda: state['sent'] >= 40)
        got, lost = rig.bridge.health.loss(time.monotonic())
        assert got >= 60 and lost == 0, (got, lost)
    finally:
        rig.close()


def test_a_lossy_link_is_named_lossy_and_a_silent_one_silent():
    """Name lost datagrams as loss, and silence after loss as such.

    Heartbeats lost while the rest arrives: a WARN naming the loss (the bridge used to say
    'no heartbeat' and blame PX4's address lock).
    """
    rig = Rig({'heartbeat_timeout_s': 0.5})
    try:
        diags = rig.diagnostics()
        rig.linked()
        _streaming(rig, heartbeats=False, skip_every=4)          # 25 % lost, no heartbeat
        seen = []

        def lossy():
            seen.extend(d.status[0] for d in diags)
            diags.clear()
            return any('other messages arrive' in st.message for st in seen)
        assert rig.spin(10.0, until=lossy)
        st = next(st for st in seen if 'other messages arrive' in st.message)
        assert st.level == DiagnosticStatus.WARN
        # 25 % of the stream, less over a window that began with the link's lossless start.
        lost = int(re.search(r'(\d+)% of its messages lost on the link', st.message).group(1))
        assert 10 <= lost <= 25, st.message
        assert not any('PX4' in st.message for st in seen)
        values = {kv.key: kv.value for kv in st.values}
        assert values['autopilot messages lost (last 10 s)'].endswith(f'({lost}%)')
        # Nothing at all any more: an ERROR that names the loss before the silence.
        rig.each_spin = None
        seen.clear()

        def silent():
            seen.extend(d.status[0] for d in diags)
            diags.clear()
            return any(st.level == DiagnosticStatus.ERROR for st in seen)
        assert rig.spin(15.0, until=silent)
        st = next(st for st in seen if st.level == DiagnosticStatus.ERROR)
        assert st.message.startswith('nothing heard from the autopilot') and 'lost' in st.message
    finally:
        rig.close()


@pytest.mark.slow
def test_an_autopilot_reboot_starts_the_vehicle_state_again():
    """Start the vehicle state again when the boot clock goes back (a reboot).

    The streams are asked for again; no target is composed with a sample of the old boot.
    """
    rig = Rig({'profile': 'px4_local_ned'})
    try:
        rig.linked(state=STATE)
        targets = rig.targets_from_poses(3, age=0.1, state=STATE, attempts=40)
        assert len(targets) >= 3, rig.bridge.counts
        old_state = rig.bridge.vehicle
        requests = len(rig.ap.of_type('COMMAND_LONG'))
        # Reboot: the boot clock and the sequence start again, the vehicle elsewhere.
        rig.ap.boot = time.monotonic()
        rig.ap.conn.mav.seq = 0
        moved = ((30.0, -5.0, -12.0), STATE[1])
        assert rig.spin(10.0, until=lambda: rig.bridge.health.reboots == 1, state=moved)
        assert rig.bridge.vehicle is not old_state
        assert rig.spin(10.0, until=lambda: len(rig.ap.of_type('COMMAND_LONG')) > requests,
                        state=moved)
        n = len(rig.ap.of_type('LANDING_TARGET'))
        after = rig.targets_from_poses(n + 3, age=0.1, state=moved, attempts=60)[n:]
        assert len(after) >= 3, rig.bridge.counts
        for m in after:     # composed with the new boot's state: 12 m up at (30, -5)
            assert m.frame == mavlink.MAV_FRAME_LOCAL_NED
            assert abs(m.x - 30.0) < 12.0 and m.z == pytest.approx(-12.0 + 9.0, abs=0.5)
    finally:
        rig.close()


def test_every_pose_too_old_is_a_warning_that_points_at_the_clock():
    """Poses that all arrive 0.6 s old (a camera 0.5 s behind): the link is fine, the poses not."""
    rig = Rig({})
    try:
        diags = rig.diagnostics()
        rig.linked()
        seen = []

        def warned():
            rig.pose(P_FLU, age=0.6)
            seen.extend(d.status[0] for d in diags)
            diags.clear()
            return any('too old' in st.message for st in seen)
        assert rig.spin(15.0, until=warned)
        st = next(st for st in seen if 'too old' in st.message)
        assert st.level == DiagnosticStatus.WARN
        assert 'every pose of the last 5 s refused as too old: 0.6' in st.message
        assert 'clock offset' in st.message
        assert not rig.ap.of_type('LANDING_TARGET')
    finally:
        rig.close()


@pytest.mark.slow
def test_a_quick_reboot_is_found_from_the_stream_that_stopped():
    """Find a quick reboot from the stream that stopped.

    An autopilot back before the heartbeat timeout has forgotten the SYSTEM_TIME asked for:
    when it stops while heartbeats come, the bridge asks again, and its boot time tells.
    """
    rig = Rig({'heartbeat_timeout_s': 3.0})
    rig.ap.boot = time.monotonic() - 600.0      # up for 10 minutes
    try:
        rig.linked()
        _streaming(rig)
        asked = lambda: [c for c in rig.ap.of_type('COMMAND_LONG')   # noqa: E731
                         if c.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and c.param1 == 2]
        assert rig.spin(5.0, until=lambda: asked())
        assert rig.spin(6.0, until=lambda: rig.bridge._stream_heard > 0)
        n = len(asked())
        # The reboot: no stream (forgotten), a new boot clock and sequence; heartbeats go on.
        rig.each_spin = None
        rig.ap.boot = time.monotonic()
        rig.ap.conn.mav.seq = 0
        assert rig.spin(15.0, until=lambda: len(asked()) > n)     # asked again
        _streaming(rig)                                           # ... and it comes again
        assert rig.spin(5.0, until=lambda: rig.bridge.health.reboots == 1)
    finally:
        rig.close()


@pytest.mark.slow
def test_a_stream_that_never_came_is_asked_for_again_quietly():
    """Ask again for a SYSTEM_TIME that never came, without taking it for a reboot.

    An autopilot (or a router) that does not send it: asked every 5 s, said once; the "no
    longer comes (rebooted?)" of a stream that stopped is not logged every 5 s for ever.
    """
    rig = Rig({'heartbeat_timeout_s': 3.0})
    logs = []
    rig.peer.create_subscription(Log, '/rosout', lambda m: logs.append(m.msg), 100)
    try:
        rig.linked()
        asked = lambda: [c for c in rig.ap.of_type('COMMAND_LONG')   # noqa: E731
                         if c.command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL and c.param1 == 2]
        assert rig.spin(25.0, until=lambda: len(asked()) >= 3)
        assert rig.spin(5.0, until=lambda: any('does not come' in m for m in logs)), logs
        assert sum('does not come' in m for m in logs) == 1
        assert not any('rebooted' in m for m in logs), logs
        assert rig.bridge.health.reboots == 0
    finally:
        rig.close()
