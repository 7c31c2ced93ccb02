"""Run logs that robotics tools open: ROS 2 messages (CDR) in MCAP, inside a rosbag2 directory.

:class:`McapLogWriter` writes ``<dir>/<dir name>_0.mcap`` with the ``ros2`` profile, one channel
per topic, each message type's full definition (the concatenated ``.msg`` text with its
dependencies) as the schema, and, on close, the ``metadata.yaml`` that makes the directory a
rosbag2 bag (``ros2 bag info``, ``rosbags``' ``AnyReader``). The ``.mcap`` file alone also opens in
Foxglove, the ``mcap`` CLI and ``rosbags``.

Topics and types::

    /joint_states  sensor_msgs/msg/JointState
    /imu           sensor_msgs/msg/Imu
    /odom          nav_msgs/msg/Odometry        (the base estimate, with covariance)
    /ft            geometry_msgs/msg/WrenchStamped
    /tf            tf2_msgs/msg/TFMessage

Times ``t`` are in seconds on the run's clock; ``time_offset`` (s) is added to form the ROS
stamps and log times (pass ``time.time()`` at the start of a run for wall-clock stamps).
Quaternions are (x, y, z, w), as in ROS. The writer is a context manager: a run that fails with
an exception still leaves a finished, readable log. Chunks are small (64 KiB) so that a process
killed outright loses little; ``mcap recover`` salvages such a file.

A run logs some 60k messages, so each one must be cheap: messages of one shape (type, frame
names, lengths) are queued and encoded a batch at a time as numpy records of their whole MCAP
Message record (``_Layout``; the tests check the CDR bytes against ``mcap_ros2``'s generic
encoder, which costs 30-150 us a message), and a lean writer (``_McapFile``) puts the batches in
the chunks (the ``mcap`` package's Writer costs about 4 us a message). What remains is 2-15 us a
message, most of it the checks on the values. Batches interleave in the file, not in time: the
readers (``mcap``, ``rosbags``, rosbag2) order messages by their log time through the indexes.
Until ``close`` (a context manager's exit) up to one batch per shape is held in memory.
"""

from __future__ import annotations

import math
import os
import struct
import zlib
from pathlib import Path

import numpy as np
import yaml
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    MessageIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.well_known import MessageEncoding, SchemaEncoding

__all__ = ["MSGDEFS", "TOPICS", "McapLogWriter"]

_SEP = "=" * 80

# The .msg text of every type we write, and of the types they use (ROS 2 Humble and later).
_TIME = "int32 sec\nuint32 nanosec\n"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
_VECTOR3 = "float64 x\nfloat64 y\nfloat64 z\n"
_POINT = "float64 x\nfloat64 y\nfloat64 z\n"
_QUATERNION = "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n"
_POSE = "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n"
_POSE_COV = "geometry_msgs/Pose pose\nfloat64[36] covariance\n"
_TWIST = "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"
_TWIST_COV = "geometry_msgs/Twist twist\nfloat64[36] covariance\n"
_WRENCH = "geometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque\n"
_TRANSFORM = "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n"
_TRANSFORM_STAMPED = "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n"

_DEPENDENCIES = {
    "builtin_interfaces/Time": _TIME,
    "std_msgs/Header": _HEADER,
    "geometry_msgs/Vector3": _VECTOR3,
    "geometry_msgs/Point": _POINT,
    "geometry_msgs/Quaternion": _QUATERNION,
    "geometry_msgs/Pose": _POSE,
    "geometry_msgs/PoseWithCovariance": _POSE_COV,
    "geometry_msgs/Twist": _TWIST,
    "geometry_msgs/TwistWithCovariance": _TWIST_COV,
    "geometry_msgs/Wrench": _WRENCH,
    "geometry_msgs/Transform": _TRANSFORM,
    "geometry_msgs/TransformStamped": _TRANSFORM_STAMPED,
}

