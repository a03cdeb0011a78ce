# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Which H to follow when several are in view: the pad lock.

A hospital roof with two pads, a training field: a search of the whole frame finds every H,
best first, and following the best one would switch pads whenever the other looks better
(the autopilot would then steer between them mid-descent). The lock keeps one.

Pads are told apart by where each lies in the camera frame (the detection's translation ``t``,
metres): two pads differ in it by their separation, whatever their own yaws, the H's half
turn or the planar twin (which change the rotation, not ``t``). The vehicle's motion and
attitude move it, slowly between the frames of a track (each tracked frame updates the locked
pad's place); a full search after a gap compares with the last place, within a jump limit.
(The camera's position in each pad's own frame, ``-Rᵀt``, is not usable for this: the twin
moves it across the pad at small tilts, and two pads of different yaw can put it close.)

- **Acquisition**: with no lock, the H nearest the vertical below the camera, i.e. the one
  whose centre lies closest, horizontally, to the camera's plumb line (the length of x and y
  of ``-Rᵀt``, which the twin leaves about the same; pads lie level, so this needs neither the
  vehicle's attitude nor the extrinsics). The
  other H's in that frame are remembered as other pads. The choice settles over the first
  ``settle_s`` of image time: within it, an H nearer the vertical found in the same frame as
  the locked one takes the lock (a search can miss the nearer pad in the first frame: in
  bags/two_pads a 30 px H refused as orientation-ambiguous, the other pad found). After it the
  lock never moves to another pad.
- **While locked**: of the H's in a frame, the one nearest where the locked pad was last
  seen is that pad, unless it lies nearer an other pad's last place, or farther from the
  locked pad's place than :func:`jump_limit` (a share of the range): then no H in the frame
  is the locked pad. The rest are remembered (or refreshed) as other pads and counted as
  ignored. The limit matters when the search finds only the other pad (in 2 of 20 frames of
  bags/two_pads): taken as the locked one for lack of a rival, it switched pads.
- **Expiry**: the lock, and each other pad, is forgotten after ``timeout_s`` of image time
  unseen (the next H found is acquired as above), and at once when the stream goes back in
  time (a bag restarted).

- **A lone pad**: while no other pad is known, an H beyond the jump limit is refused only
  until the locked pad has been unseen for ``alone_s``, and is not remembered as another pad;
  after that it is acquired afresh. A ship's deck lost from a track as the vehicle pitched
  20 degrees to chase it was beyond the limit when seen again: remembered as another pad, it
  was refused for the lock's 10 s, and the deck drove out of view (the landing 39 m off).

Known limits: with another pad known, once the locked pad has been out of a track (out of
sight, or frames lost), the vehicle's motion and turn until it is seen again must move it
less than the jump limit and less than half the pads' separation (6 m for pads 12 m apart) in
the camera frame; otherwise its pad is refused until the lock expires (``timeout_s``), then
acquired afresh. With a lone pad, an H first seen alone within ``alone_s`` of the locked pad
is refused even if it is that pad.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..estimator import Detection


#: Other pads remembered at most (the oldest are forgotten by their timeout first).
MAX_OTHERS = 8


#: A detection farther from the locked pad's last place than this share of its range (or
#: MIN_JUMP_M) is not that pad: 0.4 of the range is a change of attitude of 23 degrees between
#: two places compared, and pads 12 m apart seen from 24 m are 0.49 of the range apart.
JUMP_SHARE, MIN_JUMP_M = 0.4, 2.0


def jump_limit(det: Detection) -> float:
    """Return how far (m) ``det`` may lie from the locked pad's last place."""
    return max(MIN_JUMP_M, JUMP_SHARE * float(np.linalg.norm(det.position)))


def camera_in_marker(det: Detection) -> np.ndarray:
    """Return the camera's position in the detection's marker frame, metres (3,)."""
    return -det.rotation.T @ det.position


def _off_vertical(det: Detection) -> float:
    """How far (m) the pad lies horizontally from the camera's plumb line (acquisition)."""
    return float(np.hypot(*camera_in_marker(det)[:2]))


def _distance(det: Detection, where: np.ndarray) -> float:
    """How far (m) a detection's pad is from ``where`` (a pad's place in the camera frame)."""
    return float(np.linalg.norm(np.asarray(det.position, float) - where))


class PadLock:
    """The pad a stream follows among the H's in view (see the module docstring).

    Args:
        timeout_s: the lock (and an other pad) is forgotten after this long unseen, image s.
        settle_s: how long after acquisition an H nearer the vertical takes the lock, image s.
        alone_s: with no other pad known, how long the locked pad's last place refuses an H
            beyond the jump limit, image s.
    """

    def __init__(self, timeout_s: float = 10.0, settle_s: float = 0.5,
                 alone_s: float = 0.5) -> None:
        for name, value in (('timeout_s', timeout_s), ('settle_s', settle_s),
                            ('alone_s', alone_s)):
            if not value >= 0:
                raise ValueError(f'{name} must be >= 0')
        self.timeout_s = float(timeout_s)
        self.settle_s = float(settle_s)
        self.alone_s = float(alone_s)
        self.moved = 0                          # times the settling lock moved to a nearer pad
        self._acquired = -np.inf                # image time the lock was acquired, s
        self._off_vertical = np.inf             # the locked pad's distance from the plumb line
        self.ignored = 0                        # detections of other pads left out, running
        self._where: np.ndarray | None = None   # the locked pad in the camera frame, m
        self._stamp = -np.inf
        self._others: list[tuple[np.ndarray, float]] = []   # (where, last seen) of the others

    @property
    def locked(self) -> bool:
        return self._where is not None

    def held(self, stamp: float) -> bool:
        """Tell whether a lock holds at image time ``stamp`` (not expired by then)."""
        self._expire(stamp)
        return self.locked

    def nearer_pad(self, detections: Sequence[Detection], stamp: float) -> Detection | None:
        """Return an H that takes the settling lock (another pad nearer the vertical), or None.

        For the frames a track follows without a full search: the locked pad's last place is
        remembered as another pad's, and the caller records the returned one as :meth:`seen`.
        """
        if self._where is None or not detections or not self.settling(stamp):
            return None
        best = min(detections, key=_off_vertical)
        if _off_vertical(best) >= self._off_vertical or self.distance(best) <= jump_limit(best):
            return None
        self._remember_other_place(self._where, self._stamp)
        self.moved += 1
        self.ignored += len(detections) - 1
        return best

    def settling(self, stamp: float) -> bool:
        """Tell whether the lock may still move to a pad nearer the vertical (``settle_s``)."""
        return 0.0 <= stamp - self._acquired <= self.settle_s

    @property
    def others(self) -> int:
        """Return how many other pads are remembered."""
        return len(self._others)

    def forget(self) -> None:
        """Drop the lock and the other pads: the next H found is acquired afresh."""
        self._where, self._stamp, self._others = None, -np.inf, []
        self._acquired, self._off_vertical = -np.inf, np.inf

    def _expire(self, stamp: float) -> None:
        fresh = lambda seen: 0.0 <= stamp - seen <= self.timeout_s   # noqa: E731
        if self._where is not None and not fresh(self._stamp):
            self.forget()
        self._others = [(w, t) for w, t in self._others if fresh(t)]

    def distance(self, det: Detection) -> float:
        """Return how far (m) a detection is from the locked pad's last place (inf if none)."""
        return float('inf') if self._where is None else _distance(det, self._where)

    def choose(self, detections: Sequence[Detection], stamp: float) -> Detection | None:
        """Return the detection of the locked pad (or the one to lock onto), or None.

        The other detections are remembered as other pads and counted in :attr:`ignored`.
        """
        self._expire(stamp)
        if not detections:
            return None
        nearest = min(detections, key=_off_vertical)
        if self._where is not None and len(detections) == 1 and not self._others and \
                self.distance(nearest) > jump_limit(nearest):
            if stamp - self._stamp <= self.alone_s:
                self.ignored += 1   # another pad, or the locked one moved: not remembered
                return None
            self.forget()           # the lone pad's last place no longer tells
        if self._where is None:
            chosen, self._acquired = nearest, float(stamp)
        else:
            chosen = min(detections, key=self.distance)
            if self.distance(chosen) > jump_limit(chosen) or \
                    any(_distance(chosen, w) < self.distance(chosen) for w, _ in self._others):
                chosen = None       # another pad's place: the locked one is not in view
            elif nearest is not chosen and self.settling(stamp) and \
                    _off_vertical(nearest) < _off_vertical(chosen):
                chosen = nearest    # still settling: the pad nearer the vertical is the one
                self.moved += 1
        refreshed: set[int] = set()
        for det in detections:
            if det is not chosen:
                self._remember_other(det, stamp, refreshed)
        self.ignored += len(detections) - (chosen is not None)
        return chosen

    def _remember_other_place(self, where: np.ndarray, stamp: float) -> None:
        """Add a pad's place (camera frame, m) last seen at ``stamp`` to the other pads."""
        if len(self._others) < MAX_OTHERS:
            self._others.append((np.array(where, float), float(stamp)))

    def _remember_other(self, det: Detection, stamp: float, refreshed: set[int]) -> None:
        """Refresh the nearest other pad's place with ``det`` (once a frame), or add one."""
        where = np.array(det.position, float)
        free = [k for k in range(len(self._others)) if k not in refreshed]
        if free:
            k = min(free, key=lambda i: _distance(det, self._others[i][0]))
            if _distance(det, self._others[k][0]) < self.distance(det):
                self._others[k] = (where, float(stamp))
                refreshed.add(k)
                return
        refreshed.add(len(self._others))
        self._remember_other_place(where, stamp)

    def seen(self, det: Detection, stamp: float) -> None:
        """Record that the locked pad (or the one acquired) was seen in the frame at ``stamp``."""
        self._expire(stamp)
        self._where, self._stamp = np.array(det.position, float), float(stamp)
        self._off_vertical = _off_vertical(det)
