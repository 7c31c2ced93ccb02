"""The strategy's two task specifications and their controllers, and the constraints that hold a pose.

Picking: the TCP relative to the arm's base frame (the stand does not move). Placing: the TCP
relative to the plate corner f1, with the base pose as uncertainty coordinate (the shelf moves);
its null space keeps the elbow above the plate, pulls towards the preferred posture and, if
asked, climbs the manipulability. The live controllers and the joint-goal solver's
(:mod:`mobitasc.strategy.joint_goals`) are built here alike, so that both run the same task.
"""

from __future__ import annotations

import numpy as np

from mobitasc.robots import ARM_JOINTS
from mobitasc.strategy.config import StrategyConfig
from mobitasc.task import ImpedanceConstraint, PIConstraint, TaskController, TaskSpec
from mobitasc.task.objectives import Manipulability, PlaneClearance, PreferredPosture
from mobitasc.task.presets import shelf_corner_task


def pick_controller(robot, strategy: StrategyConfig, posture: np.ndarray) -> TaskController:
    """The pick task, its null space pulled towards ``posture``: without that pull the far cans drive
    the elbow into its limit, and the transport gets stuck there."""
    controller = TaskController(
        TaskSpec(robot, o1="yumi_body", f1="yumi_body", o2="link_7_l", f2="tcp_l", controlled_joints=ARM_JOINTS),
        solver="qp",
    )
    controller.add_objective(PreferredPosture(controller.chain, posture, strategy.posture_gain))
    return controller


def place_controller(robot, strategy: StrategyConfig) -> TaskController:
    controller = TaskController(shelf_corner_task(robot), solver="qp")
    controller.add_objective(
        PlaneClearance(
            controller.chain,
            "elbow_l",
            "plate",
            point=[0.0, 0.0, strategy.elbow_clearance],
            normal=[0, 0, 1],
            min_distance=0.0,
            gain=2.0,
        )
    )
    controller.add_objective(PreferredPosture(controller.chain, strategy.posture, strategy.posture_gain))
    if strategy.manipulability_gain > 0:
        controller.add_objective(Manipulability(controller.chain, "tcp_l", strategy.manipulability_gain))
    return controller


def impedance(strategy: StrategyConfig, reference: float | None = None, rate: float = 0.0) -> ImpedanceConstraint:
    s = strategy
    return ImpedanceConstraint(
        M=s.impedance_mass, D=s.impedance_damping, K=s.impedance_stiffness, reference=reference, reference_rate=rate
    )


def rotation(strategy: StrategyConfig, reference: float | None = None) -> PIConstraint:
    return PIConstraint(kp=strategy.rotation_kp, ki=strategy.rotation_ki, reference=reference)


def hold_all(controller: TaskController, references, strategy: StrategyConfig) -> None:
    """Every output held at its reference: impedances on the positions, PI on the angles."""
    for name, value in zip(controller.spec.outputs, references):
        controller.constraints.set(
            name, impedance(strategy, value) if name in ("x", "y", "z") else rotation(strategy, value)
        )
