# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The flight's own place on the ROS graph.

A private rclpy context with one node, spun in a thread, that carries the camera, ``/clock``
(when the flight runs on the simulator's clock) and what the node and the bridge report in
``/diagnostics`` (the last of each, and every report with its time, for a fault's record).
"""

from __future__ import annotations

from dataclasses import dataclass
import threading
import time
from typing import Any

from ...ros.stamps import ns_to_stamp


@dataclass(frozen=True)
class Report:
    """One diagnostics status as heard: who, when (monotonic wall s), level, message, values."""

    source: str                 # 'node' or 'bridge'
    wall_s: float
    stamp_ns: int               # the array's header stamp (the sender's clock)
    level: int                  # 0 OK, 1 WARN, 2 ERROR
    message: str
    values: dict


class RosSide:
    """A private context and node for the flight's camera, spun in a thread until closed.

    Args:
        name: the node's name.
        clock: publish ``/clock`` (:meth:`publish_clock`), for a node and bridge that run
            with ``use_sim_time``.
    """

    def __init__(self, name: str = 'helipad_pose_sim_camera', clock: bool = False) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.executors import SingleThreadedExecutor
        from rosgraph_msgs.msg import Clock

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self._Clock = Clock
        self.clock_pub = self.node.create_publisher(Clock, '/clock', 10) if clock else None
        self._lock = threading.Lock()
        self._bridge_status: dict[str, str] = {}
        self._reports: list[Report] = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', self._on_diagnostics, 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._spin, name='sim_ros', daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop.is_set():
            self.executor.spin_once(timeout_sec=0.05)

    def _on_diagnostics(self, msg: Any) -> None:
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        for st in msg.status:
            source = ('bridge' if 'mavlink_bridge' in st.name else
                      'node' if 'helipad_pose_node' in st.name else None)
            if source is None:
                continue
            values = {kv.key: kv.value for kv in st.values}
            level = int.from_bytes(st.level, 'little') if isinstance(st.level, bytes) \
                else int(st.level)
            report = Report(source, time.monotonic(), stamp, level, st.message, values)
            with self._lock:
                self._reports.append(report)
                if source == 'bridge':
                    self._bridge_status = dict(values, message=st.message)

    def reports(self, source: str | None = None) -> list[Report]:
        """Return every diagnostics status heard so far (of ``source`` only, if given)."""
        with self._lock:
            return [r for r in self._reports if source is None or r.source == source]

    def bridge_status(self) -> dict[str, str]:
        """Return the bridge's last diagnostics (key -> value, and its ``message``)."""
        with self._lock:
            return dict(self._bridge_status)

    def publish_clock(self, sim_ns: int) -> None:
        """Publish ``/clock`` at ``sim_ns`` nanoseconds (only with ``clock``)."""
        if self.clock_pub is None:
            raise RuntimeError('this RosSide was made without clock=True')
        msg = self._Clock()
        msg.clock.sec, msg.clock.nanosec = ns_to_stamp(sim_ns)
        self.clock_pub.publish(msg)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)
