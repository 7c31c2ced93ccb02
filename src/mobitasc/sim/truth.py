"""The world's true state, for tests, metrics and logs: never shown to the controller.

:class:`Truth` is the full state at one instant (:meth:`SimWorld.truth`); :func:`log_row` is the
few values an episode logs each period, read without building all of it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mobitasc.jit import choose
from mobitasc.sim._kernels import log_kernel


@dataclasses.dataclass(frozen=True)
class Truth:
    """The world's true state at one instant (never shown to the controller)."""

    time: float
    base_pose: np.ndarray  # (x, y, psi), world
    base_velocity: np.ndarray  # (vx, vy, wz), world
    base_acceleration: np.ndarray  # (ax, ay, alpha), world
    base_twist: np.ndarray  # (vx, vy, wz), body frame
    arm_q: np.ndarray
    arm_qdot: np.ndarray
    arm_setpoint: np.ndarray  # the servo's position setpoint
    tcp: np.ndarray  # 4x4 world pose of the TCP
    plate: np.ndarray  # 4x4 world pose of the plate (F/T) frame
    plate_corner: np.ndarray  # 4x4 world pose of f1
    can_positions: np.ndarray  # (n, 3) centres, world
    can_quaternions: np.ndarray  # (n, 4) w, x, y, z
    can_radii: np.ndarray
    can_heights: np.ndarray
    held_can: int | None
    wrench: np.ndarray  # plate wrench on the sensor without offset and noise, plate frame
    ft_offset: np.ndarray
    imu_bias: np.ndarray  # (ax, ay, wz) bias now
    camera_delay: float  # this episode's processing delay, s


_IDENTITY = np.eye(4)


def pose(xpos: np.ndarray, xmat: np.ndarray) -> np.ndarray:
    """The 4x4 pose of a MuJoCo body (its xpos and flattened xmat)."""
    out = _IDENTITY.copy()  # np.eye is slow for what it does, and truth() makes three a period
    out[:3, :3] = xmat.reshape(3, 3)
    out[:3, 3] = xpos
    return out


def log_row(out, time, wrench, state, tcp, corner, corner_rot_t):
    """The logged truths into out (12): time, the F/T force (3), the base pose (3) and velocity x, y,
    and the TCP in the plate corner frame, R_corner^T (p_tcp - p_corner)."""
    out[0] = time
    out[1:4] = wrench[:3]
    out[4:7] = state[0]
    out[7:9] = state[1, :2]
    out[9:12] = corner_rot_t @ (tcp - corner)
    return out


log_row_step = choose(log_kernel, log_row)
