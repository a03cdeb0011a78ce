# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The bridge's MAVLink transport: pymavlink connections made safe for a link to a vehicle.

No rclpy here. Two things pymavlink 2.4.50 does that a link to a flying vehicle must not:

- **Signing.** Its ``check_signature`` stores a stream's timestamp *before* it verifies the
  signature, so one packet signed with a wrong key but a timestamp far in the future (same link
  id, system and component as the autopilot) makes every later genuine packet look like a
  replay: the autopilot is locked out for good. :func:`verify_signature_first` replaces the
  check on one connection: the signature is verified first, and only a verified packet's
  timestamp is accepted (replays and unsigned packets stay refused).
- **udpin.** Its UDP server sends every packet to every address that ever sent it one byte, and
  that list never shrinks. :class:`PeerUdpServer` sends only to one peer, the autopilot's
  address, which the bridge sets once it tracks the autopilot's heartbeat; before that it sends
  nothing. Each message keeps the address it came from (``last_source``), and a datagram's
  unfinished tail is dropped rather than joined to the next sender's bytes.
- **udpout.** Its client socket is unconnected: it parses a datagram from anyone who learns
  its port as if the autopilot had sent it. :class:`PeerUdpClient` connects the socket to the
  autopilot's address, so the kernel delivers that address's datagrams only, and reads them
  one datagram at a time as the udpin link does.
"""

from __future__ import annotations

from collections import deque
import errno
import hashlib
import hmac
import os
import socket
import types
from typing import Any


os.environ.setdefault('MAVLINK20', '1')  # before pymavlink is imported: MAVLink 2 framing

from pymavlink import mavutil  # noqa: E402


#: pymavlink's rule for a stream it has not seen: accepted if at most one minute behind ours
#: (signing timestamps count 10 µs).
NEW_STREAM_SLACK = 6000 * 1000
#: What a connected UDP socket's receive reports after an ICMP error came back for a datagram
#: it sent (port unreachable: the autopilot is not up yet; host or network administratively
#: prohibited or unknown: a firewall, a lost route). Nothing was received and the socket still
#: works; a new one would have a new source port, which PX4 does not answer.
ICMP_ERRORS = frozenset({errno.ECONNREFUSED, errno.EHOSTUNREACH, errno.ENETUNREACH,
                         errno.EHOSTDOWN, errno.ENONET, errno.ENOPROTOOPT})


def _check_signature(mav: Any, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
    """Check a MAVLink 2 signature, verifying it before trusting the timestamp.

    The packet ends with link id (1 byte), timestamp (6 bytes, little-endian, 10 µs units)
    and signature (6 bytes) = the first 48 bits of SHA-256(secret + packet up to the signature).
    """
    signing = mav.signing
    digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        return False                      # forged or corrupt: nothing about it is remembered
    tlow, thigh = mav.mav_sign_unpacker.unpack(msgbuf[-12:-6])
    timestamp = tlow + (thigh << 32)
    stream = (msgbuf[-13], src_system, src_component)
    last = signing.stream_timestamps.get(stream)
    if last is not None:
        if timestamp <= last:
            return False                  # a replay (or a reordered duplicate)
    elif timestamp + NEW_STREAM_SLACK < signing.timestamp:
        return False                      # a new stream far in the past: a replay
    signing.stream_timestamps[stream] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    return True


def raw_header(msg: Any) -> tuple[int, int, int] | None:
    """Return (sequence, system, component) from a message's own bytes, or None.

    For messages the bridge's dialect cannot decode (pymavlink's ``UNKNOWN_<id>``, an
    ArduPilot-only stream), whose header fields pymavlink leaves at 0: they still took a
    sequence number from their sender.
    """
    buf = msg.get_msgbuf() if hasattr(msg, 'get_msgbuf') else None
    if not buf:
        return None
    if buf[0] == 0xFD and len(buf) >= 10:       # MAVLink 2: magic, len, flags x2, seq, ...
        return buf[4], buf[5], buf[6]
    if buf[0] == 0xFE and len(buf) >= 6:        # MAVLink 1: magic, len, seq, ...
        return buf[2], buf[3], buf[4]
    return None


def verify_signature_first(conn: Any) -> None:
    """Replace pymavlink's signature check on ``conn`` (after ``setup_signing``)."""
    conn.mav.check_signature = types.MethodType(_check_signature, conn.mav)


