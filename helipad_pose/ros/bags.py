# Copyright 2026 helipad_pose developers
# SPDX-License-Identifier: Apache-2.0
"""Reading and writing rosbag2 recordings with rosbags: the one place that knows its API.

Used by the offline replay, the realtime player (:mod:`helipad_pose.ros.player`), the bundled
recordings and the tests. Reads MCAP and sqlite3 bags of rosbag2 versions 8 and 9, and a bare
``.mcap`` file; writes MCAP or sqlite3. Every failure of a bag (missing, damaged, truncated,
a connection that cannot be copied) is a :class:`BagError` with a one-line message.
"""

from __future__ import annotations

import contextlib
import functools
from pathlib import Path
from typing import Any, Iterator

import numpy as np

from .stamps import ns_to_stamp
from ..core.errors import HelipadError
from ..core.frames import PoseFields


class BagError(HelipadError):
    """A bag cannot be read or written (missing, damaged, truncated, unsupported)."""


@functools.cache
def typestore() -> Any:
    """Return the ROS 2 Jazzy message types (rosbags dataclasses), built once."""
    from rosbags.typesys import get_typestore, Stores
    return get_typestore(Stores.ROS2_JAZZY)


def _one_line(err: Exception) -> str:
    text = str(err).strip().splitlines()
    return text[0] if text else type(err).__name__


@contextlib.contextmanager
def open_reader(path: str | Path) -> Iterator[Any]:
    """Open a bag folder or a bare ``.mcap`` file as a ``rosbags.highlevel.AnyReader``.

    Raises:
        BagError: the path does not exist or is not a readable bag.
    """
    from rosbags.highlevel import AnyReader

    path = Path(path)
    if not path.exists():
        raise BagError(f'bag not found: {path}')
    reader = AnyReader([path], default_typestore=typestore())
    try:
        reader.open()
    except Exception as err:  # rosbags raises several unrelated types for damaged bags
        raise BagError(f'cannot open bag {path}: {_one_line(err)}') from None
    _share_jazzy_types(reader)
    try:
        yield reader
    finally:
        reader.close()


def _share_jazzy_types(reader: Any) -> None:
    """Deserialise with the shared Jazzy typestore when the bag's types are exactly its own.

    AnyReader builds a new typestore from the definitions a bag carries, and rosbags then
    generates and compiles every type's deserialiser anew for it: tens of milliseconds a bag
    (a fifth of a second of replay at 200 frames/s), spent again on every bag opened. When
    each type the bag defines has the Jazzy type's fields, the shared store, whose code is
    generated once a process, reads the messages the same. A bag with any other definition
    keeps its own store.
    """
    shared = typestore()
    own = reader.typestore.fielddefs
    if own and all(shared.fielddefs.get(name) == fields for name, fields in own.items()):
        reader.typestore = shared


def messages(reader: Any, connections: list | None = None) -> Iterator[tuple[Any, int, bytes]]:
    """Yield (connection, receive time ns, raw CDR) in time order; damage is a BagError."""
    it = reader.messages(connections=connections) if connections else reader.messages()
    count = 0
    while True:
        try:
            item = next(it)
        except StopIteration:
            return
        except Exception as err:  # a storage file cut short or corrupt in the middle
            raise BagError(f'bag damaged after {count} messages: {_one_line(err)}') from None
        count += 1
        yield item