_MAIN = {
    "sensor_msgs/msg/JointState": (
        "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\nfloat64[] effort\n",
        ["std_msgs/Header", "builtin_interfaces/Time"],
    ),
    "sensor_msgs/msg/Imu": (
        "std_msgs/Header header\n"
        "geometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\n"
        "geometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\n"
        "geometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n",
        ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Quaternion", "geometry_msgs/Vector3"],
    ),
    "nav_msgs/msg/Odometry": (
        "std_msgs/Header header\nstring child_frame_id\n"
        "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
        [
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/PoseWithCovariance",
            "geometry_msgs/Pose",
            "geometry_msgs/Point",
            "geometry_msgs/Quaternion",
            "geometry_msgs/TwistWithCovariance",
            "geometry_msgs/Twist",
            "geometry_msgs/Vector3",
        ],
    ),
    "geometry_msgs/msg/WrenchStamped": (
        "std_msgs/Header header\ngeometry_msgs/Wrench wrench\n",
        ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Wrench", "geometry_msgs/Vector3"],
    ),
    "tf2_msgs/msg/TFMessage": (
        "geometry_msgs/TransformStamped[] transforms\n",
        [
            "geometry_msgs/TransformStamped",
            "std_msgs/Header",
            "builtin_interfaces/Time",
            "geometry_msgs/Transform",
            "geometry_msgs/Vector3",
            "geometry_msgs/Quaternion",
        ],
    ),
}


def _concatenated(main: str, deps: list[str]) -> str:
    parts = [main]
    for name in deps:
        parts.append(f"{_SEP}\nMSG: {name}\n{_DEPENDENCIES[name]}")
    return "\n".join(parts)


# Full schema text per type, in the format mcap_ros2 and rosbag2 use.
MSGDEFS = {datatype: _concatenated(main, deps) for datatype, (main, deps) in _MAIN.items()}

TOPICS = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/imu": "sensor_msgs/msg/Imu",
    "/odom": "nav_msgs/msg/Odometry",
    "/ft": "geometry_msgs/msg/WrenchStamped",
    "/tf": "tf2_msgs/msg/TFMessage",
}
_TOPIC_OF = {datatype.rsplit("/", 1)[1]: topic for topic, datatype in TOPICS.items()}  # "JointState" -> topic

_PLANAR = (0, 1, 5)  # x, y, yaw rows/columns of a ROS 6x6 (x, y, z, rx, ry, rz) covariance
_PLANAR_FLAT = tuple(6 * i + j for i in _PLANAR for j in _PLANAR)  # where a 3x3's values go in the 36
_MAX_STAMP_NS = 2**31 * 1_000_000_000  # builtin_interfaces/Time counts seconds in an int32
_ENCAPSULATION = b"\x00\x01\x00\x00"  # plain CDR, little-endian, no options (what ROS 2 writes)
_U32 = struct.Struct("<I")
_MAGIC = b"\x89MCAP0\r\n"
_BATCH = 256  # messages of one shape encoded together (about a second of the 250 Hz topics)
_IDENTITY = (0.0, 0.0, 0.0, 1.0)
_NO_ORIENTATION = (-1.0,) + (0.0,) * 8  # Imu.orientation_covariance[0] = -1: no orientation (ROS rule)
_UNKNOWN_3 = (0.0,) * 9  # all zeros: covariance unknown (ROS rule)
_UNKNOWN_6 = (0.0,) * 36