class DatagramLink(mavutil.mavudp):
    """A UDP link that parses each datagram on its own and knows who sent each message.

    ``last_source`` (after ``recv_msg``) is the address the message came from.
    """

    def __init__(self, address: str, listen: bool, source_system: int,
                 source_component: int) -> None:
        super().__init__(address, input=listen, source_system=source_system,
                         source_component=source_component)
        self.last_source: tuple[str, int] | None = None
        self._pending: deque[tuple[Any, tuple[str, int]]] = deque()

    def recv_msg(self) -> Any:
        """Return the next message, or None when nothing is waiting."""
        self.pre_message()
        if not self._pending:
            try:
                data, source = self.port.recvfrom(mavutil.UDP_MAX_PACKET_LEN)
            except BlockingIOError:
                return None
            except OSError as err:
                if err.errno in ICMP_ERRORS:
                    return None
                raise
            for msg in self.mav.parse_buffer(data) or []:
                self._pending.append((msg, source))
            self._drop_partial(source)
            if not self._pending:
                return None
        msg, self.last_source = self._pending.popleft()
        self.post_message(msg)
        return msg

    def _drop_partial(self, source: tuple[str, int]) -> None:
        """Forget the unfinished message a datagram ended with.

        MAVLink over UDP never splits a message across datagrams, and datagrams from several
        senders share one parser: a stray start byte from anyone would otherwise swallow the
        autopilot's next few hundred bytes as the body of a bogus message.
        """
        mav = self.mav
        if mav.buf_len() > 0:
            partial = mav.buf[mav.buf_index:]
            mav.buf, mav.buf_index = bytearray(), 0
            mav.expected_length = mavutil.mavlink.HEADER_LEN_V1 + 2   # the parser's initial
            self._pending.append((mavutil.mavlink.MAVLink_bad_data(partial, 'truncated'),
                                  source))


class PeerUdpServer(DatagramLink):
    """A ``udpin:`` link that answers one peer (``peer``), not every address that wrote to it."""

    def __init__(self, address: str, source_system: int, source_component: int) -> None:
        super().__init__(address, True, source_system, source_component)
        self.peer: tuple[str, int] | None = None

    def write(self, buf: bytes) -> None:
        """Send to the peer only; nothing before a peer is known."""
        if self.peer is None:
            return
        try:
            self.port.sendto(buf, self.peer)
        except OSError:
            pass   # as pymavlink's UDP links: a lost datagram, the heartbeat tells the rest


class PeerUdpClient(DatagramLink):
    """A ``udpout:`` link that hears its destination only.

    The socket is connected to the destination (resolved once, at opening), so datagrams from
    any other address are discarded by the kernel before they reach the parser.

    Raises:
        OSError: when the destination does not resolve.
    """

    def __init__(self, address: str, source_system: int, source_component: int) -> None:
        super().__init__(address, False, source_system, source_component)
        host, port = self.destination_addr
        try:
            self.destination_addr = (socket.gethostbyname(host), port)
            self.resolved_destination_addr = self.destination_addr[0]
            self.port.connect(self.destination_addr)
        except OSError:
            self.port.close()
            raise

    def write(self, buf: bytes) -> None:
        """Send to the destination."""
        try:
            self.port.send(buf)
        except OSError:
            pass   # as pymavlink's UDP links: a lost datagram, the heartbeat tells the rest


def open_connection(connection: str, baud: int, source_system: int,
                    source_component: int) -> Any:
    """Open a pymavlink connection for a ``connection`` string (udpin/udpout: our UDP links).

    Raises:
        OSError, ValueError, serial.SerialException: when it cannot be opened.
    """
    for prefix, link in (('udpin:', PeerUdpServer), ('udp:', PeerUdpServer),
                         ('udpout:', PeerUdpClient)):   # pymavlink reads 'udp:' as udpin
        if connection.startswith(prefix):
            mavutil.set_dialect('common')
            return link(connection[len(prefix):], source_system, source_component)
    return mavutil.mavlink_connection(connection, baud=baud, source_system=source_system,
                                      source_component=source_component, dialect='common',
                                      autoreconnect=False)
