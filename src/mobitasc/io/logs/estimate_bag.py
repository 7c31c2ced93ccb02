"""Base estimates out as a ROS 2 bag: ``/odom``, ``nav_msgs/Odometry`` with covariance, as robot_localization publishes.

Each estimate is the pose (x, y, yaw) in ``world`` with its 3x3 covariance, and the body twist
(vx, vy, wz) of ``base_link`` with its covariance turned into the body frame (ROS: the twist is in
the child frame). The bag is a new rosbag2 directory in MCAP (:class:`~mobitasc.io.logs.bag.McapLogWriter`).
"""

from __future__ import annotations

import math
import pathlib
from collections.abc import Iterable

import numpy as np

from mobitasc.estimation.filter import BaseState
from mobitasc.estimation.model import OMEGA, PSI
from mobitasc.io.logs.bag import McapLogWriter

_POSE_BLOCK = np.ix_((0, 1, PSI), (0, 1, PSI))  # (x, y, psi) in the estimator's state
_RATE_BLOCK = np.ix_((2, 3, OMEGA), (2, 3, OMEGA))  # (vx, vy, omega), world frame


def write_odometry(writer: McapLogWriter, state: BaseState, t: float | None = None, **frames) -> None:
    """One estimate as an /odom message: the pose, the body twist and their covariances, stamped at
    ``t`` (default the estimate's time); ``frames``: ``frame_id`` and ``child_frame_id``."""
    c, s = math.cos(state.yaw), math.sin(state.yaw)
    vx, vy = state.velocity
    to_body = np.array(((c, s, 0.0), (-s, c, 0.0), (0.0, 0.0, 1.0)))  # world velocity -> body twist
    cov = state.covariance
    writer.write_planar_odometry(
        state.t if t is None else t,
        (*state.position, state.yaw),
        cov[_POSE_BLOCK],
        (c * vx + s * vy, c * vy - s * vx, state.yaw_rate),
        to_body @ cov[_RATE_BLOCK] @ to_body.T,
        **frames,
    )


def write_estimate_bag(path: str | pathlib.Path, states: Iterable[BaseState]) -> None:
    """A new bag at ``path`` with one /odom message per estimate, each written as it comes."""
    with McapLogWriter(pathlib.Path(path)) as writer:
        for state in states:
            write_odometry(writer, state)
