"""What the world writes before each physics step: the base's prescribed motion and the arm's controls.

The base follows its drive exactly: its pose and velocity go into qpos and qvel, and the force
M a + bias on its rows (M includes the large base armature) makes it accelerate as prescribed
whatever rests on it (see sim.base_drive). The arm's position actuators get the servo's control
for the substep.
"""

from __future__ import annotations

import mujoco
import numpy as np

from mobitasc.jit import choose
from mobitasc.sim._kernels import base_force_kernel, base_state_kernel, step_kernel


def base_state(state, qpos, qvel, acc, qpos_address, dof_address):
    """The base's pose and velocity (rows 0, 1 of ``state``) into qpos and qvel, its acceleration into the qacc-sized acc."""
    qpos[qpos_address] = state[0]
    qvel[dof_address] = state[1]
    acc[dof_address] = state[2]


def step_inputs(state, qpos, qvel, acc, qpos_address, dof_address, ctrl, ctrl_address, rows, k):
    """:func:`base_state`, and row k of the servo's controls into ctrl at ctrl_address."""
    _base_state(state, qpos, qvel, acc, qpos_address, dof_address)
    ctrl[ctrl_address] = rows[k]


def base_force(mass_acc, bias, applied, dof_address):
    """applied = M a + bias on the base's rows."""
    applied[dof_address] = mass_acc[dof_address] + bias[dof_address]


_base_state = choose(base_state_kernel, base_state)
_step_inputs = choose(step_kernel, step_inputs)
_base_force = choose(base_force_kernel, base_force)


class StepInputs:
    """Writes a world's physics-step inputs; the index look-ups and MjData's buffers taken once."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, scene, servo_rows: np.ndarray):
        self.model, self.data = model, data
        self._base_qpos = np.asarray(scene.base_qpos, np.intp)
        self._base_dof = np.asarray(scene.base_dof, np.intp)
        self._ctrl = np.asarray(scene.arm_actuators, np.intp)
        self._base_acc = np.zeros(model.nv)  # the base's acceleration as a full qacc vector
        self._mass_acc = np.zeros(model.nv)
        # MjData's arrays keep their buffers for its lifetime; each attribute read builds a new view.
        self._qpos, self._qvel, self._ctrl_array = data.qpos, data.qvel, data.ctrl
        self._qfrc_applied, self._qfrc_bias = data.qfrc_applied, data.qfrc_bias
        self._servo_rows = servo_rows

    def write(self, state: np.ndarray, substep: int) -> None:
        """The inputs of a physics step: the base state, the servo's controls of ``substep``, the base force."""
        _step_inputs(
            state,
            self._qpos,
            self._qvel,
            self._base_acc,
            self._base_qpos,
            self._base_dof,
            self._ctrl_array,
            self._ctrl,
            self._servo_rows,
            substep,
        )
        # M and the bias are the previous step's.
        mujoco.mj_mulM(self.model, self.data, self._mass_acc, self._base_acc)
        _base_force(self._mass_acc, self._qfrc_bias, self._qfrc_applied, self._base_dof)

    def write_base_state(self, state: np.ndarray) -> None:
        """Only the base's pose, velocity and acceleration (the base force waits for the next step's write)."""
        _base_state(state, self._qpos, self._qvel, self._base_acc, self._base_qpos, self._base_dof)
