"""The base estimate a controller acts on, kept from cycle to cycle: the estimator tracker.

Each cycle (:meth:`EstimatorTracker.update`) it
1. pushes every base reading (IMU, wheels, camera) into a
   :class:`~mobitasc.estimation.BaseEstimator` that starts itself, by the measured start, on the first
   usable camera frame (the only absolute pose there is): at the frame's capture time, from its pose
   and the wheel and IMU readings nearest it (:mod:`mobitasc.estimation.start`);
2. refreshes the estimate every ``period`` seconds (the IMU rate: an estimate is a prediction of
   the filter to the cycle's time, the filter left as it is);
3. smooths: chi_u follows the estimate's rate at once and its corrections over ``pose_smoothing``
   seconds, so that a camera frame's correction step does not jerk a can in contact:

       chi_u += chi_u_dot dt + g (wrap(estimate - chi_u) - chi_u_dot dt),   g = min(1, dt / pose_smoothing)

   (with g = 1, pose_smoothing 0, chi_u is the estimate).

:func:`smooth_pose` is that step's definition, :func:`smooth_pose_kernel` the compiled one.
"""

from __future__ import annotations

import math

import numpy as np

from mobitasc.estimation.config import EstimatorConfig
from mobitasc.estimation.filter import BaseEstimator, BaseState
from mobitasc.interface import Feedback
from mobitasc.jit import choose, compiled
from mobitasc.spatial import wrap_angle

BASE_SENSORS = ("imu", "wheel", "camera")
ESTIMATOR_PERIOD = 0.01  # s: the base estimate the controller uses is refreshed at the IMU rate


def smooth_pose(chi_u, estimate, chi_u_dot, gain, dt):
    """One smoothing step of chi_u towards the estimate (the module's formula), in place."""
    error = estimate - chi_u
    error[2] = wrap_angle(float(error[2]))
    chi_u += chi_u_dot * dt + gain * (error - chi_u_dot * dt)


def _smooth_pose_loops(chi_u, estimate, chi_u_dot, gain, dt):
    for i in range(3):
        rate = chi_u_dot[i]
        error = estimate[i] - chi_u[i]
        if i == 2:  # wrapped to (-pi, pi] as spatial.wrap_angle does
            error = (error + math.pi) % (2 * math.pi) - math.pi
            if error == -math.pi:
                error = math.pi
        chi_u[i] += rate * dt + gain * (error - rate * dt)


smooth_pose_kernel = compiled(_smooth_pose_loops)
smooth_pose_step = choose(smooth_pose_kernel, smooth_pose)


class EstimatorTracker:
    """The estimator behind a controller: chi_u, its rate and the latest estimate (module docstring).

    ``catch_up``: when the first camera frame starts the estimator, also fuse the base readings
    that arrived before it but were captured after it (the frame comes late); without, the
    estimator takes only the readings that arrive from then on.
    """

    def __init__(
        self,
        config: EstimatorConfig,
        method: str,
        dt: float,
        pose_smoothing: float,
        period: float = ESTIMATOR_PERIOD,
        catch_up: bool = True,
    ):
        self.config, self.method, self.dt, self.period, self.catch_up = config, method, dt, period, catch_up
        self.gain = 1.0 if pose_smoothing <= 0 else min(1.0, dt / pose_smoothing)
        self.estimator = BaseEstimator(config, method, initial_pose=None, catch_up=catch_up)
        self.started_at = math.nan  # s, the cycle at which the first camera frame arrived
        self.chi_u = np.zeros(3)  # the base pose the controller uses (smoothed estimate)
        self.chi_u_dot = np.zeros(3)
        self.estimate = np.zeros(3)  # the estimator's latest base pose
        self.acceleration = np.zeros(2)  # world frame, m/s^2
        self.pose_sigma = math.inf  # m, the estimate's position uncertainty (1 sigma)
        self.state: BaseState | None = None  # the latest estimate
        self.refreshed = False  # whether this cycle refreshed it
        self._next = 0.0

    @property
    def started(self) -> bool:
        return self.estimator.started

    def update(self, feedback: Feedback) -> None:
        """This cycle's base readings into the estimator; chi_u and its rate for the cycle's time."""
        estimator = self.estimator
        was_started = estimator.started
        for measurement in feedback.measurements:
            if measurement.sensor in BASE_SENSORS:
                estimator.push(measurement)
        if not estimator.started:
            self.refreshed = False
            return
        if not was_started:  # started (or restarted after a reset) this cycle: chi_u jumps to the estimate
            self.started_at = feedback.time if math.isnan(self.started_at) else self.started_at
            self._next = 0.0
        self.refreshed = feedback.time >= self._next - 1e-9
        if self.refreshed:
            state = self.state = estimator.estimate(feedback.time)
            self.estimate[:2], self.estimate[2] = state.position, state.yaw
            self.chi_u_dot[:2], self.chi_u_dot[2] = state.velocity, state.yaw_rate
            self.acceleration[:] = state.acceleration
            self.pose_sigma = math.sqrt(max(state.covariance[0, 0], state.covariance[1, 1]))
            self._next = feedback.time + self.period
        if self.gain == 1.0 or not was_started:
            self.chi_u[:] = self.estimate  # no smoothing: the step with g = 1, without its rounding
        else:
            smooth_pose_step(self.chi_u, self.estimate, self.chi_u_dot, self.gain, self.dt)
