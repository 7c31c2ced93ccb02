"""The measured start: the filter's first state from what its first measurements say.

A base may already be driving when the estimator starts (a log that begins mid-run, a reset after
a dead link). Starting it at rest with a small velocity uncertainty makes the first wheel readings
and camera frames fail the innovation gate, and the filter needs tens of seconds to recover. So
the start takes, at the capture time t0 of the pose it starts from (the first camera frame):

    p, psi      = the frame's position and yaw                      var: the camera's noise
    v           = R(psi_w) v_wheel, the wheel reading nearest t0,   var: wheel noise + (|v| sigma_psi)^2
                  psi_w = psi + omega (t_w - t0) its yaw                     + (sigma_a |t_w - t0|)^2
    omega, b_w  = the gyro reading nearest t0, minus a bias of 0,   var: gyro noise + bias prior, and
                                                                     cov(omega, b_w) = -bias prior
    a, b_a      = R(psi) f, f the same IMU sample's accelerometer,  likewise, per axis

(the gyro and accelerometer measure rate and acceleration plus an unknown bias: the state's rate
and bias start anti-correlated, so the filter learns the bias without re-learning the rate). A
sensor that has not spoken yet leaves its states at zero with the ``init_sigma_*`` of the config.
:func:`shift_start` carries a start to another time (the offline replay starts at the log's first
capture, before its first frame).
"""

from __future__ import annotations

import math

import numpy as np

from mobitasc.estimation.config import EstimatorConfig
from mobitasc.estimation.model import (
    BOMEGA,
    IMU,
    N_STATES,
    OMEGA,
    PSI,
    WHEEL,
    Discretization,
    initial_covariance,
)
from mobitasc.spatial import wrap_angle

# A reading the start may use: (capture time, sensor code, three values), times relative.
Reading = tuple[float, int, list]


def nearest(readings: list[Reading], code: int, t: float) -> Reading | None:
    """The reading of sensor ``code`` captured nearest t (the earlier one of a tie), or None."""
    best = None
    for reading in readings:
        if reading[1] == code and (best is None or abs(reading[0] - t) < abs(best[0] - t)):
            best = reading
    return best


def measured_start(
    config: EstimatorConfig, t0: float, pose, pose_sigma: tuple[float, float], readings: list[Reading]
) -> tuple[np.ndarray, np.ndarray]:
    """(x, P) at t0 from ``pose`` (x, y, psi) with standard deviations ``pose_sigma`` (position,
    yaw) and the wheel and IMU readings nearest t0 (module docstring)."""
    x = np.zeros(N_STATES)
    P = initial_covariance(config)
    sigma_p, sigma_psi = pose_sigma
    x[0], x[1], x[PSI] = pose[0], pose[1], wrap_angle(pose[2])
    P[0, 0] = P[1, 1] = sigma_p**2
    P[PSI, PSI] = sigma_psi**2
    imu = nearest(readings, IMU, t0)
    if imu is not None:
        _, _, (fx, fy, gz) = imu
        bias_a, bias_w = config.init_sigma_ba**2, config.init_sigma_bomega**2
        x[OMEGA] = gz
        P[OMEGA, OMEGA] = config.sigma_gyro**2 + bias_w
        P[OMEGA, BOMEGA] = P[BOMEGA, OMEGA] = -bias_w
        c, s = math.cos(x[PSI]), math.sin(x[PSI])
        x[4], x[5] = c * fx - s * fy, s * fx + c * fy
        rotation = np.array([[c, -s], [s, c]])
        P[4:6, 4:6] = (config.sigma_accel**2 + bias_a) * np.eye(2)
        P[4:6, 6:8] = -bias_a * rotation  # a = R (f - b_a): cov(a, b_a) = -R var(b_a)
        P[6:8, 4:6] = P[4:6, 6:8].T
    wheel = nearest(readings, WHEEL, t0)
    if wheel is not None:
        t_w, _, (vx, vy, _) = wheel
        yaw = x[PSI] + x[OMEGA] * (t_w - t0)
        c, s = math.cos(yaw), math.sin(yaw)
        x[2], x[3] = c * vx - s * vy, s * vx + c * vy
        lag = config.init_sigma_a * (t_w - t0)
        P[2, 2] = P[3, 3] = config.sigma_wheel_v**2 + (vx * vx + vy * vy) * sigma_psi**2 + lag * lag
    return x, P


def camera_start(config: EstimatorConfig, t0: float, frame, readings: list[Reading]) -> tuple[np.ndarray, np.ndarray]:
    """:func:`measured_start` from a camera frame captured at t0."""
    return measured_start(config, t0, frame, (config.sigma_camera_p, config.sigma_camera_psi), readings)


def shift_start(config: EstimatorConfig, x: np.ndarray, P: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """A start (x, P) carried dt seconds (either way) along the model: x' = F(dt) x and
    P' = F(dt) (P + Q(|dt|)) F(dt)' back in time, F P F' + Q forward."""
    disc = Discretization(config)
    F = disc.transition(dt, np.empty((N_STATES, N_STATES)))
    Q = disc.noise(abs(dt), np.empty((N_STATES, N_STATES)))
    x_shifted = F @ x
    x_shifted[PSI] = wrap_angle(x_shifted[PSI])
    P_shifted = F @ (P + Q) @ F.T if dt < 0 else F @ P @ F.T + Q
    return x_shifted, 0.5 * (P_shifted + P_shifted.T)
