# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Faults of the processes and the link, injected in flight.

A killed node or bridge, a lossy late link, a starved CPU, an autopilot that reboots (see
:mod:`.faults` for the options and the record).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import sys
import time
from typing import Any

import numpy as np

from .faults import (Fault, frames_by_usec, last_values, level_messages, max_value,
                     targets_between)
from .report import FlightResult


class KillRestart(Fault):
    """The node or the bridge SIGKILLed at a height, started again a while later."""

    process = 'bridge'
    max_speedup = 1.0

    def install(self, plan: Any) -> None:
        self.killed = self.restarted = None
        self.restarted_wall = math.inf
        plan.hooks.at_height(self.options.at, self._kill)
        plan.records.append(self.record)

    def _kill(self, flight: Any, pose: Any) -> None:
        flight.procs.kill(self.process)
        self.killed = pose.time_s
        self.note(pose.time_s, f'{self.process} killed (SIGKILL) at {pose.height:.2f} m')
        flight.plan.hooks.at_time(pose.time_s + self.options.restart_after_s, self._restart)

    def _restart(self, flight: Any, pose: Any) -> None:
        flight.procs.restart(self.process)
        self.restarted, self.restarted_wall = pose.time_s, time.monotonic()
        self.note(pose.time_s, f'{self.process} started again at {pose.height:.2f} m')

    def summary(self, flight: Any, result: FlightResult, land_t0: float) -> dict:
        if self.restarted is None:
            return {'restarted': False}
        after = targets_between(flight, self.restarted)
        frames = frames_by_usec(flight)
        # A target on its way when the process died (its picture taken before the kill, the
        # datagram a few ms behind) arrives inside the window: counted apart from the others.
        down = targets_between(flight, self.killed, self.restarted)
        in_flight = [m for _, m in down
                     if m.time_usec in frames and frames[m.time_usec].time_s < self.killed]
        out = {'down_s': round(self.restarted - self.killed, 3),
               'targets_while_down': len(down) - len(in_flight),
               'targets_on_their_way_at_the_kill': len(in_flight),
               'first_target_after_restart_s': round(after[0][0] * 1e-9 - self.restarted, 3)
               if after else None}
        if self.process == 'node':
            out.update(self._node_summary(flight))
        return out

    def _node_summary(self, flight: Any) -> dict:
        """Return what the restarted node saw, and what the bridge sent from the old one's."""
        frames = frames_by_usec(flight)
        late = [(a * 1e-9 - frames[m.time_usec].time_s)
                for a, m in targets_between(flight, self.killed)
                if m.time_usec in frames and frames[m.time_usec].time_s < self.killed]
        detections = flight.camera.detections()
        seen = [f.time_s for f in flight.camera.frames()
                if f.time_s >= self.restarted and f.stamp_ns in detections]
        stream = last_values(flight, 'node', (
            'frames received', 'frames lost before the node (from stamp gaps)',
            'frames lost in the middleware (message_lost)'))
        received = int(stream.get('frames received', 0))
        lost = int(stream.get('frames lost before the node (from stamp gaps)', 0))
        return {'first_pose_after_restart_s': round(seen[0] - self.restarted, 3)
                if seen else None,
                'targets_from_the_old_node_after_the_kill': len(late),
                'their_max_age_s': round(max(late), 3) if late else None,
                'restarted_node_frames_received': received,
                'restarted_node_frames_lost_before_it': lost,
                'restarted_node_message_lost':
                    int(stream.get('frames lost in the middleware (message_lost)', 0)),
                'restarted_node_delivery': round(received / (received + lost), 3)
                if received + lost else None}


class KillNode(KillRestart):
    process = 'node'


class LossyLink(Fault):
    """Datagrams between bridge and autopilot dropped at random and held a random while."""

    def install(self, plan: Any) -> None:
        self.started = None
        self._rng = np.random.default_rng(self.options.seed)
        plan.hooks.on('airborne', self._start)
        plan.records.append(self.record)

    def _start(self, flight: Any, pose: Any) -> None:
        o, rng = self.options, self._rng            # drawn on the relay's thread only
        flight.relay.passes = lambda direction, data: bool(rng.random() >= o.loss)
        flight.relay.delay = lambda direction, data: float(rng.uniform(*o.delay_s))
        self.started = pose.time_s
        self.note(pose.time_s, f'link: {o.loss:.0%} lost both ways, each datagram held '
                               f'{o.delay_s[0] * 1e3:.0f}-{o.delay_s[1] * 1e3:.0f} ms')

    def summary(self, flight: Any, result: FlightResult, land_t0: float) -> dict:
        reached = targets_between(flight, self.started)
        dropped = [t for t, _ in flight.relay.dropped_targets if t * 1e-9 >= self.started]
        stamps = [m.time_usec for _, m in reached]
        newest, reordered = -1, 0
        for s in stamps:
            reordered += s < newest
            newest = max(newest, s)
        precland = result.extras.get('precland', {})
        return {'targets_sent_by_the_bridge': len(reached) + len(dropped),
                'targets_reaching_the_autopilot': len(reached),
                'targets_lost_on_the_link': len(dropped),
                'targets_out_of_order': reordered,
                'autopilot_pl_messages_acquired': precland.get('acquired_messages'),
                'bridge_heartbeat_age_max_s': max_value(flight, 'bridge',
                                                        'autopilot heartbeat age (s)'),
                'bridge_warnings': level_messages(flight, 'bridge', self.window)}


