# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""What the autopilot's own messages tell about the link: loss, silence, reboots.

No rclpy here. Every MAVLink message carries its sender's sequence number (one byte, one step
per message it sends on that link), so a gap between two consecutive numbers counts messages
the link lost on the way; a number behind the last one is a late (reordered) or repeated
datagram. A message's ``time_boot_ms`` that goes back by more than a second is an autopilot
that rebooted (a late datagram is late by less). A sender restarted quicker than the silence
limit numbers afresh before any message with a boot time says so: a run of numbers behind the
last one, or a large gap before a heartbeat, is taken for that until a boot time says
otherwise. The bridge's diagnostics use these to name the real cause of a silent link:
datagrams lost on the way, or nothing coming at all.
"""

from __future__ import annotations

from collections import deque


#: A boot time this far (ms) behind the newest one heard means the autopilot rebooted.
REBOOT_STEP_MS = 1000

#: This many consecutive sequence numbers behind the last one are a sender numbering afresh.
_FRESH_RUN = 3

#: A gap this large before a message without a boot time waits for one to be counted.
_LARGE_GAP = 32


class LinkHealth:
    """Loss, last message and reboots of one autopilot, from its messages' sequence numbers.

    Args:
        window_s: the loss is counted over the messages of the last ``window_s`` (monotonic
            seconds).
        silence_s: a message after this long without any is not numbered against the last
            one: a sender that rebooted meanwhile numbers afresh, and its first messages
            (boot STATUSTEXTs, a stream) need not say so by a boot time, nor come after a
            heartbeat.

    Not thread-safe: the link thread records, and the executor reads the counters (single
    int and float reads) and :meth:`loss` (it copies the window first).
    """

    def __init__(self, window_s: float = 10.0, silence_s: float = 3.0) -> None:
        self.window_s = window_s
        self.silence_s = silence_s
        self.last_heard: float | None = None    # monotonic, any message of the autopilot
        self.reboots = 0
        self.reordered = 0
        self._seq: int | None = None
        self._boot_ms: int | None = None
        self._late_seq = 0                        # the last 'late' number, and how many
        self._late_run = 0                        # ... consecutive ones came up to it
        self._pending = 0                          # a large gap awaiting a boot time
        self._events: deque[tuple[float, int]] = deque()   # (t, messages lost before it)

    def reset(self) -> None:
        """Forget the sequence and the boot clock (another autopilot, a reopened link)."""
        self._seq = self._boot_ms = None
        self._late_run = 0
        self._pending = 0
        self._events.clear()
        self.last_heard = None

    def resync(self) -> None:
        """Forget the sequence and a large gap not yet confirmed.

        After a silence, or a stream that stopped: a rebooted sender numbers afresh.
        """
        self._seq = None
        self._pending = 0

    def heard(self, seq: int, time_boot_ms: int | None, now: float) -> bool:
        """Record one message of the autopilot; True when it shows the autopilot rebooted."""
        if self.last_heard is not None and now - self.last_heard > self.silence_s:
            self._seq = None
        self.last_heard = now
        rebooted = False
        confirmed = 0                          # a large gap this message says was loss
        if time_boot_ms is not None:
            if self._boot_ms is not None and time_boot_ms < self._boot_ms - REBOOT_STEP_MS:
                rebooted = True
                self.reboots += 1
                self._seq = None               # its sequence starts again too
                self._pending = 0              # ... and its large gap was that
            else:
                confirmed, self._pending = self._pending, 0   # the same boot: it was loss
            if self._boot_ms is None or rebooted or time_boot_ms > self._boot_ms:
                self._boot_ms = time_boot_ms
        lost = 0
        if self._seq is not None:
            gap = (seq - self._seq - 1) % 256
            if gap >= 128:                    # behind the last one: late or repeated
                # Late datagrams come one by one; a run of consecutive numbers behind the
                # last one is a sender numbering afresh (restarted within the silence limit).
                follows = self._late_run and seq == (self._late_seq + 1) % 256
                self._late_seq, self._late_run = seq, self._late_run + 1 if follows else 1
                if self._late_run < _FRESH_RUN:
                    self.reordered += 1
                    self._events.append((now, confirmed))
                    self._trim(now)
                    return rebooted
                self.reordered -= self._late_run - 1
            lost = gap if gap < 128 else 0
            if lost >= _LARGE_GAP and time_boot_ms is None:
                # A heartbeat (no boot time) far ahead of the last number: a sender that
                # rebooted within the silence limit numbers afresh; counted as loss only once
                # a message with a boot time says it is the same boot.
                self._pending += lost
                lost = 0
        self._late_run = 0
        self._seq = seq
        self._events.append((now, lost + confirmed))
        self._trim(now)
        return rebooted

    def _trim(self, now: float) -> None:
        while self._events and now - self._events[0][0] > self.window_s:
            self._events.popleft()

    def loss(self, now: float) -> tuple[int, int]:
        """Return (messages received, messages lost) over the window before ``now``."""
        events = [e for e in list(self._events) if now - e[0] <= self.window_s]
        return len(events), sum(lost for _, lost in events)

    def loss_ratio(self, now: float) -> float:
        """Return the share of the autopilot's messages the link lost over the window (0-1)."""
        got, lost = self.loss(now)
        return lost / (got + lost) if got + lost else 0.0
