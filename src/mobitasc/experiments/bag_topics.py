"""The episode's bag: the controller's topics (:class:`~mobitasc.io.logs.run_log.RunLog`) with the IMU
described by the simulator's configuration, and, in-process, the simulator's truth on its own topics.

The truth is the simulated world's, never the controller's (``/truth/...``, apart from the
controller's topics): ``/truth/base_pose`` (the base's true pose in ``odom``) and
``/truth/wrench`` (the plate's true wrench on the F/T sensor, in ``plate``, without its offset and
noise) every TRUTH_PERIOD, and ``/truth/cans`` (each can as a cylinder marker in ``world``, at its
true pose and drawn size) every MARKER_PERIOD. (log.csv has the truth of every control period.) The controller knows the cans only as ranges, so
only the truth can draw them. Over the EGM link the robot's truth stays in its process until the
end: the bag then has the controller's topics only.
"""

from __future__ import annotations

import math

import numpy as np

from mobitasc.experiments.sim_truth import TruthRecorder
from mobitasc.io.logs.bag import McapLogWriter
from mobitasc.io.logs.run_log import FT_FRAME, ODOM, ImuTopic, RunLog
from mobitasc.sim.config import SimConfig
from mobitasc.sim.scene import GRAVITY

__all__ = ["MARKER_PERIOD", "TRUTH_PERIOD", "SimRunLog", "imu_topic", "run_log"]

# s: the estimator's rate, to set the truth beside /odom; each control period would double the bag's cost
TRUTH_PERIOD = 0.01
MARKER_PERIOD = 0.04  # s: 25 Hz draws a can as smoothly as a viewer shows it, at a tenth of the messages
CAN_COLOR = (0.85, 0.55, 0.1, 0.9)  # r, g, b, a


def imu_topic(config: SimConfig) -> ImuTopic:
    """``/imu`` as the simulated IMU reads it: the world's gravity and, per axis, the variance of a
    reading's error (white noise and the episode's bias, drawn with the configured spread)."""
    imu = config.imu
    return ImuTopic(
        gravity=GRAVITY,
        angular_velocity_covariance=np.eye(3) * (imu.gyro_noise**2 + imu.gyro_bias**2),
        linear_acceleration_covariance=np.eye(3) * (imu.accel_noise**2 + imu.accel_bias**2),
    )


class SimRunLog(RunLog):
    """The controller's topics and, each cycle, the truth of the control period it ended with."""

    def __init__(self, writer: McapLogWriter, description, imu: ImuTopic, truth: TruthRecorder):
        super().__init__(writer, description, imu)
        self.truth = truth
        self._truth_slot = self._marker_slot = -1  # the last period (index on the run clock) written

    def cycle(self, record, feedback) -> None:
        super().cycle(record, feedback)
        row = self.truth.latest()
        if row is None:
            return
        world, writer = self.truth.world, self.writer
        t, (x, y, yaw) = float(row[0]), row[4:7]
        slot = math.floor(t / TRUTH_PERIOD + 1e-9)  # once in each period: 100 Hz on average from 4 ms cycles
        if slot == self._truth_slot:
            return
        self._truth_slot = slot
        writer.write_pose(
            t, (x, y, 0.0), (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)), ODOM, topic="/truth/base_pose"
        )
        writer.write_wrench(t, world.true_wrench, FT_FRAME, topic="/truth/wrench")
        slot = math.floor(t / MARKER_PERIOD + 1e-9)
        if slot != self._marker_slot:
            self._marker_slot = slot
            truth = world.truth()
            cylinders = [
                (i, position, np.roll(quaternion, -1), radius, height)  # MuJoCo's (w, x, y, z) to ROS's
                for i, (position, quaternion, radius, height) in enumerate(
                    zip(truth.can_positions, truth.can_quaternions, truth.can_radii, truth.can_heights, strict=True)
                )
            ]
            writer.write_cylinders(t, cylinders, "world", topic="/truth/cans", ns="cans", color=CAN_COLOR)


def run_log(writer: McapLogWriter, description, config: SimConfig, truth: TruthRecorder | None) -> RunLog:
    """The episode's bag log: with the truth topics when the simulated robot runs in this process."""
    imu = imu_topic(config)
    return RunLog(writer, description, imu) if truth is None else SimRunLog(writer, description, imu, truth)