class StarvedCpu(Fault):
    """Node and bridge beside busy loops from the LAND switch on; the speed-up held.

    The loops, the node and the bridge all run ``NICE`` lower than the simulator and the
    flight's camera: on a vehicle the autopilot and the camera are other hardware, and a
    starved simulator would only slow the world down with them (its clock is the flight's).
    """

    NICE = 5

    def install(self, plan: Any) -> None:
        self.started = None
        plan.hooks.on('land', self._start)
        plan.records.append(self.record)

    def _start(self, flight: Any, pose: Any) -> None:
        flight.driver.hold_speedup()
        for name in ('node', 'bridge'):
            lower_priority(flight.procs.get(name).pid, self.NICE)
        for k in range(self.options.busy_loops):
            flight.procs.start(f'busy{k}', [sys.executable, '-c',
                                            f'import os\nos.nice({self.NICE})\nwhile True: pass'],
                               flight.out / f'busy{k}.log')
        self.started = pose.time_s
        self.note(pose.time_s, f'{self.options.busy_loops} busy loops started beside node and '
                               f'bridge (all nice {self.NICE}); the simulator speed-up held')

    def summary(self, flight: Any, result: FlightResult, land_t0: float) -> dict:
        end = land_t0 + result.time_to_land_s
        frames = flight.camera.frames()
        detections = flight.camera.detections()

        def rates(t0: float, t1: float) -> dict:
            """Frames, poses and targets per second of the flight clock within [t0, t1)."""
            seen = [f for f in frames if t0 <= f.time_s < t1]
            return {'frames': round(len(seen) / (t1 - t0), 2),
                    'poses': round(sum(f.stamp_ns in detections for f in seen) / (t1 - t0), 2),
                    'targets': round(len(targets_between(flight, t0, t1)) / (t1 - t0), 2)}
        return {'per_s_hover': rates(land_t0 - 2.0, land_t0),
                'per_s_descent': rates(land_t0, end),
                'node_latency_max_ms': max_value(flight, 'node', 'processing latency max (ms)',
                                                 self.window),
                'node_dropped_frames': last_values(flight, 'node', ('dropped frames',))
                .get('dropped frames'),
                'target_true_age_max_ms': result.latency_ms.get('true_age_max'),
                'bridge_dropped_stale': last_values(flight, 'bridge', ('dropped stale',))
                .get('dropped stale')}


def lower_priority(pid: int, nice: int) -> None:
    """Add ``nice`` to every thread of process ``pid`` (Linux: niceness is per thread)."""
    for task in Path(f'/proc/{pid}/task').iterdir():
        tid = int(task.name)
        try:
            os.setpriority(os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + nice)
        except (ProcessLookupError, PermissionError):
            pass     # a thread that ended meanwhile


class AutopilotReboot(Fault):
    """The autopilot reboots in the hover before the descent (SITL killed, started again)."""

    def install(self, plan: Any) -> None:
        self.down = self.back = None
        plan.hooks.on('hover', self._reboot)
        plan.records.append(self.record)

    def _reboot(self, flight: Any, pose: Any) -> None:
        check, driver = flight.procs.check, flight.driver
        self.down = driver.reboot(flight.procs, check)
        self.note(self.down, f'autopilot killed in the hover at {pose.height:.1f} m, started '
                             'again (on the ground, a new boot clock)')
        self.back = driver.truth().time_s
        self.note(self.back, 'EKF using GPS again; take-off')
        driver.take_off(flight.plan.altitude, check)
        driver.prepare_descent(flight.camera, check)
        self.note(driver.truth().time_s, f'hovering again at {driver.truth().height:.1f} m')

    def summary(self, flight: Any, result: FlightResult, land_t0: float) -> dict:
        if self.down is None:
            return {'rebooted': False}
        self.window = (self.down, self.window[1])
        bridge = last_values(flight, 'bridge', ('autopilot reboots', 'reconnects'))
        return {'down_s': round(self.back - self.down, 3),
                'targets_while_the_autopilot_was_down': len(targets_between(flight, self.down,
                                                                            self.back)),
                'bridge_autopilot_reboots_seen': bridge.get('autopilot reboots'),
                'bridge_heartbeat_age_max_s': max_value(flight, 'bridge',
                                                        'autopilot heartbeat age (s)'),
                'bridge_warnings': level_messages(flight, 'bridge', self.window)}


KINDS = {'kill-bridge': KillRestart, 'kill-node': KillNode, 'lossy-link': LossyLink,
         'starved-cpu': StarvedCpu, 'autopilot-reboot': AutopilotReboot}