class _Layout:
    """One message shape, strings and sequence lengths fixed: a numpy record of its whole MCAP message.

    The record holds the Message record's header, the CDR encapsulation and the fields, built once
    from the fields in order, ``("stamp",)``, ``("string", text)``, ``("u32", value)`` or
    ``("doubles", count)`` (alignment counts from the end of the encapsulation, as CDR does).
    Messages of the shape are queued as (log time, sequence, float64 values) and encoded a batch at
    a time; every stamp of a message is its log time.
    """

    def __init__(self, channel: int, fields):
        self.channel = channel
        items = [("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                 ("log_time", "<u8"), ("publish_time", "<u8")]
        self.consts: dict[str, bytes] = {}
        self.stamps: list[tuple[str, str]] = []  # (seconds, nanoseconds) field names
        self.runs: list[tuple[str, int, int]] = []  # (field name, first value, count)
        chunk = bytearray(_ENCAPSULATION)  # constant bytes since the last varying field
        offset = 0  # bytes of the message after the encapsulation so far: CDR aligns on it
        values = 0

        def pad(size: int) -> None:
            nonlocal offset
            n = -offset % size
            chunk.extend(bytes(n))
            offset += n

        def constant(data: bytes) -> None:
            nonlocal offset
            chunk.extend(data)
            offset += len(data)

        def end_constant() -> None:
            if chunk:
                name = f"c{len(self.consts)}"
                items.append((name, f"S{len(chunk)}"))
                self.consts[name] = bytes(chunk)
                chunk.clear()

        for field in fields:
            kind = field[0]
            if kind == "stamp":
                pad(4)
                end_constant()
                names = f"sec{len(self.stamps)}", f"nanosec{len(self.stamps)}"
                items += [(names[0], "<i4"), (names[1], "<u4")]
                self.stamps.append(names)
                offset += 8
            elif kind == "doubles":
                if field[1]:  # an empty run has no element to align
                    pad(8)
                    end_constant()
                    name = f"v{len(self.runs)}"
                    items.append((name, "<f8", (field[1],)))
                    self.runs.append((name, values, field[1]))
                    values += field[1]
                    offset += 8 * field[1]
            elif kind == "u32":
                pad(4)
                constant(_U32.pack(field[1]))
            elif kind == "string":
                data = field[1].encode()
                pad(4)
                constant(_U32.pack(len(data) + 1) + data + b"\0")
            else:
                raise ValueError(f"unknown CDR field kind {kind!r}")
        end_constant()
        self.dtype = np.dtype(items)
        self.values = values
        self._times: list[int] = []
        self._sequences: list[int] = []
        self._values: list[tuple[float, ...]] = []

    def queue(self, log_time: int, sequence: int, values: list[float]) -> bool:
        """Queue one message; True when a batch is full."""
        self._times.append(log_time)
        self._sequences.append(sequence)
        self._values.append(tuple(values))  # floats in a tuple drop out of the garbage collector's view
        return len(self._times) >= _BATCH

    def encode(self) -> tuple[list[int], bytes]:
        """The queued messages' log times and their Message records, back to back; the queue empties."""
        times, n = self._times, len(self._times)
        records = np.zeros(n, self.dtype)
        records["opcode"] = Opcode.MESSAGE
        records["length"] = self.dtype.itemsize - 9  # all after the opcode and the length itself
        records["channel"] = self.channel
        records["sequence"] = self._sequences
        stamps = np.array(times, dtype=np.uint64)
        records["log_time"] = records["publish_time"] = stamps
        for name, data in self.consts.items():
            records[name] = data
        seconds, nanoseconds = np.divmod(stamps, 1_000_000_000)
        for sec, nanosec in self.stamps:
            records[sec], records[nanosec] = seconds, nanoseconds
        if self.runs:
            values = np.array(self._values, dtype=np.float64).reshape(n, self.values)
            for name, first, count in self.runs:
                records[name] = values[:, first : first + count]
        self._times, self._sequences, self._values = [], [], []
        return times, records.tobytes()

    def __len__(self) -> int:
        return len(self._times)


class _McapFile:
    """A chunked MCAP file (ZSTD, message indexes, summary) with a cheap path per message.

    The ``mcap`` package's Writer builds a record object and writes it field by field for every
    message (about 4 us each, most of a run log's cost); here messages come in encoded batches
    (:class:`_Layout`). Every other record is the ``mcap`` package's own, and the layout (schemas
    and channels inside the chunks, a message index per channel after each chunk, the summary with
    schemas, channels, statistics and chunk indexes, summary offsets, the footer's CRC) is what its
    Writer writes.
    """

    def __init__(self, stream, *, profile: str, library: str, chunk_size: int):
        self._stream = stream
        self._chunk_size = chunk_size
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes: list[ChunkIndex] = []
        self._counts: dict[int, int] = {}  # messages per channel id
        self._start = self._end = None  # log time range of the whole file
        self._new_chunk()
        stream.write(_MAGIC)
        stream.write(_records(Header(profile=profile, library=library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema = Schema(id=len(self._schemas) + 1, data=data, encoding=encoding, name=name)
        self._schemas.append(schema)
        self._chunk += _records(schema)
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int) -> int:
        channel = Channel(
            id=len(self._channels) + 1, topic=topic, message_encoding=message_encoding, metadata={}, schema_id=schema_id
        )
        self._channels.append(channel)
        self._counts[channel.id] = 0
        self._chunk += _records(channel)
        return channel.id

    def add_records(self, channel: int, log_times: list[int], records: bytes) -> None:
        """Message records of one channel, back to back and of one size, with their log times."""
        chunk = self._chunk
        size = len(records) // len(log_times)
        index = self._index.get(channel)
        if index is None:
            index = self._index[channel] = []
        index.extend(zip(log_times, range(len(chunk), len(chunk) + len(records), size)))
        chunk += records
        self._counts[channel] += len(log_times)
        first, last = min(log_times), max(log_times)
        self._chunk_start = first if self._chunk_start is None else min(self._chunk_start, first)
        self._chunk_end = last if self._chunk_end is None else max(self._chunk_end, last)
        if len(chunk) >= self._chunk_size:
            self._finish_chunk()

    def finish(self) -> None:
        """Write the last chunk, the summary and the footer (the stream stays open)."""
        self._finish_chunk()
        stream = self._stream
        stream.write(_records(DataEnd(data_section_crc=0)))
        summary_start = stream.tell()
        builder, offsets = RecordBuilder(), []
        statistics = Statistics(
            attachment_count=0, channel_count=len(self._channels), channel_message_counts=dict(self._counts),
            chunk_count=len(self._chunk_indexes), message_count=sum(self._counts.values()),
            message_end_time=self._end or 0, message_start_time=self._start or 0, metadata_count=0,
            schema_count=len(self._schemas),
        )
        for opcode, group in (
            (Opcode.SCHEMA, self._schemas), (Opcode.CHANNEL, self._channels), (Opcode.STATISTICS, [statistics]),
            (Opcode.CHUNK_INDEX, self._chunk_indexes),
        ):
            start = builder.count
            for record in group:
                record.write(builder)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=builder.count - start))
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start),
                         zlib.crc32(summary))
        stream.write(summary)
        stream.write(_records(Footer(summary_start=summary_start, summary_offset_start=summary_offset_start,
                                     summary_crc=crc)))
        stream.write(_MAGIC)

    def _new_chunk(self) -> None:
        self._chunk = bytearray()
        self._index: dict[int, list[tuple[int, int]]] = {}  # channel -> (log time, offset in the chunk)
        self._chunk_start = self._chunk_end = None

    def _finish_chunk(self) -> None:
        if self._chunk_start is None:
            return  # no message yet: schemas and channels wait for the next chunk (the summary has them too)
        data = bytes(self._chunk)
        compressed = zstandard.compress(data)
        start, end = self._chunk_start, self._chunk_end
        stream = self._stream
        chunk_offset = stream.tell()
        chunk = _records(Chunk(compression="zstd", data=compressed, message_end_time=end, message_start_time=start,
                               uncompressed_crc=zlib.crc32(data), uncompressed_size=len(data)))
        stream.write(chunk)
        builder, index_offsets = RecordBuilder(), {}
        for channel, records in self._index.items():
            index_offsets[channel] = chunk_offset + len(chunk) + builder.count
            MessageIndex(channel_id=channel, records=records).write(builder)
        indexes = builder.end()
        stream.write(indexes)
        self._chunk_indexes.append(ChunkIndex(
            chunk_length=len(chunk), chunk_start_offset=chunk_offset, compression="zstd",
            compressed_size=len(compressed), message_end_time=end, message_index_length=len(indexes),
            message_index_offsets=index_offsets, message_start_time=start, uncompressed_size=len(data),
        ))
        self._start = start if self._start is None else min(self._start, start)
        self._end = end if self._end is None else max(self._end, end)
        self._new_chunk()


