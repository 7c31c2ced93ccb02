"""The estimator's sensors from a ROS 2 bag (a rosbag2 directory or one ``.mcap`` file), with ``rosbags``.

Accepted message types per sensor (``ACCEPTED``) and what is taken from each::

    imu     sensor_msgs/msg/Imu                          linear_acceleration.x, .y; angular_velocity.z
    wheel   nav_msgs/msg/Odometry                        twist.twist.linear.x, .y; twist.twist.angular.z
            geometry_msgs/msg/TwistStamped               twist.linear.x, .y; twist.angular.z
    camera  geometry_msgs/msg/PoseStamped                pose.position.x, .y; yaw of pose.orientation
            geometry_msgs/msg/PoseWithCovarianceStamped  the same of pose.pose

The twists are the base's body frame (ROS: the odometry's ``child_frame_id``), the camera pose the
base's in the world. A reading's capture time is its ``header.stamp``, its arrival the bag's log
time (when the recorder, or the controller, got it), both in seconds. Values are taken as they are:
non-finite and absurd ones are the estimator's to reject and count. Every failure to read is a
:class:`LogFormatError` of one line naming the file, the topic (or the option choosing it) and what
is allowed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import pathlib
from collections.abc import Iterator

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError

from mobitasc.errors import LogFormatError
from mobitasc.interface import Measurement

ACCEPTED = {
    "imu": ("sensor_msgs/msg/Imu",),
    "wheel": ("nav_msgs/msg/Odometry", "geometry_msgs/msg/TwistStamped"),
    "camera": ("geometry_msgs/msg/PoseStamped", "geometry_msgs/msg/PoseWithCovarianceStamped"),
}
SENSOR_ORDER = tuple(ACCEPTED)  # how readings that arrived together are ordered (as the simulator delivers them)


@dataclasses.dataclass(frozen=True)
class BagTopics:
    """The topic of each sensor; ``required``: the sensors whose topic was named and must be there."""

    imu: str = "/imu"
    wheel: str = "/wheel"
    camera: str = "/camera"
    required: tuple[str, ...] = ()


def _seconds(stamp) -> float:
    """A ROS stamp in s; from its integer ns, so that equal and ordered stamps stay so (as log times do)."""
    return (stamp.sec * 1_000_000_000 + stamp.nanosec) / 1e9


def _yaw(q) -> float:
    """The yaw (about z) of a quaternion, ZYX convention."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _values(sensor: str, msgtype: str, message) -> tuple[float, float, float]:
    if sensor == "imu":
        return (message.linear_acceleration.x, message.linear_acceleration.y, message.angular_velocity.z)
    if sensor == "wheel":
        twist = message.twist.twist if msgtype == "nav_msgs/msg/Odometry" else message.twist
        return (twist.linear.x, twist.linear.y, twist.angular.z)
    pose = message.pose.pose if msgtype.endswith("WithCovarianceStamped") else message.pose
    return (pose.position.x, pose.position.y, _yaw(pose.orientation))


@contextlib.contextmanager
def open_bag(path: pathlib.Path) -> Iterator[AnyReader]:
    """The bag at ``path`` opened for reading, or LogFormatError saying why not."""
    try:
        reader = AnyReader([path])
        reader.open()
    except (AnyReaderError, ReaderError, OSError, ValueError, KeyError) as error:
        detail = " ".join(str(error).split()) or type(error).__name__
        raise LogFormatError(f"bag {str(path)!r}: not a readable ROS 2 bag or .mcap file ({detail})") from None
    try:
        yield reader
    finally:
        reader.close()


def iter_bag(path: str | pathlib.Path, topics: BagTopics = BagTopics()) -> Iterator[Measurement]:
    """The IMU, wheel and camera readings of a bag one at a time, in arrival order (ties: capture order,
    then IMU, wheel, camera), the bag read as they are taken."""
    path = pathlib.Path(path)
    with open_bag(path) as reader:
        chosen = _chosen_topics(reader, path, topics)
        connections = [c for c in reader.connections if c.topic in chosen]
        # rosbags yields messages in log-time order, so the readings that arrived together are
        # neighbours: each such group is put in order alone, and only it is held.
        group: list[tuple] = []
        for number, (connection, log_ns, raw) in enumerate(reader.messages(connections)):
            try:
                message = reader.deserialize(raw, connection.msgtype)
            except Exception as error:  # rosbags raises several kinds on corrupt CDR
                raise LogFormatError(
                    f"bag {str(path)!r}: message {number} on {connection.topic} cannot be decoded ({error})"
                ) from None
            sensor = chosen[connection.topic]
            reading = (
                log_ns / 1e9,
                _seconds(message.header.stamp),
                SENSOR_ORDER.index(sensor),
                sensor,
                _values(sensor, connection.msgtype, message),
            )
            if group and reading[0] != group[0][0]:
                yield from _in_order(group)
                group = []
            group.append(reading)
        yield from _in_order(group)


def _chosen_topics(reader: AnyReader, path: pathlib.Path, topics: BagTopics) -> dict[str, str]:
    """The sensor of each topic to read; LogFormatError for a missing required topic or a wrong type."""
    found = {connection.topic: connection.msgtype for connection in reader.connections}
    listing = ", ".join(f"{topic} ({msgtype})" for topic, msgtype in sorted(found.items())) or "none"
    chosen = {}
    for sensor in SENSOR_ORDER:
        topic = getattr(topics, sensor)
        if topic not in found:
            if sensor == "imu" or sensor in topics.required:
                raise LogFormatError(f"bag {str(path)!r}: no topic {topic!r} (--{sensor}-topic); topics: {listing}")
            continue
        if found[topic] not in ACCEPTED[sensor]:
            raise LogFormatError(
                f"bag {str(path)!r}: topic {topic!r} (--{sensor}-topic) is {found[topic]}; "
                f"allowed: {', '.join(ACCEPTED[sensor])}"
            )
        chosen[topic] = sensor
    return chosen


def _in_order(readings: list[tuple]) -> Iterator[Measurement]:
    """Readings that arrived together as measurements, by capture time, then sensor (a stable sort)."""
    readings.sort(key=lambda r: r[:3])
    for t_arrival, t_capture, _, sensor, values in readings:
        yield Measurement(sensor, t_capture, t_arrival, np.array(values))


def read_bag(path: str | pathlib.Path, topics: BagTopics = BagTopics()) -> list[Measurement]:
    """The readings of a bag, all at once (:func:`iter_bag`)."""
    return list(iter_bag(path, topics))


def stamps(path: str | pathlib.Path, topic: str) -> list[float]:
    """The header stamps (s) of a topic's messages, in log order: e.g. a run's control cycles on /joint_states."""
    path = pathlib.Path(path)
    with open_bag(path) as reader:
        connections = [c for c in reader.connections if c.topic == topic]
        if not connections:
            raise LogFormatError(f"bag {str(path)!r}: no topic {topic!r}")
        times = []
        for connection, _, raw in reader.messages(connections):
            stamp = reader.deserialize(raw, connection.msgtype).header.stamp
            times.append(_seconds(stamp))
    return times
