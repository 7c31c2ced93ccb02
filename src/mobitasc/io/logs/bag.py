"""Run logs that robotics tools open: ROS 2 messages (CDR) in MCAP, inside a rosbag2 directory.

:class:`McapLogWriter` writes a rosbag2 bag (``ros2 bag info``, ``rosbags``' ``AnyReader``) in the
directory it is given: MCAP files ``<dir name>_<n>.mcap``, one per ``split_seconds`` of log time,
each closed before the next opens, and the ``metadata.yaml`` listing the closed ones
(:mod:`mobitasc.io.logs.split_bag`: a run killed at any instant leaves a bag the standard readers
open). The messages are ``rosbags.typesys``' ROS 2 Humble types, serialized to CDR by the same type
store, which also supplies each channel's schema (the full ``.msg`` text with its dependencies).
Each ``.mcap`` file alone also opens in Foxglove, the ``mcap`` CLI and ``rosbags``.

Topics and types::

    /joint_states  sensor_msgs/msg/JointState
    /imu           sensor_msgs/msg/Imu
    /odom          nav_msgs/msg/Odometry        (the base estimate, with covariance)
    /ft            geometry_msgs/msg/WrenchStamped
    /tf            tf2_msgs/msg/TFMessage
    /wheel         geometry_msgs/msg/TwistStamped   (the wheel odometry's body twist)
    /camera        geometry_msgs/msg/PoseStamped    (the camera's base pose in the world)

Times ``t`` are in seconds on the run's clock; ``time_offset`` (s) is added to form the ROS
stamps and log times (pass ``time.time()`` at the start of a run for wall-clock stamps). A sensor
reading is stamped when captured; given ``received`` (s, on the same clock) it is logged then, when
the controller got it, as ``ros2 bag record`` would, so a reader can tell capture from arrival.
Quaternions are (x, y, z, w), as in ROS. Readings may be non-finite (a faulty sensor's NaN or inf is
valid in a ROS message, and is what the controller received): they are written as they are and
counted per topic in ``non_finite``. The writer is a context manager: a run that fails with an
exception still leaves a finished, readable log (the open file is closed on exit).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from rosbags.typesys import Stores, get_typestore

from mobitasc.io.logs.split_bag import SplitBagWriter

__all__ = ["TOPICS", "McapLogWriter"]

TOPICS = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/imu": "sensor_msgs/msg/Imu",
    "/odom": "nav_msgs/msg/Odometry",
    "/ft": "geometry_msgs/msg/WrenchStamped",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/wheel": "geometry_msgs/msg/TwistStamped",
    "/camera": "geometry_msgs/msg/PoseStamped",
}

_TYPES = get_typestore(Stores.ROS2_HUMBLE)
_Time = _TYPES.types["builtin_interfaces/msg/Time"]
_Header = _TYPES.types["std_msgs/msg/Header"]
_Vector3 = _TYPES.types["geometry_msgs/msg/Vector3"]
_Point = _TYPES.types["geometry_msgs/msg/Point"]
_Quaternion = _TYPES.types["geometry_msgs/msg/Quaternion"]
_Pose = _TYPES.types["geometry_msgs/msg/Pose"]
_PoseWithCovariance = _TYPES.types["geometry_msgs/msg/PoseWithCovariance"]
_Twist = _TYPES.types["geometry_msgs/msg/Twist"]
_TwistWithCovariance = _TYPES.types["geometry_msgs/msg/TwistWithCovariance"]
_Wrench = _TYPES.types["geometry_msgs/msg/Wrench"]
_Transform = _TYPES.types["geometry_msgs/msg/Transform"]
_TransformStamped = _TYPES.types["geometry_msgs/msg/TransformStamped"]
_JointState = _TYPES.types["sensor_msgs/msg/JointState"]
_Imu = _TYPES.types["sensor_msgs/msg/Imu"]
_Odometry = _TYPES.types["nav_msgs/msg/Odometry"]
_WrenchStamped = _TYPES.types["geometry_msgs/msg/WrenchStamped"]
_TFMessage = _TYPES.types["tf2_msgs/msg/TFMessage"]
_TwistStamped = _TYPES.types["geometry_msgs/msg/TwistStamped"]
_PoseStamped = _TYPES.types["geometry_msgs/msg/PoseStamped"]

_PLANAR = (0, 1, 5)  # x, y, yaw rows/columns of a ROS 6x6 (x, y, z, rx, ry, rz) covariance
_MAX_STAMP_NS = 2**31 * 1_000_000_000  # builtin_interfaces/Time counts seconds in an int32
SPLIT_SECONDS = 2.0  # s of log time per MCAP file: what a kill can lose, against a file closed per split
_NO_ORIENTATION = np.array([-1.0] + [0.0] * 8)  # Imu.orientation_covariance[0] = -1: no orientation (ROS rule)
_EMPTY = np.empty(0)


class McapLogWriter:
    """Writes a run's robot and estimator data as a ROS 2 bag (MCAP storage)."""

    def __init__(self, path, *, time_offset: float = 0.0, split_seconds: float = SPLIT_SECONDS):
        self.path = Path(path)
        if not math.isfinite(time_offset):
            raise ValueError(f"time_offset = {time_offset!r} must be finite seconds")
        if not (math.isfinite(split_seconds) and split_seconds > 0):
            raise ValueError(f"split_seconds = {split_seconds!r} must be positive finite seconds")
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise FileExistsError(f"log directory {self.path} exists and is not empty; a bag needs a fresh one")
        self._bag = SplitBagWriter(self.path, split_seconds)
        self.time_offset = time_offset
        self.counts = dict.fromkeys(TOPICS, 0)
        self.non_finite = dict.fromkeys(TOPICS, 0)  # messages with a NaN or inf value, of counts
        self._closed = False
        self._finite = True  # the message being built has only finite values so far

    # -- messages ----------------------------------------------------------------------------

    def write_joint_state(self, t: float, names, q, qdot=None, effort=None, frame_id: str = "") -> None:
        header = self._header(t, frame_id)
        names = [str(n) for n in names]
        n = len(names)
        self._write(
            "/joint_states",
            header,
            _JointState(
                header,
                names,
                self._vec(q, n, "JointState.position"),
                _EMPTY if qdot is None else self._vec(qdot, n, "JointState.velocity"),
                _EMPTY if effort is None else self._vec(effort, n, "JointState.effort"),
            ),
        )

    def write_imu(
        self,
        t: float,
        angular_velocity,
        linear_acceleration,
        orientation=None,
        *,
        received: float | None = None,
        angular_velocity_covariance=None,
        linear_acceleration_covariance=None,
        orientation_covariance=None,
        frame_id: str = "base_link",
    ) -> None:
        """IMU reading; without an orientation, ``orientation_covariance[0] = -1`` marks it absent (ROS rule)."""
        header = self._header(t, frame_id)
        if orientation is None:
            quat, orient_cov = _Quaternion(0.0, 0.0, 0.0, 1.0), _NO_ORIENTATION
        else:
            quat = _Quaternion(*self._quat(orientation, "Imu.orientation"))
            orient_cov = self._cov(orientation_covariance, 3, "Imu.orientation_covariance")
        self._write(
            "/imu",
            header,
            _Imu(
                header,
                quat,
                orient_cov,
                _Vector3(*self._vec(angular_velocity, 3, "Imu.angular_velocity")),
                self._cov(angular_velocity_covariance, 3, "Imu.angular_velocity_covariance"),
                _Vector3(*self._vec(linear_acceleration, 3, "Imu.linear_acceleration")),
                self._cov(linear_acceleration_covariance, 3, "Imu.linear_acceleration_covariance"),
            ),
            received,
        )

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
        header = self._header(t, frame_id)
        pose = _Pose(
            _Point(*self._vec(position, 3, "Odometry.pose.position")),
            _Quaternion(*self._quat(orientation, "Odometry.pose.orientation")),
        )
        twist = _Twist(
            _Vector3(*self._vec(linear_velocity, 3, "Odometry.twist.linear")),
            _Vector3(*self._vec(angular_velocity, 3, "Odometry.twist.angular")),
        )
        self._write(
            "/odom",
            header,
            _Odometry(
                header,
                child_frame_id,
                _PoseWithCovariance(pose, self._cov(pose_covariance, 6, "Odometry.pose.covariance")),
                _TwistWithCovariance(twist, self._cov(twist_covariance, 6, "Odometry.twist.covariance")),
            ),
        )

    def write_planar_odometry(
        self,
        t: float,
        pose,
        pose_covariance,
        twist=None,
        twist_covariance=None,
        *,
        frame_id: str = "world",
        child_frame_id: str = "base_link",
    ) -> None:
        """A base estimate (x, y, psi) with its 3x3 covariance, and optionally the body twist (vx, vy, wz)."""
        x, y, psi = self._vec(pose, 3, "planar pose (x, y, psi)")
        vx, vy, wz = (0.0, 0.0, 0.0) if twist is None else self._vec(twist, 3, "planar twist (vx, vy, wz)")
        pose_cov = self._planar_cov(pose_covariance, "planar pose covariance")
        twist_cov = None if twist_covariance is None else self._planar_cov(twist_covariance, "planar twist covariance")
        self.write_odometry(
            t,
            (x, y, 0.0),
            (0.0, 0.0, math.sin(psi / 2), math.cos(psi / 2)),
            (vx, vy, 0.0),
            (0.0, 0.0, wz),
            pose_cov,
            twist_cov,
            frame_id=frame_id,
            child_frame_id=child_frame_id,
        )

    def write_wrench(self, t: float, wrench, frame_id: str = "ft_sensor") -> None:
        """F/T reading (fx, fy, fz, tx, ty, tz) in N and N m."""
        header = self._header(t, frame_id)
        fx, fy, fz, tx, ty, tz = self._vec(wrench, 6, "WrenchStamped.wrench")
        self._write("/ft", header, _WrenchStamped(header, _Wrench(_Vector3(fx, fy, fz), _Vector3(tx, ty, tz))))

    def write_wheel(self, t: float, twist, *, received: float | None = None, frame_id: str = "base_link") -> None:
        """Wheel odometry's body twist (vx, vy, wz) in m/s and rad/s, captured at t."""
        header = self._header(t, frame_id)
        vx, vy, wz = self._vec(twist, 3, "wheel twist (vx, vy, wz)")
        self._write(
            "/wheel", header, _TwistStamped(header, _Twist(_Vector3(vx, vy, 0.0), _Vector3(0.0, 0.0, wz))), received
        )

    def write_camera(self, t: float, pose, *, received: float | None = None, frame_id: str = "world") -> None:
        """The camera's base pose (x, y, psi) in m and rad in ``frame_id``, captured at t."""
        header = self._header(t, frame_id)
        x, y, psi = self._vec(pose, 3, "camera pose (x, y, psi)")
        half = psi / 2 if math.isfinite(psi) else math.nan  # sin(inf) raises; a faulty yaw is written as NaN
        quat = self._quat((0.0, 0.0, math.sin(half), math.cos(half)), "PoseStamped.pose.orientation")
        self._write("/camera", header, _PoseStamped(header, _Pose(_Point(x, y, 0.0), _Quaternion(*quat))), received)

    def write_tf(self, t: float, transforms) -> None:
        """Transforms as (parent frame, child frame, translation (3,) m, rotation (x, y, z, w))."""
        stamp = self._header(t, "").stamp
        stamped = [
            _TransformStamped(
                _Header(stamp, str(parent)),
                str(child),
                _Transform(
                    _Vector3(*self._vec(translation, 3, f"TFMessage.transforms[{i}].translation")),
                    _Quaternion(*self._quat(rotation, f"TFMessage.transforms[{i}].rotation")),
                ),
            )
            for i, (parent, child, translation, rotation) in enumerate(transforms)
        ]
        self._write("/tf", _Header(stamp, ""), _TFMessage(stamped))

    # -- lifetime ----------------------------------------------------------------------------

    def close(self) -> None:
        """Finish the open MCAP file (index, statistics) and list it in the rosbag2 ``metadata.yaml``."""
        if self._closed:
            return
        self._closed = True
        self._bag.close()

    def __enter__(self) -> McapLogWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- internals ---------------------------------------------------------------------------

    def _header(self, t: float, frame_id: str):
        if not (isinstance(t, (int, float, np.floating)) and math.isfinite(t)):
            raise ValueError(f"time t = {t!r} must be finite seconds")
        self._finite = True
        ns = round((t + self.time_offset) * 1e9)
        if not 0 <= ns < _MAX_STAMP_NS:
            raise ValueError(
                f"time t = {t} s (+ time_offset {self.time_offset} s) must be >= 0 for a ROS stamp (and below 2**31 s)"
            )
        return _Header(_Time(*divmod(ns, 1_000_000_000)), frame_id)

    def _write(self, topic: str, header, message, received: float | None = None) -> None:
        """Serialize ``message`` and log it at its header's stamp, or at ``received`` when given."""
        if self._closed:
            raise RuntimeError(f"log {self.path} is closed")
        if received is None:
            ns = header.stamp.sec * 1_000_000_000 + header.stamp.nanosec
        else:
            finite = self._finite  # the log time is no reading: it leaves the message's mark as it is
            stamp = self._header(received, "").stamp
            self._finite = finite
            ns = stamp.sec * 1_000_000_000 + stamp.nanosec
        self._bag.write(topic, TOPICS[topic], _TYPES, ns, _TYPES.serialize_cdr(message, TOPICS[topic]))
        self.counts[topic] += 1
        self.non_finite[topic] += not self._finite

    # Every message's values pass through these: a non-finite one marks the message (its header,
    # made first, resets the mark; what a composite writer checks reaches the message it writes).

    def _vec(self, values, n: int, name: str) -> np.ndarray:
        return self._seen(_vec(values, n, name))

    def _quat(self, values, name: str) -> np.ndarray:
        return self._seen(_quat(values, name))

    def _cov(self, values, n: int, name: str) -> np.ndarray:
        return self._seen(_cov(values, n, name))

    def _planar_cov(self, values, name: str) -> np.ndarray:
        return self._seen(_planar_cov(values, name))

    def _seen(self, values: np.ndarray) -> np.ndarray:
        self._finite = self._finite and bool(np.isfinite(values).all())
        return values