def _records(*records) -> bytes:
    builder = RecordBuilder()
    for record in records:
        record.write(builder)
    return builder.end()


class McapLogWriter:
    """Writes a run's robot and estimator data as a ROS 2 bag (MCAP storage)."""

    def __init__(self, path, *, time_offset: float = 0.0):
        self.path = Path(path)
        if not math.isfinite(time_offset):
            raise ValueError(f"time_offset = {time_offset!r} must be finite seconds")
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise FileExistsError(f"log directory {self.path} exists and is not empty; a bag needs a fresh one")
        self.path.mkdir(parents=True, exist_ok=True)
        self.mcap_path = self.path / f"{self.path.name}_0.mcap"
        self.time_offset = time_offset
        self.counts = {topic: 0 for topic in TOPICS}
        self._first_ns: int | None = None
        self._last_ns = 0
        self._file = open(self.mcap_path, "wb")  # noqa: SIM115 (closed in close())
        self._writer = _McapFile(self._file, profile="ros2", library="mobitasc", chunk_size=64 * 1024)
        self._schemas = {
            datatype: self._writer.register_schema(datatype, SchemaEncoding.ROS2, text.encode())
            for datatype, text in MSGDEFS.items()
        }
        self._channels: dict[str, int] = {}  # by topic
        self._layouts: dict[tuple, _Layout] = {}  # by topic and message shape (frame names, lengths)
        self._closed = False

    # -- messages ----------------------------------------------------------------------------

    def write_joint_state(self, t: float, names, q, qdot=None, effort=None, frame_id: str = "") -> None:
        ns = self._stamp_ns(t)
        if type(names) is not tuple:  # a tuple of names (ARM_JOINTS) is used as it is: no copy per message
            names = tuple(str(n) for n in names)
        n = len(names)
        q = _vec(q, n, "JointState.position")
        qdot = [] if qdot is None else _vec(qdot, n, "JointState.velocity")
        effort = [] if effort is None else _vec(effort, n, "JointState.effort")
        key = ("JointState", frame_id, names, len(qdot), len(effort))
        layout = self._layouts.get(key) or self._new_layout(
            key,
            [("stamp",), ("string", frame_id), ("u32", n), *(("string", name) for name in names)]
            + [field for run in (q, qdot, effort) for field in (("u32", len(run)), ("doubles", len(run)))],
        )
        self._queue("/joint_states", layout, ns, q + qdot + effort)

    def write_imu(
        self,
        t: float,
        angular_velocity,
        linear_acceleration,
        orientation=None,
        *,
        angular_velocity_covariance=None,
        linear_acceleration_covariance=None,
        orientation_covariance=None,
        frame_id: str = "base_link",
    ) -> None:
        """IMU reading; without an orientation, ``orientation_covariance[0] = -1`` marks it absent (ROS rule)."""
        ns = self._stamp_ns(t)
        if orientation is None:
            quat, orient_cov = _IDENTITY, _NO_ORIENTATION
        else:
            quat = _quat(orientation, "Imu.orientation")
            orient_cov = _cov(orientation_covariance, 3, "Imu.orientation_covariance")
        values = [
            *quat,
            *orient_cov,
            *_vec(angular_velocity, 3, "Imu.angular_velocity"),
            *_cov(angular_velocity_covariance, 3, "Imu.angular_velocity_covariance"),
            *_vec(linear_acceleration, 3, "Imu.linear_acceleration"),
            *_cov(linear_acceleration_covariance, 3, "Imu.linear_acceleration_covariance"),
        ]
        key = ("Imu", frame_id)
        layout = self._layouts.get(key) or self._new_layout(key, [("stamp",), ("string", frame_id), ("doubles", 37)])
        self._queue("/imu", layout, ns, values)

    def write_odometry(
        self,
        t: float,
        position,
        orientation,
        linear_velocity,
        angular_velocity,
        pose_covariance=None,
        twist_covariance=None,
        *,
        frame_id: str = "world",
        child_frame_id: str = "base_link",
    ) -> None:
        """Pose in ``frame_id`` and body twist in ``child_frame_id``; covariances 6x6 (x, y, z, rx, ry, rz)."""
        self._odometry(
            self._stamp_ns(t),
            frame_id,
            child_frame_id,
            [
                *_vec(position, 3, "Odometry.pose.position"),
                *_quat(orientation, "Odometry.pose.orientation"),
                *_cov(pose_covariance, 6, "Odometry.pose.covariance"),
                *_vec(linear_velocity, 3, "Odometry.twist.linear"),
                *_vec(angular_velocity, 3, "Odometry.twist.angular"),
                *_cov(twist_covariance, 6, "Odometry.twist.covariance"),
            ],
        )

    def write_planar_odometry(
        self, t: float, pose, pose_covariance, twist=None, twist_covariance=None, *, frame_id: str = "world",
        child_frame_id: str = "base_link",
    ) -> None:
        """A base estimate (x, y, psi) with its 3x3 covariance, and optionally the body twist (vx, vy, wz)."""
        ns = self._stamp_ns(t)
        x, y, psi = _vec(pose, 3, "planar pose (x, y, psi)")
        vx, vy, wz = (0.0, 0.0, 0.0) if twist is None else _vec(twist, 3, "planar twist (vx, vy, wz)")
        pose_cov = _planar_cov(pose_covariance, "planar pose covariance")
        twist_cov = _UNKNOWN_6 if twist_covariance is None else _planar_cov(twist_covariance, "planar twist covariance")
        self._odometry(
            ns,
            frame_id,
            child_frame_id,
            [x, y, 0.0, 0.0, 0.0, math.sin(psi / 2), math.cos(psi / 2), *pose_cov,
             vx, vy, 0.0, 0.0, 0.0, wz, *twist_cov],
        )

    def write_wrench(self, t: float, wrench, frame_id: str = "ft_sensor") -> None:
        """F/T reading (fx, fy, fz, tx, ty, tz) in N and N m."""
        ns = self._stamp_ns(t)
        w = _vec(wrench, 6, "WrenchStamped.wrench")
        key = ("WrenchStamped", frame_id)
        layout = self._layouts.get(key) or self._new_layout(key, [("stamp",), ("string", frame_id), ("doubles", 6)])
        self._queue("/ft", layout, ns, w)

    def write_tf(self, t: float, transforms) -> None:
        """Transforms as (parent frame, child frame, translation (3,) m, rotation (x, y, z, w))."""
        ns = self._stamp_ns(t)
        frames, values = [], []
        for i, (parent, child, translation, rotation) in enumerate(transforms):
            frames.append((str(parent), str(child)))
            values += _vec(translation, 3, f"TFMessage.transforms[{i}].translation")
            values += _quat(rotation, f"TFMessage.transforms[{i}].rotation")
        key = ("TFMessage", *frames)
        layout = self._layouts.get(key) or self._new_layout(
            key,
            [("u32", len(frames))]
            + [
                field
                for parent, child in frames
                for field in (("stamp",), ("string", parent), ("string", child), ("doubles", 7))
            ],
        )
        self._queue("/tf", layout, ns, values)

    def _odometry(self, ns: int, frame_id: str, child_frame_id: str, values: list) -> None:
        """Odometry from its 85 values: position, orientation, pose covariance, linear, angular, twist covariance."""
        key = ("Odometry", frame_id, child_frame_id)
        layout = self._layouts.get(key) or self._new_layout(
            key, [("stamp",), ("string", frame_id), ("string", child_frame_id), ("doubles", 85)]
        )
        self._queue("/odom", layout, ns, values)

    def _new_layout(self, key: tuple, fields) -> _Layout:
        """The layout of a new message shape (key: type, then what fixes the shape), on its topic's channel."""
        topic = _TOPIC_OF[key[0]]
        channel = self._channels.get(topic)
        if channel is None:  # registered on a topic's first message, as rosbag2 does
            channel = self._channels[topic] = self._writer.register_channel(
                topic, MessageEncoding.CDR, self._schemas[TOPICS[topic]]
            )
        layout = self._layouts[key] = _Layout(channel, fields)
        return layout

    # -- lifetime ----------------------------------------------------------------------------

    def close(self) -> None:
        """Finish the MCAP file and write the rosbag2 ``metadata.yaml``."""
        if self._closed:
            return
        self._closed = True
        for layout in self._layouts.values():
            if len(layout):
                self._writer.add_records(layout.channel, *layout.encode())
        self._writer.finish()
        self._file.flush()
        os.fsync(self._file.fileno())
        self._file.close()
        self._write_metadata()

    def __enter__(self) -> McapLogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- internals ---------------------------------------------------------------------------

    def _stamp_ns(self, t: float) -> int:
        if not (isinstance(t, (int, float, np.floating)) and math.isfinite(t)):
            raise ValueError(f"time t = {t!r} must be finite seconds")
        ns = round((t + self.time_offset) * 1e9)
        if not 0 <= ns < _MAX_STAMP_NS:
            raise ValueError(
                f"time t = {t} s (+ time_offset {self.time_offset} s) must be >= 0 for a ROS stamp (and below 2**31 s)"
            )
        return ns

    def _queue(self, topic: str, layout: _Layout, ns: int, values: list[float]) -> None:
        if self._closed:
            raise RuntimeError(f"log {self.path} is closed")
        if layout.queue(ns, self.counts[topic], values):
            self._writer.add_records(layout.channel, *layout.encode())
        self.counts[topic] += 1
        self._first_ns = ns if self._first_ns is None else min(self._first_ns, ns)
        self._last_ns = max(self._last_ns, ns)

    def _write_metadata(self) -> None:
        total = sum(self.counts.values())
        start = self._first_ns or 0
        duration = self._last_ns - start if total else 0
        topics = [
            {
                "topic_metadata": {
                    "name": topic,
                    "type": TOPICS[topic],
                    "serialization_format": "cdr",
                    "offered_qos_profiles": "",
                },
                "message_count": count,
            }
            for topic, count in self.counts.items()
            if count
        ]
        info = {
            "version": 5,  # the rosbag2 format of ROS 2 Humble; later distributions read it too
            "storage_identifier": "mcap",
            "relative_file_paths": [self.mcap_path.name],
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": total,
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "files": [
                {
                    "path": self.mcap_path.name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": total,
                }
            ],
        }
        text = yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False)
        (self.path / "metadata.yaml").write_text(text)