class BagWriter:
    """A rosbag2 being written: connections copied from a reader or made for known types.

    Args:
        path: the bag folder to create (it must not exist).
        storage: ``mcap`` or ``sqlite3``. version: rosbag2 format version (8 or 9).
        compress: zstd-compress each message.
    """

    def __init__(self, path: str | Path, storage: str = 'mcap', version: int = 9,
                 compress: bool = False) -> None:
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

        plugin = {'mcap': StoragePlugin.MCAP, 'sqlite3': StoragePlugin.SQLITE3}.get(storage)
        if plugin is None:
            raise BagError(f'unknown bag storage {storage!r} (mcap or sqlite3)')
        self.path = Path(path)
        self._writer = Writer(self.path, version=version, storage_plugin=plugin)
        if compress:
            self._writer.set_compression(CompressionMode.MESSAGE, CompressionFormat.ZSTD)
        try:
            self._writer.open()
        except Exception as err:
            raise BagError(f'cannot write bag {self.path}: {_one_line(err)}') from None

    def __enter__(self) -> 'BagWriter':
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def add(self, topic: str, msgtype: str) -> Any:
        """Add a connection for a type of the Jazzy typestore."""
        return self._writer.add_connection(topic, msgtype, typestore=typestore())

    def add_like(self, conn: Any, reader: Any) -> Any:
        """Add a connection copying ``conn`` of ``reader``'s bag.

        The message definition and type hash are copied when the bag has both; a version-8 bag
        or a bare MCAP file may lack the RIHS01 hash, and then both are computed from the
        reader's types (which include the bag's own definitions).
        """
        digest = getattr(conn, 'digest', '') or ''
        msgdef = conn.msgdef.data if conn.msgdef is not None else ''
        try:
            if msgdef and digest.startswith('RIHS01'):
                return self._writer.add_connection(conn.topic, conn.msgtype, msgdef=msgdef,
                                                   rihs01=digest)
            return self._writer.add_connection(conn.topic, conn.msgtype,
                                               typestore=reader.typestore)
        except Exception as err:
            raise BagError(f'cannot copy topic {conn.topic} ({conn.msgtype}) into '
                           f'{self.path}: {_one_line(err)}') from None

    def write_raw(self, conn: Any, timestamp: int, raw: bytes) -> None:
        """Write already serialised CDR data."""
        self._writer.write(conn, timestamp, raw)

    def write(self, conn: Any, timestamp: int, msg: Any) -> None:
        """Serialise a rosbags message of ``conn``'s type and write it."""
        self._writer.write(conn, timestamp, typestore().serialize_cdr(msg, conn.msgtype))

    def close(self) -> None:
        self._writer.close()


# Messages as rosbags dataclasses -------------------------------------------------------------

def _types() -> dict:
    return typestore().types


def header(stamp: int, frame_id: str) -> Any:
    """std_msgs/Header with ``stamp`` in integer nanoseconds."""
    T = _types()
    sec, nsec = ns_to_stamp(stamp)
    return T['std_msgs/msg/Header'](stamp=T['builtin_interfaces/msg/Time'](sec=sec, nanosec=nsec),
                                    frame_id=frame_id)


def pose(fields: PoseFields) -> Any:
    """geometry_msgs/Pose from the fields the node's messages are filled from too."""
    T = _types()
    (x, y, z), (qx, qy, qz, qw) = fields.position, fields.orientation
    return T['geometry_msgs/msg/Pose'](
        position=T['geometry_msgs/msg/Point'](x=x, y=y, z=z),
        orientation=T['geometry_msgs/msg/Quaternion'](x=qx, y=qy, z=qz, w=qw))


def pose_stamped(hdr: Any, fields: PoseFields) -> Any:
    """geometry_msgs/PoseStamped."""
    return _types()['geometry_msgs/msg/PoseStamped'](header=hdr, pose=pose(fields))


def pose_with_covariance_stamped(hdr: Any, fields: PoseFields,
                                 covariance: np.ndarray) -> Any:
    """geometry_msgs/PoseWithCovarianceStamped; ``covariance`` (6, 6), [x y z rx ry rz]."""
    T = _types()
    return T['geometry_msgs/msg/PoseWithCovarianceStamped'](
        header=hdr, pose=T['geometry_msgs/msg/PoseWithCovariance'](
            pose=pose(fields), covariance=np.asarray(covariance, np.float64).ravel()))


def _twist(linear: np.ndarray, angular: np.ndarray) -> Any:
    T = _types()
    v = [T['geometry_msgs/msg/Vector3'](x=float(a), y=float(b), z=float(c))
         for a, b, c in (linear, angular)]
    return T['geometry_msgs/msg/Twist'](linear=v[0], angular=v[1])


def twist_stamped(hdr: Any, linear: np.ndarray, angular: np.ndarray) -> Any:
    """geometry_msgs/TwistStamped from (3,) linear (m/s) and angular (rad/s) velocities."""
    return _types()['geometry_msgs/msg/TwistStamped'](header=hdr, twist=_twist(linear, angular))


def twist_with_covariance_stamped(hdr: Any, linear: np.ndarray, angular: np.ndarray,
                                  covariance: np.ndarray) -> Any:
    """geometry_msgs/TwistWithCovarianceStamped; ``covariance`` (6, 6), [vx vy vz wx wy wz]."""
    T = _types()
    return T['geometry_msgs/msg/TwistWithCovarianceStamped'](
        header=hdr, twist=T['geometry_msgs/msg/TwistWithCovariance'](
            twist=_twist(linear, angular),
            covariance=np.asarray(covariance, np.float64).ravel()))
