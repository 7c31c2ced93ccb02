"""Synthetic sensor logs with known truth, drawn from the estimator's own stochastic model.

The truth is the continuous model (white jerk, white angular acceleration, bias random walks)
sampled exactly on a fine grid, its initial state drawn from the estimator's prior; the sensors read
it with white Gaussian noise of the configured standard deviations. A filter with the same
configuration is then consistent by construction, which is what the ANEES check needs. Used by the
tests and the benchmark, and handy for trying the ``mobitasc estimate`` command.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mobitasc.estimation.config import EstimatorConfig
from mobitasc.estimation.model import BA, BOMEGA, N_STATES, OMEGA, PSI, A, Discretization, V, initial_covariance
from mobitasc.interface import Measurement
from mobitasc.spatial import planar_rotation, wrap_angle

ARRIVAL_ORDER = {"imu": 0, "wheel": 1, "camera": 2}  # same arrival instant: IMU first, camera last


@dataclasses.dataclass
class SyntheticLog:
    measurements: list[Measurement]  # in arrival order
    truth_step: float  # s, the truth grid
    truth: np.ndarray  # (N, 11) true state at j * truth_step

    def truth_at(self, t: float) -> np.ndarray:
        """The true state at a time on the truth grid (every sensor time is on it)."""
        return self.truth[round(t / self.truth_step)]


def simulate(
    config: EstimatorConfig,
    duration: float,
    rng: np.random.Generator,
    *,
    initial_pose=(0.0, 0.0, 0.0),
    initial_state: np.ndarray | None = None,
    camera_delay_steps: int = 300,
    camera_period_steps: int = 333,
    camera_offset_steps: int = 4,
    imu_period_steps: int = 10,
    wheel_period_steps: int = 50,
    truth_step: float = 0.001,
) -> SyntheticLog:
    """A log of ``duration`` s starting at t = 0; sensor periods, offsets and delays in truth steps.

    ``initial_state`` fixes the true initial state; by default it is drawn from the prior around
    ``initial_pose`` (zero velocity, acceleration and biases, covariance :func:`initial_covariance`).
    Camera frames are captured at offset + k * period and arrive camera_delay_steps later.
    """
    steps = round(duration / truth_step)
    if initial_state is None:
        mean = np.zeros(N_STATES)
        mean[0], mean[1], mean[PSI] = initial_pose
        x = mean + np.linalg.cholesky(initial_covariance(config)) @ rng.standard_normal(N_STATES)
    else:
        x = np.array(initial_state, dtype=float)
    discretization = Discretization(config)
    F = discretization.transition(truth_step, np.empty((N_STATES, N_STATES)))
    # Q(h) is badly scaled (h^5 ... h) but positive definite: factor it by eigenvalues for robustness.
    q = discretization.noise(truth_step, np.empty((N_STATES, N_STATES)))
    eigenvalues, vectors = np.linalg.eigh(q)
    root = vectors * np.sqrt(np.clip(eigenvalues, 0.0, None))
    noise = rng.standard_normal((steps, N_STATES)) @ root.T
    truth = np.empty((steps + 1, N_STATES))
    truth[0] = x
    for j in range(steps):
        x = F @ x + noise[j]
        truth[j + 1] = x

    c = config
    measurements = []

    def add(sensor, j, values, delay_steps=0):
        measurements.append(Measurement(sensor, j * truth_step, (j + delay_steps) * truth_step, values))

    for j in range(imu_period_steps, steps + 1, imu_period_steps):
        s = truth[j]
        accel = planar_rotation(s[PSI]).T @ s[A] + s[BA] + c.sigma_accel * rng.standard_normal(2)
        gyro = s[OMEGA] + s[BOMEGA] + c.sigma_gyro * rng.standard_normal()
        add("imu", j, np.array([accel[0], accel[1], gyro]))
    for j in range(wheel_period_steps, steps + 1, wheel_period_steps):
        s = truth[j]
        velocity = planar_rotation(s[PSI]).T @ s[V] + c.sigma_wheel_v * rng.standard_normal(2)
        rate = s[OMEGA] + c.sigma_wheel_omega * rng.standard_normal()
        add("wheel", j, np.array([velocity[0], velocity[1], rate]))
    for j in range(camera_offset_steps, steps + 1 - camera_delay_steps, camera_period_steps):
        s = truth[j]
        position = s[0:2] + c.sigma_camera_p * rng.standard_normal(2)
        yaw = wrap_angle(s[PSI] + c.sigma_camera_psi * rng.standard_normal())
        add("camera", j, np.array([position[0], position[1], yaw]), camera_delay_steps)
    measurements.sort(key=lambda m: (round(m.t_arrival / truth_step), ARRIVAL_ORDER[m.sensor]))
    return SyntheticLog(measurements, truth_step, truth)


def nees(state: np.ndarray, covariance: np.ndarray, truth: np.ndarray) -> float:
    """Normalized estimation error squared, with the yaw error wrapped."""
    error = state - truth
    error[PSI] = wrap_angle(error[PSI])
    return float(error @ np.linalg.solve(covariance, error))