def _vec(values, n: int, name: str) -> list[float]:
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    values = arr.tolist()
    # A finite sum means every value is finite (inf and nan propagate); only overflow needs a closer look.
    if not math.isfinite(sum(values)) and not all(map(math.isfinite, values)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return values


def _quat(values, name: str) -> list[float]:
    q = _vec(values, 4, f"{name} (x, y, z, w)")
    norm = math.sqrt(sum(c * c for c in q))
    if abs(norm - 1.0) > 1e-6:
        raise ValueError(f"{name} (x, y, z, w) must be a unit quaternion, norm {norm}")
    return q


def _cov(values, n: int, name: str):
    if values is None:
        return _UNKNOWN_3 if n == 3 else _UNKNOWN_6
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != (n, n):
        raise ValueError(f"{name} must have shape ({n}, {n}), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite")
    return arr.ravel().tolist()


def _planar_cov(values, name: str) -> list[float]:
    """A 3x3 covariance over (x, y, psi) as the 36 values of the ROS 6x6 (row-major)."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != (3, 3):
        raise ValueError(f"{name} must have shape (3, 3) over (x, y, psi), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} must be finite")
    full = [0.0] * 36
    for at, value in zip(_PLANAR_FLAT, arr.ravel().tolist()):
        full[at] = value
    return full
