"""The controller's view of a run as ROS 2 topics (:mod:`mobitasc.io.logs.bag`), from the loop's records.

At the start: ``/robot_description`` (the URDF) and ``/tf_static`` (its fixed joints,
:class:`~mobitasc.io.logs.tf_tree.TfTree`), both repeated at the start of every file.
Each control cycle: ``/joint_states`` (the measured arm joints), and once every ``tf_period``
(on the run clock's grid) the arm's links from them on ``/tf``, at the joint state's stamp: a
TF message costs four joint states, and a viewer interpolates between them; ``/imu``, ``/wheel``,
``/camera`` and ``/ft``, each reading the controller received (stamped when captured; the base
sensors' logged at their arrival, so that ``mobitasc estimate RUN_DIR`` runs the estimator on them
as the controller did), in the URDF's frames. The IMU reading follows REP-145: the accelerometer's specific force (gravity
included: +g up at rest) in ``imu_link``, with the sensor configuration's covariances; the planar
reading (ax, ay, wz) leaves wx = wy = 0 and az = g, the values a base on a level floor has.
The F/T wrench is about the plate frame's origin (where the sensor's reading is taken), ``plate``.
``/state``: the controller's state name, whenever it changes.

The base pose has one source, the estimator: whenever the tracker refreshes it (the estimator's
rate), ``/odom`` (pose and body twist in ``odom`` with their covariances) and, at the same stamp and
from the same values, the base joints' edges odom -> base_x_link -> base_y_link -> base_link on
``/tf`` (as robot_localization publishes odom -> base_link beside its odometry). The base joints are
not measured, so they are not on ``/joint_states``. A :class:`~mobitasc.loop.CycleLog`.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mobitasc.interface import Feedback
from mobitasc.io.logs.bag import McapLogWriter
from mobitasc.io.logs.estimate_bag import write_odometry
from mobitasc.io.logs.tf_tree import TfTree
from mobitasc.loop import CycleRecord
from mobitasc.robots import ARM_JOINTS, BASE_JOINTS

__all__ = ["STANDARD_GRAVITY", "TF_PERIOD", "ImuTopic", "RunLog"]

STANDARD_GRAVITY = 9.80665  # m/s^2
TF_PERIOD = 0.01  # s: the arm's /tf at the estimator's rate (100 Hz), as the base's
ODOM, BASE = "odom", "base_link"  # REP-105's frames, the URDF's too
FT_FRAME = "plate"


@dataclasses.dataclass(frozen=True)
class ImuTopic:
    """How ``/imu`` is written: its URDF frame, the gravity it adds, its covariances (3x3; None: unknown)."""

    frame_id: str = "imu_link"
    gravity: float = STANDARD_GRAVITY
    angular_velocity_covariance: np.ndarray | None = None
    linear_acceleration_covariance: np.ndarray | None = None


class RunLog:
    def __init__(self, writer: McapLogWriter, description, imu: ImuTopic = ImuTopic(), tf_period: float = TF_PERIOD):
        self.writer = writer
        self.imu = imu
        self.tf_period = tf_period  # 0: every cycle
        self._tf_slot = None  # the last tf_period (its index on the run clock) the arm's /tf was written in
        self.tree = TfTree(description.urdf)
        self.arm = self.tree.joint_transforms(ARM_JOINTS)
        self.base = self.tree.joint_transforms(BASE_JOINTS)
        self._state = None  # the last state written on /state
        writer.write_string(0.0, description.urdf, topic="/robot_description")
        writer.write_tf(0.0, self.tree.static_transforms(), static=True)

    def feedback(self, feedback: Feedback) -> None:
        writer, imu = self.writer, self.imu
        writer.write_joint_state(feedback.time, ARM_JOINTS, feedback.q)
        slot = math.floor(feedback.time / self.tf_period + 1e-9) if self.tf_period > 0 else feedback.time
        if slot != self._tf_slot:
            self._tf_slot = slot
            writer.write_tf(feedback.time, self.arm(feedback.q))
        for measurement in feedback.measurements:
            if measurement.sensor == "imu":
                ax, ay, wz = measurement.values
                writer.write_imu(
                    measurement.t_capture,
                    (0.0, 0.0, wz),
                    (ax, ay, imu.gravity),
                    received=measurement.t_arrival,
                    angular_velocity_covariance=imu.angular_velocity_covariance,
                    linear_acceleration_covariance=imu.linear_acceleration_covariance,
                    frame_id=imu.frame_id,
                )
            elif measurement.sensor == "wheel":
                writer.write_wheel(measurement.t_capture, measurement.values, received=measurement.t_arrival)
            elif measurement.sensor == "camera":
                writer.write_camera(measurement.t_capture, measurement.values, received=measurement.t_arrival)
            elif measurement.sensor == "ft":
                writer.write_wrench(measurement.t_capture, measurement.values, FT_FRAME)

    def cycle(self, record: CycleRecord, feedback: Feedback) -> None:
        t = record.time
        state_name = getattr(record.phase, "value", record.phase)
        if state_name != self._state:
            self._state = state_name
            self.writer.write_string(t, state_name, topic="/state")
        state = record.estimate_state
        if state is None:
            return
        write_odometry(self.writer, state, t, frame_id=ODOM, child_frame_id=BASE)
        self.writer.write_tf(t, self.base((*state.position, state.yaw)))
