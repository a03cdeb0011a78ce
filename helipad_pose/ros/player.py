# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""The realtime bag player (``helipad-pose replay --realtime``): a bag onto the ROS graph.

Publishes every message of a bag (:mod:`helipad_pose.ros.bags`) with its recorded timing, and
``/clock`` with the recorded time, so a running node and bridge (``use_sim_time:=true``) process
it unmodified. Sensor topics use the sensor-data QoS, the others depth 10.
"""

from __future__ import annotations

import importlib
from pathlib import Path
import time
from typing import Any, Callable

from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock

from .bags import messages, open_reader
from .stamps import ns_to_stamp
from ..core.errors import HelipadError


def _ros_type(msgtype: str) -> Any:
    pkg, _, name = msgtype.split('/')
    try:
        return getattr(importlib.import_module(f'{pkg}.msg'), name)
    except (ImportError, AttributeError):
        raise HelipadError(f'message type {msgtype} is not installed') from None


def replay_realtime(bag: str | Path, node: Node, rate: float = 1.0, loop: bool = False,
                    spin: Callable[[float], Any] | None = None, clock: bool = True) -> int:
    """Publish the bag's messages with their recorded timing; returns messages published.

    Args:
        node: the rclpy node to publish from.
        rate: speed factor (> 0, finite). loop: start over at the end.
        spin: called once before each message with the time until it is due (seconds; zero
            or less when late), e.g. to spin an executor in-process meanwhile; it may return
            later than that (the following messages keep their spacing, none is skipped). By
            default the process sleeps.
        clock: also publish ``/clock`` with the recorded time (for ``use_sim_time``).

    Raises:
        HelipadError: a bad rate, an unreadable bag (``BagError``), an unknown message type.
    """
    if not (0 < rate < float('inf')):
        raise HelipadError(f'--rate must be a positive number, got {rate}')
    wait = spin or (lambda delay: time.sleep(max(delay, 0.0)))
    sent = 0
    with open_reader(bag) as reader:
        pubs: dict = {}
        clock_pub = node.create_publisher(Clock, '/clock', 10) if clock else None
        try:
            for c in reader.connections:
                cls = _ros_type(c.msgtype)
                qos = qos_profile_sensor_data if c.msgtype.startswith('sensor_msgs') else 10
                pubs[c.id] = (node.create_publisher(cls, c.topic, qos), cls)
            while True:
                first = None
                start = time.monotonic()
                for conn, timestamp, raw in messages(reader):
                    if first is None:
                        first = timestamp
                    due = start + (timestamp - first) * 1e-9 / rate
                    wait(due - time.monotonic())
                    # A slow spin delays the rest alike rather than bunching it up.
                    start += max(0.0, time.monotonic() - due)
                    if clock_pub is not None:
                        msg = Clock()
                        msg.clock.sec, msg.clock.nanosec = ns_to_stamp(timestamp)
                        clock_pub.publish(msg)
                    pub, cls = pubs[conn.id]
                    pub.publish(deserialize_message(bytes(raw), cls))
                    sent += 1
                if not loop:
                    break
        finally:
            for pub, _ in pubs.values():
                node.destroy_publisher(pub)
            if clock_pub is not None:
                node.destroy_publisher(clock_pub)
    return sent
