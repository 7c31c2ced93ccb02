"""Run logs that robotics tools open: ROS 2 messages (CDR) in MCAP, inside a rosbag2 directory.

:class:`McapLogWriter` writes a rosbag2 bag (``ros2 bag info``, ``rosbags``' ``AnyReader``) in the
directory it is given: MCAP files ``<dir name>_<n>.mcap``, one per ``split_seconds`` of log time,
each closed before the next opens, and the ``metadata.yaml`` listing the closed ones
(:mod:`mobitasc.io.logs.split_bag`: a run killed at any instant leaves a bag the standard readers
open). The messages are ``rosbags.typesys``' ROS 2 Humble types, serialized to CDR by the same type
store, which also supplies each channel's schema (the full ``.msg`` text with its dependencies).
Each ``.mcap`` file alone also opens in Foxglove, the ``mcap`` CLI and ``rosbags``.

Topics and types::

    /joint_states       sensor_msgs/msg/JointState
    /imu                sensor_msgs/msg/Imu
    /odom               nav_msgs/msg/Odometry            (the base estimate, with covariance)
    /ft                 geometry_msgs/msg/WrenchStamped
    /tf                 tf2_msgs/msg/TFMessage
    /tf_static          tf2_msgs/msg/TFMessage           (latched)
    /robot_description  std_msgs/msg/String              (the URDF, latched)
    /state              std_msgs/msg/String              (the controller's state, latched)
    /truth/base_pose    geometry_msgs/msg/PoseStamped    (the simulator's truth, on its own topics)
    /truth/wrench       geometry_msgs/msg/WrenchStamped
    /truth/cans         visualization_msgs/msg/MarkerArray
    /wheel              geometry_msgs/msg/TwistStamped   (the wheel odometry's body twist)
    /camera             geometry_msgs/msg/PoseStamped    (the camera's base pose in the world)

A latched topic's latest message is repeated at the start of every file (each opens alone).
Times ``t`` are in seconds on the run's clock; ``time_offset`` (s) is added to form the ROS
stamps and log times (pass ``time.time()`` at the start of a run for wall-clock stamps); the
offset is taken to whole nanoseconds once, so a stamp minus the first keeps the run clock's ns. A
sensor reading is stamped when captured; given ``received`` (s, on the same clock) it is logged
then, when the controller got it, as ``ros2 bag record`` would, so a reader can tell capture from
arrival.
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

from mobitasc.io.logs import bag_values
from mobitasc.io.logs.split_bag import SplitBagWriter

__all__ = ["LATCHED", "TOPICS", "McapLogWriter"]

TOPICS = {
    "/joint_states": "sensor_msgs/msg/JointState",
    "/imu": "sensor_msgs/msg/Imu",
    "/odom": "nav_msgs/msg/Odometry",
    "/ft": "geometry_msgs/msg/WrenchStamped",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/robot_description": "std_msgs/msg/String",
    "/state": "std_msgs/msg/String",
    "/truth/base_pose": "geometry_msgs/msg/PoseStamped",
    "/truth/wrench": "geometry_msgs/msg/WrenchStamped",
    "/truth/cans": "visualization_msgs/msg/MarkerArray",
    "/wheel": "geometry_msgs/msg/TwistStamped",
    "/camera": "geometry_msgs/msg/PoseStamped",
}
LATCHED = ("/tf_static", "/robot_description", "/state")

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
_String = _TYPES.types["std_msgs/msg/String"]
_PoseStamped = _TYPES.types["geometry_msgs/msg/PoseStamped"]
_ColorRGBA = _TYPES.types["std_msgs/msg/ColorRGBA"]
_Duration = _TYPES.types["builtin_interfaces/msg/Duration"]
_Marker = _TYPES.types["visualization_msgs/msg/Marker"]
_MarkerArray = _TYPES.types["visualization_msgs/msg/MarkerArray"]
_TwistStamped = _TYPES.types["geometry_msgs/msg/TwistStamped"]
_CompressedImage = _TYPES.types["sensor_msgs/msg/CompressedImage"]
_MeshFile = _TYPES.types["visualization_msgs/msg/MeshFile"]

_MAX_STAMP_NS = 2**31 * 1_000_000_000  # builtin_interfaces/Time counts seconds in an int32
SPLIT_SECONDS = 2.0  # s of log time per MCAP file: what a kill can lose, against a file closed per split
_NO_ORIENTATION = np.array([-1.0] + [0.0] * 8)  # Imu.orientation_covariance[0] = -1: no orientation (ROS rule)
_EMPTY = np.empty(0)
_NO_BYTES = np.empty(0, dtype=np.uint8)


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
        self._offset_ns = round(time_offset * 1e9)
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
        frame_id: str = "imu_link",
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

    def write_wrench(self, t: float, wrench, frame_id: str = "plate", *, topic: str = "/ft") -> None:
        """F/T reading (fx, fy, fz, tx, ty, tz) in N and N m, about ``frame_id``'s origin in its axes."""
        header = self._header(t, frame_id)
        fx, fy, fz, tx, ty, tz = self._vec(wrench, 6, "WrenchStamped.wrench")
        self._write(topic, header, _WrenchStamped(header, _Wrench(_Vector3(fx, fy, fz), _Vector3(tx, ty, tz))))

    def write_pose(self, t: float, position, orientation, frame_id: str, *, topic: str) -> None:
        """A pose (position m, quaternion (x, y, z, w)) in ``frame_id``."""
        header = self._header(t, frame_id)
        pose = _Pose(
            _Point(*self._vec(position, 3, "PoseStamped.pose.position")),
            _Quaternion(*self._quat(orientation, "PoseStamped.pose.orientation")),
        )
        self._write(topic, header, _PoseStamped(header, pose))

    def write_string(self, t: float, text: str, *, topic: str) -> None:
        """A std_msgs/String (``/robot_description``, ``/state``)."""
        self._write(topic, self._header(t, ""), _String(str(text)))

    def write_cylinders(self, t: float, cylinders, frame_id: str, *, topic: str, ns: str, color) -> None:
        """Cylinder markers, one per (id, centre (3,) m, quaternion (x, y, z, w), radius m, height m).

        Each replaces the one of the same ``ns`` and id (action ADD); ``color`` is (r, g, b, a) in [0, 1]."""
        header = self._header(t, frame_id)
        rgba = _ColorRGBA(*self._vec(color, 4, "Marker.color (r, g, b, a)"))
        markers = []
        for marker_id, centre, rotation, radius, height in cylinders:
            pose = _Pose(
                _Point(*self._vec(centre, 3, f"Marker[{marker_id}].pose.position")),
                _Quaternion(*self._quat(rotation, f"Marker[{marker_id}].pose.orientation")),
            )
            diameter, height = self._vec((2 * radius, height), 2, f"Marker[{marker_id}].scale")
            markers.append(
                _Marker(
                    header=header,
                    ns=ns,
                    id=int(marker_id),
                    type=_Marker.CYLINDER,
                    action=_Marker.ADD,
                    pose=pose,
                    scale=_Vector3(diameter, diameter, height),
                    color=rgba,
                    lifetime=_Duration(0, 0),  # shown until replaced
                    frame_locked=False,
                    points=[],
                    colors=[],
                    texture_resource="",
                    texture=_CompressedImage(header, "", _NO_BYTES),
                    uv_coordinates=[],
                    text="",
                    mesh_resource="",
                    mesh_file=_MeshFile("", _NO_BYTES),
                    mesh_use_embedded_materials=False,
                )
            )
        self._write(topic, header, _MarkerArray(markers))

    @property
    def counts(self) -> dict[str, int]:
        """Messages per topic in the bag (a latched topic's repeats at the file starts included)."""
        return {topic: self._bag.counts.get(topic, 0) for topic in TOPICS}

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

    def write_tf(self, t: float, transforms, *, static: bool = False) -> None:
        """Transforms as (parent frame, child frame, translation (3,) m, rotation (x, y, z, w)).

        ``static``: on ``/tf_static`` (the fixed joints: written once, repeated in each file)."""
        stamp = self._header(t, "").stamp
        frames = [(str(parent), str(child)) for parent, child, _, _ in transforms]
        translations = self._seen(
            bag_values.vec_rows([tr[2] for tr in transforms], 3, "TFMessage.transforms[{}].translation")
        )
        rotations = self._seen(bag_values.quat_rows([tr[3] for tr in transforms], "TFMessage.transforms[{}].rotation"))
        stamped = [
            _TransformStamped(_Header(stamp, parent), child, _Transform(_Vector3(*xyz), _Quaternion(*xyzw)))
            for (parent, child), xyz, xyzw in zip(frames, translations.tolist(), rotations.tolist(), strict=True)
        ]
        self._write("/tf_static" if static else "/tf", _Header(stamp, ""), _TFMessage(stamped))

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
        ns = self._offset_ns + round(t * 1e9)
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
        data = _TYPES.serialize_cdr(message, TOPICS[topic])
        self._bag.write(topic, TOPICS[topic], _TYPES, ns, data, latched=topic in LATCHED)
        self.non_finite[topic] += not self._finite

    # Every message's values pass through these: a non-finite one marks the message (its header,
    # made first, resets the mark; what a composite writer checks reaches the message it writes).

    def _vec(self, values, n: int, name: str) -> np.ndarray:
        return self._seen(bag_values.vec(values, n, name))

    def _quat(self, values, name: str) -> np.ndarray:
        return self._seen(bag_values.quat(values, name))

    def _cov(self, values, n: int, name: str) -> np.ndarray:
        return self._seen(bag_values.cov(values, n, name))

    def _planar_cov(self, values, name: str) -> np.ndarray:
        return self._seen(bag_values.planar_cov(values, name))

    def _seen(self, values: np.ndarray) -> np.ndarray:
        self._finite = self._finite and bool(np.isfinite(values).all())
        return values
