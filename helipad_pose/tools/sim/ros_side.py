# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The flight's own place on the ROS graph.

A private rclpy context with one node, spun in a thread, that carries the camera, ``/clock``
(when the flight runs on the simulator's clock) and what the bridge reports in ``/diagnostics``.
"""

from __future__ import annotations

import threading
from typing import Any

from ...ros.stamps import ns_to_stamp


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
        for st in msg.status:
            if 'mavlink_bridge' in st.name:
                status = {kv.key: kv.value for kv in st.values}
                status['message'] = st.message
                with self._lock:
                    self._bridge_status = status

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
