# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The bridge's UDP links on their own: what the kernel reports on a connected udpout socket."""

import errno
import socket
import time

from helipad_pose.ros import mavlink_link
from helipad_pose.ros.mavlink_link import open_connection
import pytest


class _ReportsError:
    """A socket whose next receive reports an error, as the kernel does after an ICMP error."""

    def __init__(self, port, code):
        self.port, self.code = port, code

    def recvfrom(self, n):
        if self.code is not None:
            code, self.code = self.code, None
            raise OSError(code, 'reported by the kernel')
        return self.port.recvfrom(n)

    def __getattr__(self, name):
        return getattr(self.port, name)


@pytest.mark.parametrize('code', [errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH,
                                  errno.EHOSTDOWN])
def test_udpout_survives_an_icmp_error(code):
    """A connected UDP socket reports the ICMP errors that come back for what it sent.

    Port unreachable (autopilot not up yet), host or network administratively prohibited (a
    firewall): nothing was received, the link stays open. Closing it and opening a new one
    would change the bridge's source port, which PX4 does not answer.
    """
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as autopilot:
        autopilot.bind(('127.0.0.1', 0))
        link = open_connection(f'udpout:127.0.0.1:{autopilot.getsockname()[1]}', 57600, 1, 191)
        try:
            link.write(b'\xfe')            # the bridge speaks first; learn its address
            _, bridge = autopilot.recvfrom(64)
            port = link.port
            link.port = _ReportsError(port, code)
            assert link.recv_msg() is None
            # Still the same socket, and it hears the autopilot.
            heartbeat = link.mav.heartbeat_encode(6, 8, 0, 0, 4).pack(link.mav)
            autopilot.sendto(heartbeat, bridge)
            deadline = time.monotonic() + 10.0
            msg = None
            while msg is None and time.monotonic() < deadline:
                msg = link.recv_msg()
            assert msg is not None and msg.get_type() == 'HEARTBEAT'
            assert link.port.getsockname() == bridge
        finally:
            link.close()


def test_udpout_other_socket_errors_still_raise():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as autopilot:
        autopilot.bind(('127.0.0.1', 0))
        link = open_connection(f'udpout:127.0.0.1:{autopilot.getsockname()[1]}', 57600, 1, 191)
        link.port = _ReportsError(link.port, errno.EBADF)
        try:
            with pytest.raises(OSError):
                link.recv_msg()
        finally:
            link.close()


def test_udpout_that_does_not_resolve_closes_its_socket(monkeypatch):
    opened = []

    class Recorded(socket.socket):

        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            opened.append(self)

    def unresolved(host):
        raise socket.gaierror(socket.EAI_NONAME, 'Name or service not known')

    monkeypatch.setattr(socket, 'socket', Recorded)
    monkeypatch.setattr(mavlink_link.socket, 'gethostbyname', unresolved)
    with pytest.raises(OSError):
        open_connection('udpout:autopilot.invalid:14550', 57600, 1, 191)
    assert opened and all(s.fileno() == -1 for s in opened)
