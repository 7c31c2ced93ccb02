"""What the estimator answers: the estimate at a time (:class:`BaseState`), and its sigmas."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class BaseState(NamedTuple):
    """The estimate at time t (world frame, SI units, yaw wrapped to (-pi, pi])."""

    t: float
    position: np.ndarray  # (2,) m
    yaw: float  # rad
    velocity: np.ndarray  # (2,) m/s, world frame
    yaw_rate: float  # rad/s
    acceleration: np.ndarray  # (2,) m/s^2, world frame
    covariance: np.ndarray  # (11, 11), in the model's state order
    state: np.ndarray  # (11,) the full state (p, v, a, b_a, psi, omega, b_omega)


def sigma(variance: float) -> float:
    """The standard deviation of a variance; NaN for a negative one (a broken filter, said by the writers)."""
    return math.sqrt(variance) if variance >= 0.0 else math.nan
