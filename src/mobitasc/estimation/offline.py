"""Offline runs of a recorded log: one estimate per IMU sample, as EST.csv rows (``EST_COLUMNS``).

:func:`estimate_states` runs a whole log through a :class:`~mobitasc.estimation.filter.BaseEstimator`;
:func:`log_start` is the measured start that it and the ``mobitasc estimate`` stream begin from.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Iterable

import numpy as np

from mobitasc.estimation.config import EstimatorConfig
from mobitasc.estimation.filter import BaseEstimator
from mobitasc.estimation.model import CAMERA, PSI, SENSOR_CODES
from mobitasc.estimation.readings import EstimatorStats, normalize_method, seconds_after, usable_reading
from mobitasc.estimation.start import camera_start, measured_start, shift_start
from mobitasc.estimation.state import BaseState, sigma
from mobitasc.interface import Measurement

EST_COLUMNS = ("t", "x", "y", "psi", "vx", "vy", "wz", "sx", "sy", "spsi")


def estimate_row(state: BaseState) -> tuple[float, ...]:
    """One EST.csv row (``EST_COLUMNS``) from an estimate; a negative variance gives a NaN sigma."""
    cov = state.covariance
    return (
        state.t, state.position[0], state.position[1], state.yaw, state.velocity[0], state.velocity[1],
        state.yaw_rate, *(sigma(cov[i, i]) for i in (0, 1, PSI)),
    )  # fmt: skip


def estimate_log(
    measurements: Iterable[Measurement],
    method: str = "replay",
    config: EstimatorConfig = EstimatorConfig(),
    initial_pose=None,
    initial_time: float | None = None,
    stats: EstimatorStats | None = None,
) -> list[tuple[float, ...]]:
    """:func:`estimate_states` as ``EST_COLUMNS`` rows."""
    return [
        estimate_row(state)
        for state in estimate_states(measurements, method, config, initial_pose, initial_time, stats)
    ]


def estimate_states(
    measurements: Iterable[Measurement],
    method: str = "replay",
    config: EstimatorConfig = EstimatorConfig(),
    initial_pose=None,
    initial_time: float | None = None,
    stats: EstimatorStats | None = None,
) -> list[BaseState]:
    """Run a recorded log (in arrival order) and return one estimate per IMU sample.

    Each is the estimate at the IMU sample's arrival time after everything that had arrived by
    then was pushed: what a controller would have had. The filter starts at ``initial_time``
    (default: the earliest capture time), from ``initial_pose`` at rest if given, else from the
    measured start (:func:`log_start`) on the readings up to the log's first usable camera frame,
    carried back to ``initial_time``: the start peeks at that frame. While it
    waits for a new start after a reset, IMU samples get no estimate. With ``method="oracle"``
    every measurement is taken to arrive at its capture time. If ``stats`` is given, it receives
    the run's counters.
    """
    method = normalize_method(method)
    log = list(measurements)
    if method == "oracle":
        # Stable sort: measurements captured together keep their recorded order.
        log = sorted(log, key=lambda m: m.t_capture)
    if not log:
        return []
    if initial_time is None:
        initial_time = min(m.t_capture for m in log)
    if initial_pose is None:
        frame = next((i for i, m in enumerate(log) if m.sensor == "camera" and usable_reading(m.values)), len(log))
        start = log_start(config, log[: frame + 1], initial_time)
        estimator = BaseEstimator(config, method, None, initial_time, initial_state=start)
    else:
        estimator = BaseEstimator(config, method, initial_pose, initial_time)
    states = []
    for m in log:
        estimator.push(m)
        if m.sensor == "imu" and estimator.started:
            states.append(estimator.estimate(m.t_capture if method == "oracle" else m.t_arrival))
    if stats is not None:
        for field in dataclasses.fields(EstimatorStats):
            setattr(stats, field.name, getattr(estimator.stats, field.name))
    return states


def log_start(config: EstimatorConfig, readings: list[Measurement], initial_time) -> tuple[np.ndarray, np.ndarray]:
    """The measured start (:mod:`mobitasc.estimation.start`) on the earliest captured usable camera
    frame of ``readings`` (else the origin with the config's initial uncertainty), from their wheel
    and IMU readings, carried to ``initial_time``. Offline replays (``estimate_states``, the
    ``mobitasc estimate`` stream) give it the readings up to their first usable frame."""
    log = readings
    readings, frame = [], None
    for m in log:
        code = SENSOR_CODES.get(m.sensor)
        try:
            z = [float(v) for v in m.values]
            t = seconds_after(m.t_capture, initial_time)
        except (TypeError, ValueError):
            continue
        if code is None or len(z) != 3 or not (math.isfinite(t) and usable_reading(z)):
            continue
        if code != CAMERA:
            readings.append((t, code, z))
        elif frame is None or t < frame[0]:
            frame = (t, z)
    if frame is None:
        x, P = measured_start(config, 0.0, (0.0, 0.0, 0.0), (config.init_sigma_p, config.init_sigma_psi), readings)
        return x, P
    t_frame, z = frame
    return shift_start(config, *camera_start(config, t_frame, z, readings), -t_frame)
