"""Synthetic logs of a base that is already driving and turning when the log starts.

:mod:`mobitasc.estimation.synthetic` draws its truth from the estimator's own model, started near
rest; here the truth is a smooth drive of known form, and the sensors have the simulator's noise
(:mod:`mobitasc.sim.sensors`), not the estimator's configuration: a filter must cope with a model
that is not the truth's and noise it was not told. At time t (s), with ``speed`` v0 and
``yaw_rate`` w0:

    speed s(t)     = v0 (0.85 + 0.15 cos(2 pi t / 9))          at most v0, reached at t = 0
    yaw rate w(t)  = w0 (0.4 + 0.6 cos(2 pi t / 13))           at most w0; the yaw keeps turning
    crab beta(t)   = 0.5 sin(2 pi t / 17)                      omnidirectional: heading = yaw + beta
    v = s (cos th, sin th), th = psi + beta;   a = s' (cos th, sin th) + s th' (-sin th, cos th)

p is v integrated (trapezoid) on the 1 ms truth grid. The sensors: IMU 100 Hz (2 ms late) reading
R' a + b_a and w + b_w, the biases drawn and random-walking like the simulator's; wheels 20 Hz
(10 ms late) reading the body velocity and yaw rate with a per-axis scale error of 0.2 %; camera
3 Hz reading pose plus an episode calibration offset, each frame 0.2 to 0.35 s late.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mobitasc.estimation.model import N_STATES, OMEGA, PSI
from mobitasc.estimation.synthetic import ARRIVAL_ORDER, SyntheticLog
from mobitasc.interface import Measurement
from mobitasc.spatial import wrap_angle


@dataclasses.dataclass(frozen=True)
class SensorNoise:
    """The simulated robot's sensor noise (mobitasc.sim.sensors defaults), SI units."""

    accel: float = 0.02  # white, per sample
    gyro: float = 0.002
    accel_bias: float = 0.05  # std of the initial bias
    gyro_bias: float = 0.005
    accel_bias_walk: float = 0.002  # per sqrt(s)
    gyro_bias_walk: float = 0.0002
    wheel_v: float = 0.001
    wheel_omega: float = 0.002
    wheel_scale: float = 0.002  # relative std of each axis's scale error
    camera_p: float = 0.003
    camera_psi: float = 0.005
    camera_p_bias: float = 0.002  # std of the episode's calibration offset
    camera_psi_bias: float = 0.002
    camera_delay: tuple[float, float] = (0.2, 0.35)  # s, each frame's delay drawn uniformly


def _trajectory(t: np.ndarray, speed: float, yaw_rate: float, yaw0: float, step: float) -> np.ndarray:
    """The true state (biases zero) at the times t, an even grid from 0 with spacing ``step``."""
    tau = 2.0 * math.pi
    s = speed * (0.85 + 0.15 * np.cos(tau * t / 9.0))
    s_dot = -speed * 0.15 * (tau / 9.0) * np.sin(tau * t / 9.0)
    omega = yaw_rate * (0.4 + 0.6 * np.cos(tau * t / 13.0))
    psi = yaw0 + yaw_rate * (0.4 * t + 0.6 * (13.0 / tau) * np.sin(tau * t / 13.0))
    beta = 0.5 * np.sin(tau * t / 17.0)
    beta_dot = 0.5 * (tau / 17.0) * np.cos(tau * t / 17.0)
    heading, heading_rate = psi + beta, omega + beta_dot
    c, sn = np.cos(heading), np.sin(heading)
    x = np.zeros((len(t), N_STATES))
    x[:, 2], x[:, 3] = s * c, s * sn
    x[:, 4] = s_dot * c - s * heading_rate * sn
    x[:, 5] = s_dot * sn + s * heading_rate * c
    for axis in range(2):
        v = x[:, 2 + axis]
        x[1:, axis] = np.cumsum(0.5 * (v[1:] + v[:-1]) * step)
    x[:, PSI] = (psi + math.pi) % (2.0 * math.pi) - math.pi
    x[:, OMEGA] = omega
    return x


def driving_log(
    duration: float,
    rng: np.random.Generator,
    *,
    speed: float = 1.0,
    yaw_rate: float = 1.0,
    initial_pose=(0.0, 0.0, 2.5),
    noise: SensorNoise = SensorNoise(),
    truth_step: float = 0.001,
) -> SyntheticLog:
    """A log of ``duration`` s of the drive (module docstring), in arrival order, starting at t = 0."""
    steps = round(duration / truth_step)
    t = np.arange(steps + 1) * truth_step
    truth = _trajectory(t, speed, yaw_rate, initial_pose[2], truth_step)
    truth[:, 0] += initial_pose[0]
    truth[:, 1] += initial_pose[1]
    root = math.sqrt(truth_step)
    truth[:, 6:8] = noise.accel_bias * rng.standard_normal(2) + np.cumsum(
        noise.accel_bias_walk * root * rng.standard_normal((steps + 1, 2)), axis=0
    )
    truth[:, 10] = noise.gyro_bias * rng.standard_normal() + np.cumsum(
        noise.gyro_bias_walk * root * rng.standard_normal(steps + 1)
    )
    scale = 1.0 + noise.wheel_scale * rng.standard_normal(3)
    camera_bias = np.r_[noise.camera_p_bias * rng.standard_normal(2), noise.camera_psi_bias * rng.standard_normal()]
    measurements = []

    def add(sensor, j, values, delay_steps):
        measurements.append(Measurement(sensor, j * truth_step, (j + delay_steps) * truth_step, np.array(values)))

    for j in range(10, steps - 1, 10):
        x = truth[j]
        c, s = math.cos(x[PSI]), math.sin(x[PSI])
        ax, ay = c * x[4] + s * x[5], -s * x[4] + c * x[5]
        accel = np.array([ax, ay]) + x[6:8] + noise.accel * rng.standard_normal(2)
        add("imu", j, [*accel, x[OMEGA] + x[10] + noise.gyro * rng.standard_normal()], 2)
    for j in range(50, steps - 9, 50):
        x = truth[j]
        c, s = math.cos(x[PSI]), math.sin(x[PSI])
        body = np.array([c * x[2] + s * x[3], -s * x[2] + c * x[3], x[OMEGA]]) * scale
        add("wheel", j, body + np.array([noise.wheel_v, noise.wheel_v, noise.wheel_omega]) * rng.standard_normal(3), 10)
    low, high = noise.camera_delay
    for j in range(50, steps + 1, 333):
        delay = round(rng.uniform(low, high) / truth_step)
        if j + delay > steps:
            break
        x = truth[j]
        error = camera_bias + np.array([noise.camera_p, noise.camera_p, noise.camera_psi]) * rng.standard_normal(3)
        add("camera", j, [x[0] + error[0], x[1] + error[1], wrap_angle(x[PSI] + error[2])], delay)
    measurements.sort(key=lambda m: (round(m.t_arrival / truth_step), ARRIVAL_ORDER[m.sensor]))
    return SyntheticLog(measurements, truth_step, truth)