def _vec(values, n: int, name: str) -> np.ndarray:
    arr = np.array(values, dtype=np.float64)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    return arr


def _quat(values, name: str) -> np.ndarray:
    q = _vec(values, 4, f"{name} (x, y, z, w)")
    norm = math.sqrt(float(q @ q))
    if abs(norm - 1.0) > 1e-6:  # a non-finite one (NaN norm) passes: a reading, counted as such
        raise ValueError(f"{name} (x, y, z, w) must be a unit quaternion, norm {norm}")
    return q


def _cov(values, n: int, name: str) -> np.ndarray:
    """An n x n covariance as its n*n values, row-major; all zeros (unknown, the ROS rule) when None."""
    if values is None:
        return np.zeros(n * n)
    arr = np.array(values, dtype=np.float64)
    if arr.shape != (n, n):
        raise ValueError(f"{name} must have shape ({n}, {n}), got {arr.shape}")
    return arr.ravel()


def _planar_cov(values, name: str) -> np.ndarray:
    """A 3x3 covariance over (x, y, psi) as the ROS 6x6 over (x, y, z, rx, ry, rz)."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != (3, 3):
        raise ValueError(f"{name} must have shape (3, 3) over (x, y, psi), got {arr.shape}")
    full = np.zeros((6, 6))
    full[np.ix_(_PLANAR, _PLANAR)] = arr
    return full
