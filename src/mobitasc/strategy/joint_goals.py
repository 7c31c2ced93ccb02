"""Joint goals: the arm joints that put a task's outputs at a goal, solved on the model.

The joint-space moves (RETURN to above the next can, TRANSPORT to above the plate) need a target
configuration. It comes from the task itself (same constraints, limits and null-space objectives;
the place task with the base standing where it is estimated now) iterated on the model from a
start configuration, so that the solution lies in that start's family: qdot of each iteration
integrated over IK_STEP until the positions are within IK_TOLERANCE of the goal, or with the last
configuration when IK_ITERATIONS end first. It runs on its own controllers, built from the same
specification as the live ones, so that solving leaves the live controllers' state as it was.
"""

from __future__ import annotations

import numpy as np

from mobitasc.spatial import wrap_angle
from mobitasc.strategy.config import StrategyConfig
from mobitasc.strategy.tasks import hold_all, pick_controller, place_controller
from mobitasc.task import TaskController

IK_STEP, IK_ITERATIONS, IK_TOLERANCE = 0.01, 2000, 1e-4  # s, -, m: the task iterated on the model


def unwrapped(goal: np.ndarray, start: np.ndarray) -> np.ndarray:
    """The goal's angles moved by whole turns to lie within pi of the start (shortest way)."""
    goal = goal.copy()
    for i in (3, 4, 5):
        goal[i] = start[i] + wrap_angle(goal[i] - start[i])
    return goal


class JointGoals:
    """The pick and place tasks' model IK (module docstring); ``pick_posture`` is the pick task's preferred posture."""

    def __init__(self, robot, strategy: StrategyConfig, pick_posture: np.ndarray):
        self.strategy = strategy
        self.pick = pick_controller(robot, strategy, pick_posture)
        self.place = place_controller(robot, strategy)

    def pick_outputs(self, q: np.ndarray) -> np.ndarray:
        return _outputs(self.pick, q, None)

    def place_outputs(self, q: np.ndarray, chi_u: np.ndarray) -> np.ndarray:
        return _outputs(self.place, q, chi_u)

    def solve_pick(self, goal: np.ndarray, start: np.ndarray) -> np.ndarray:
        """Arm joints that put the pick outputs at ``goal`` (its angles within pi of those at ``start``), solved from ``start``."""
        return self._solve(self.pick, goal, start, None)

    def solve_place(self, goal: np.ndarray, chi_u: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
        """Arm joints that put the place outputs at ``goal`` for the base at ``chi_u``, solved from ``start``
        (default the preferred posture)."""
        q = np.array(self.strategy.posture if start is None else start, dtype=float)
        return self._solve(self.place, unwrapped(goal, self.place_outputs(q, chi_u)), q, chi_u)

    def _solve(
        self, controller: TaskController, goal: np.ndarray, start: np.ndarray, chi_u: np.ndarray | None
    ) -> np.ndarray:
        q = np.array(start, dtype=float)
        hold_all(controller, goal, self.strategy)
        chi_u_dot = None if chi_u is None else np.zeros(3)
        for _ in range(IK_ITERATIONS):
            result = controller.step(q, chi_u, chi_u_dot, None, IK_STEP)
            if np.abs(result.y[:3] - goal[:3]).max() < IK_TOLERANCE:
                break
            q += result.qdot * IK_STEP
        return q


def _outputs(controller: TaskController, q: np.ndarray, chi_u: np.ndarray | None) -> np.ndarray:
    return controller.chain.update(controller.chain.full_configuration(q, chi_u)).y.copy()
