"""The controller's view of a run as ROS 2 topics (:mod:`mobitasc.io.logs.bag`), from the loop's records.

/joint_states: the measured arm joints each control cycle; /imu, /wheel, /camera, /ft: each reading
the controller received (stamped when captured; the base sensors' logged at their arrival, so that
``mobitasc estimate RUN_DIR`` runs the estimator on them as the controller did); /odom: the estimator's base pose and body twist with their
covariances, whenever the tracker refreshed it (the estimator's rate); /tf at the same rate:
world -> base_link (the smoothed pose the controller acts on, chi_u) and world -> tcp_l (the
controller's forward kinematics with that pose). A :class:`~mobitasc.loop.CycleLog`.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from mobitasc.estimation.model import OMEGA, PSI
from mobitasc.interface import Feedback
from mobitasc.io.logs.bag import McapLogWriter
from mobitasc.loop import CycleRecord
from mobitasc.robots import ARM_JOINTS, BASE_JOINTS

_POSE_BLOCK = np.ix_((0, 1, PSI), (0, 1, PSI))  # (x, y, psi) in the estimator's state
_RATE_BLOCK = np.ix_((2, 3, OMEGA), (2, 3, OMEGA))  # (vx, vy, omega), world frame


def _yaw_quaternion(psi: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(psi / 2), math.cos(psi / 2))


class RunLog:
    def __init__(self, writer: McapLogWriter, description):
        self.writer = writer
        self.model = description.model
        self.data = self.model.createData()  # its own: the task chains keep state in theirs
        self.q = description.neutral()
        self.arm = description.joint_indices(ARM_JOINTS)
        self.base = description.joint_indices(BASE_JOINTS)
        self.tcp = description.frame_id("tcp_l")

    def feedback(self, feedback: Feedback) -> None:
        writer = self.writer
        writer.write_joint_state(feedback.time, ARM_JOINTS, feedback.q)
        self.q[self.arm] = feedback.q
        for measurement in feedback.measurements:
            if measurement.sensor == "imu":
                ax, ay, wz = measurement.values
                writer.write_imu(measurement.t_capture, (0.0, 0.0, wz), (ax, ay, 0.0), received=measurement.t_arrival)
            elif measurement.sensor == "wheel":
                writer.write_wheel(measurement.t_capture, measurement.values, received=measurement.t_arrival)
            elif measurement.sensor == "camera":
                writer.write_camera(measurement.t_capture, measurement.values, received=measurement.t_arrival)
            elif measurement.sensor == "ft":
                writer.write_wrench(measurement.t_capture, measurement.values)

    def cycle(self, record: CycleRecord, feedback: Feedback) -> None:
        state = record.estimate_state
        if state is None:
            return
        t = record.time
        c, s = math.cos(state.yaw), math.sin(state.yaw)
        vx, vy = state.velocity
        to_body = np.array(((c, s, 0.0), (-s, c, 0.0), (0.0, 0.0, 1.0)))  # world velocity -> body twist
        cov = state.covariance
        self.writer.write_planar_odometry(
            t,
            (*state.position, state.yaw),
            cov[_POSE_BLOCK],
            (c * vx + s * vy, c * vy - s * vx, state.yaw_rate),
            to_body @ cov[_RATE_BLOCK] @ to_body.T,
        )
        chi_u = record.chi_u
        self.q[self.base] = chi_u
        pin.forwardKinematics(self.model, self.data, self.q)
        tcp = pin.updateFramePlacement(self.model, self.data, self.tcp)
        self.writer.write_tf(
            t,
            [
                ("world", "base_link", (chi_u[0], chi_u[1], 0.0), _yaw_quaternion(chi_u[2])),
                ("world", "tcp_l", tcp.translation, pin.Quaternion(tcp.rotation).coeffs()),
            ],
        )
