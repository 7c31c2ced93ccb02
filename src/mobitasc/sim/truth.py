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


class TruthReader:
    """Reads a world's :class:`Truth` and log rows; MjData's views and the scene's look-ups taken once."""

    def __init__(self, world):
        self.world = world
        d, scene = world.data, world.scene
        self._xpos, self._xmat, self._xquat = d.xpos, d.xmat, d.xquat
        self._can_bodies = np.array(scene.can_body)
        self._can_radii = np.array([c.radius for c in scene.cans])
        self._can_heights = np.array([c.height for c in scene.cans])
        self._tcp, self._plate = scene.tcp_body, scene.plate_body
        self._corner = scene.link_body["plate_corner"]
        # log_row's inputs: the TCP's and the plate corner's positions, the corner's rotation transposed.
        self._tcp_position = self._xpos[self._tcp]
        self._corner_position = self._xpos[self._corner]
        self._corner_rot_t = self._xmat[self._corner].reshape(3, 3).T

    def read(self) -> Truth:
        world, xpos, xmat = self.world, self._xpos, self._xmat
        state = world.drive.state.copy()
        return Truth(
            time=world.time,
            base_pose=state[0],
            base_velocity=state[1],
            base_acceleration=state[2],
            base_twist=world.drive.body_twist(),
            arm_q=world.data.qpos[world._aq].copy(),
            arm_qdot=world.data.qvel[world._ad].copy(),
            arm_setpoint=world.servo.setpoint.copy(),
            tcp=pose(xpos[self._tcp], xmat[self._tcp]),
            plate=pose(xpos[self._plate], xmat[self._plate]),
            plate_corner=pose(xpos[self._corner], xmat[self._corner]),
            can_positions=xpos[self._can_bodies],
            can_quaternions=self._xquat[self._can_bodies],
            can_radii=self._can_radii.copy(),
            can_heights=self._can_heights.copy(),
            held_can=world.held_can,
            wrench=world.true_wrench.copy(),
            ft_offset=world.ft.offset.copy(),
            imu_bias=world.imu.bias.copy(),
            camera_delay=world.camera.delay,
        )

    def log_row(self, out: np.ndarray) -> np.ndarray:
        world = self.world
        return log_row_step(
            out,
            world.time,
            world.true_wrench,
            world.drive.state,
            self._tcp_position,
            self._corner_position,
            self._corner_rot_t,
        )
