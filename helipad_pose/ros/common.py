# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Helpers shared by the rclpy layers.

Parameters from the table, the Jazzy main (with the shipped Fast DDS profile unless another is
set), time stamps, pose messages.
"""

from __future__ import annotations

import os
from pathlib import Path
import sys
from typing import Any, Callable, Mapping, MutableMapping

from geometry_msgs.msg import Pose
import numpy as np
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, ParameterType
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from ..core.errors import HelipadError
from ..core.frames import PoseFields
from ..core.params import Param


def descriptor(param: Param) -> ParameterDescriptor:
    """Return the ROS parameter descriptor of a table entry (type, range or choices)."""
    d = ParameterDescriptor(name=param.name, description=param.description,
                            read_only=param.read_only)
    default = param.default
    if isinstance(default, bool):
        d.type = ParameterType.PARAMETER_BOOL
    elif isinstance(default, str):
        d.type = ParameterType.PARAMETER_STRING
        if param.choices is not None:
            d.additional_constraints = 'one of: ' + ', '.join(param.choices)
    elif isinstance(default, list):
        d.type = ParameterType.PARAMETER_DOUBLE_ARRAY
        d.additional_constraints = f'{param.length} finite numbers'
    elif isinstance(default, int):
        d.type = ParameterType.PARAMETER_INTEGER
        if param.bounds is not None:
            lo, hi = param.bounds
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    else:
        d.type = ParameterType.PARAMETER_DOUBLE
        if param.bounds is not None:
            lo, hi = param.bounds
            d.floating_point_range = [FloatingPointRange(from_value=float(lo),
                                                         to_value=float(hi), step=0.0)]
    return d


def declare_parameters(node: Node, table: Mapping[str, Param]) -> dict[str, Any]:
    """Declare every parameter of ``table`` on ``node``; returns name -> value in force."""
    for name, param in table.items():
        node.declare_parameter(name, param.default, descriptor(param))
    return {name: node.get_parameter(name).value for name in table}


def pose_msg(rotation: np.ndarray, position: np.ndarray) -> Pose:
    """geometry_msgs/Pose from a rotation matrix and a position."""
    fields = PoseFields.from_matrix(rotation, position)
    p = Pose()
    p.position.x, p.position.y, p.position.z = fields.position
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = fields.orientation
    return p


def updated_values(table: Mapping[str, Param], current: Mapping[str, Any],
                   params: list) -> dict[str, Any] | None:
    """Return ``current`` with the changes ``params`` make to names of ``table``.

    None when no parameter is ``table``'s (e.g. ``use_sim_time``): a set-parameters callback
    then accepts the change, which is someone else's.
    """
    ours = [p for p in params if p.name in table]
    if not ours:
        return None
    values = dict(current)
    values.update((p.name, p.value) for p in ours)
    return values


#: Where Fast DDS (2.x, 3) looks for a profile file; either set means the user chose one.
PROFILE_VARIABLES = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')
#: The shipped profiles. The node's (and the camera driver's): a 64 MB shared-memory segment,
#: announcements every 100 ms (its comment says why: frames lost after a restart, a restarted
#: node heard seconds late). The bridge's: UDP only (a bridge restarted after a SIGKILL heard
#: the node's poses up to 2.2 s late over shared memory, 0.3 s at most over UDP).
PROFILE_NAME = 'fastdds_large_images.xml'
BRIDGE_PROFILE_NAME = 'fastdds_small_messages.xml'


def _profile_dirs() -> list[Path]:
    """Where the package's config files may be: the installed share, the source tree."""
    dirs = []
    try:
        from ament_index_python.packages import get_package_share_directory
        dirs.append(Path(get_package_share_directory('helipad_pose')) / 'config')
    except Exception:  # noqa: BLE001 - not in an ament index (a pip install): look further
        pass
    return dirs + [Path(sys.prefix) / 'share' / 'helipad_pose' / 'config',
                   Path(__file__).resolve().parents[2] / 'config']


def shipped_dds_profile(name: str = PROFILE_NAME) -> Path | None:
    """Return one of the package's Fast DDS profile files (installed share, or the source tree)."""
    return next((d / name for d in _profile_dirs() if (d / name).is_file()), None)


def use_shipped_dds_profile(env: MutableMapping[str, str] = os.environ,
                            name: str = PROFILE_NAME) -> str | None:
    """Point Fast DDS at the shipped profile ``name`` unless the user chose one, or another RMW.

    A profile variable present in the environment is the user's choice, whatever its value,
    unless it names one of the shipped profiles: then this process's own is set in its place
    (a shell that exported the node's for the camera driver starts the bridge with its own).
    Must run before the process's first participant (Fast DDS reads the variable once).
    Returns the file set, or None when nothing was changed.
    """
    if env.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') != 'rmw_fastrtps_cpp':
        return None
    names = (PROFILE_NAME, BRIDGE_PROFILE_NAME)
    shipped = {(d / n).resolve() for d in _profile_dirs() for n in names}
    chosen = [env[v] for v in PROFILE_VARIABLES if v in env]
    if any(Path(c).resolve() not in shipped for c in chosen):
        return None
    path = shipped_dds_profile(name)
    if path is None:
        return None
    for v in PROFILE_VARIABLES:
        if v in env or v == PROFILE_VARIABLES[0]:
            env[v] = str(path)
    return str(path)


def spin_node(factory: Callable[[], Node], name: str, args: list[str] | None = None,
              profile_name: str = PROFILE_NAME) -> None:
    """Create a node and spin it until shutdown (the Jazzy ``main`` pattern).

    With Fast DDS and no profile of the user's, the shipped one ``profile_name`` is loaded
    first (:func:`use_shipped_dds_profile`).

    A node that refuses its parameters while it is built is one FATAL log line and exit
    status 2, never a traceback: the package's own refusals (``HelipadError``, ``ValueError``)
    and rclpy's (``ParameterException``: a value outside its descriptor's range, or of the
    wrong type, e.g. ``-p baud:=fast``).
    """
    profile = use_shipped_dds_profile(name=profile_name)
    rclpy.init(args=args)
    node = None
    try:
        try:
            node = factory()
        except (HelipadError, ValueError, ParameterException) as err:
            rclpy.logging.get_logger(name).fatal(f'cannot start: {err}')
            raise SystemExit(2) from err
        if profile is not None:
            node.get_logger().info(f'Fast DDS profile {profile} (the shipped one; set '
                                   'FASTRTPS_DEFAULT_PROFILES_FILE to use another)')
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
