"""The vacuum gripper: it grips a can whose top face is at the cup, and lets go when overloaded.

Each can has a MuJoCo weld to the tool, off until the gripper takes the can. While the vacuum is
on and nothing is held, the gripper looks at the cup once per control period (:func:`can_at_cup`);
a can there is gripped by switching its weld on at the pose it has now relative to the tool, and
its collisions with the plate are turned off (``HELD_CAN_CONAFFINITY``). A held can whose weld
carries more than ``holding_force_limit`` is dropped, and the gripper stays tripped until the
vacuum is switched off and on again.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np

from mobitasc.errors import SimConfigError
from mobitasc.fields import bounded, check_fields
from mobitasc.jit import choose
from mobitasc.sim._kernels import cup_kernel, weld_force_kernel
from mobitasc.sim.scene import CAN_BITS, HELD_CAN_CONAFFINITY

EQUALITY = int(mujoco.mjtConstraint.mjCNSTR_EQUALITY)
# eq_data of a weld: anchor (0:3), relative pose position (3:6) and quaternion (6:10), torque
# scale (10) and the flag that makes MuJoCo take the relative pose from qpos0 (11).
_RELPOSE_FROM_QPOS0 = 11


@dataclasses.dataclass(frozen=True)
class GripperConfig:
    """The vacuum gripper: it grips a can whose top face is at the cup, and lets go when overloaded."""

    holding_force_limit: float = bounded(
        15.0, 0.0, 500.0, "N", "the weld lets go above this constraint force", low_open=True
    )
    capture_distance: float = bounded(
        0.005, 0.0, 0.05, "m", "cup lip to the can's top face (either side)", low_open=True
    )
    capture_offset: float = bounded(0.012, 0.0, 0.05, "m", "TCP to the can's axis", low_open=True)
    capture_angle: float = bounded(
        0.2, 0.0, 1.5, "rad", "between the tool axis and the can's downward axis", low_open=True
    )

    def __post_init__(self):
        check_fields(self, "gripper", SimConfigError)


def weld_force(efc_type, efc_id, efc_force, n, kind, weld):
    """Norm of the force of constraint ``weld`` (of type ``kind``): its first three rows, the
    translational part (0 when it has no rows, off)."""
    rows = efc_force[:n][(efc_type[:n] == kind) & (efc_id[:n] == weld)][:3]
    return math.sqrt(rows @ rows)


def can_at_cup(xpos, xmat, tcp_body, tool_body, can_bodies, half_heights, limits):
    """The first can whose top face is at the cup (-1 for none); limits: distance, offset, angle.

    Along the can's axis the TCP is within ``distance`` of the top face's centre, off the axis
    within ``offset``, and the tool axis points against the can's axis within ``angle``.
    """
    distance, lateral_limit, angle_limit = limits
    tcp, tool_axis = xpos[tcp_body], xmat[tool_body].reshape(3, 3)[:, 2]
    for index, (body, half_height) in enumerate(zip(can_bodies, half_heights)):
        axis = xmat[body].reshape(3, 3)[:, 2]
        offset = tcp - (xpos[body] + half_height * axis)
        along = offset @ axis
        lateral = np.linalg.norm(offset - along * axis)
        angle = math.acos(min(1.0, max(-1.0, -(tool_axis @ axis))))
        if abs(along) <= distance and lateral <= lateral_limit and angle <= angle_limit:
            return index
    return -1


_weld_force = choose(weld_force_kernel, weld_force)
_can_at_cup = choose(cup_kernel, can_at_cup)


class VacuumGripper:
    """The gripper of one world: its switch, the can it holds and its events (time, text)."""

    def __init__(self, config: GripperConfig, model: mujoco.MjModel, data: mujoco.MjData, scene):
        self.config, self.model, self.data, self.scene = config, model, data, scene
        self._xpos, self._xmat = data.xpos, data.xmat  # MjData's buffers; each attribute read builds a view
        self._can_bodies = np.array(scene.can_body)
        self._half_heights = np.array([0.5 * c.height for c in scene.cans])
        self._capture_limits = np.array([config.capture_distance, config.capture_offset, config.capture_angle])
        self.reset()
        # Both kernels run first when the gripper is switched on and when it first holds a can;
        # their first call loads the compiled code (milliseconds): here, not in the middle of a
        # real-time episode (the EGM link). Both only read the state.
        self.can_at_cup()
        _weld_force(data.efc_type, data.efc_id, data.efc_force, data.nefc, EQUALITY, 0)

    def reset(self) -> None:
        self.on = False
        self.tripped = False  # released by overload: needs an off/on to grip again
        self.held_can: int | None = None
        self.events: list[tuple[float, str]] = []

    def switch(self, on: bool, time: float) -> None:
        if not on:
            if self.held_can is not None:
                self._release("released", time)
            self.tripped = False
        self.on = on

    def update(self, time: float) -> None:
        """Once per control period, positions current: drop an overloaded can, or grip one at the cup."""
        if not self.on:
            return
        if self.held_can is not None:
            force = self.holding_force()
            if force > self.config.holding_force_limit:
                self._release(f"overload {force:.1f} N dropped", time)
                self.tripped = True
            return
        if not self.tripped:
            can = self.can_at_cup()
            if can is not None:
                self._attach(can, time)

    def holding_force(self) -> float:
        """Norm of the weld's constraint force on the held can (N), 0 when nothing is held."""
        if self.held_can is None:
            return 0.0
        d = self.data
        return _weld_force(d.efc_type, d.efc_id, d.efc_force, d.nefc, EQUALITY, self.scene.can_weld[self.held_can])

    def can_at_cup(self) -> int | None:
        """The first can whose top face is at the cup (the capture limits), None for none."""
        scene = self.scene
        index = _can_at_cup(
            self._xpos,
            self._xmat,
            scene.tcp_body,
            scene.tool_body,
            self._can_bodies,
            self._half_heights,
            self._capture_limits,
        )
        return None if index < 0 else index

    def _release(self, why: str, time: float) -> None:
        scene = self.scene
        self.data.eq_active[scene.can_weld[self.held_can]] = 0
        self.model.geom_conaffinity[scene.can_geom[self.held_can]] = CAN_BITS[1]
        self.events.append((time, f"{why} can {self.held_can}"))
        self.held_can = None

    def _attach(self, index: int, time: float) -> None:
        m, d, scene = self.model, self.data, self.scene
        can, tool = scene.can_body[index], scene.tool_body
        rot_can = d.xmat[can].reshape(3, 3)
        weld = scene.can_weld[index]
        # The weld holds the pose the can has now relative to the tool (tool pose in the can frame).
        m.eq_data[weld, 3:6] = rot_can.T @ (d.xpos[tool] - d.xpos[can])
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, (rot_can.T @ d.xmat[tool].reshape(3, 3)).ravel())
        m.eq_data[weld, 6:10] = quat
        m.eq_data[weld, _RELPOSE_FROM_QPOS0] = 0.0
        d.eq_active[weld] = 1
        m.geom_conaffinity[scene.can_geom[index]] = HELD_CAN_CONAFFINITY
        self.held_can = index
        self.events.append((time, f"gripped can {index}"))
