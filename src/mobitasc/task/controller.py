"""The iTaSC control cycle: kinematics -> constraint controllers -> solver, in one function.

Each cycle (:meth:`TaskController.step`):
1. the chain evaluates chi_f, y, A and B at the joint positions q and the estimated chi_u;
2. the constraint controllers turn y (and the measured forces) into yd_dot;
3. the feed-forward adds B chi_u_dot, the motion of the uncertainty coordinates (the base);
4. the solver finds qdot with A qdot = yd_dot + B chi_u_dot, using the redundancy for the
   secondary objectives.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mobitasc.solver.qp import JointLimitQP
from mobitasc.solver.wpinv import Damping, WeightedPseudoInverse
from mobitasc.task.chain import FeatureChain
from mobitasc.task.constraints import Constraint, ConstraintBank
from mobitasc.task.spec import TaskSpec, TaskSpecError

SOLVERS = ("pseudoinverse", "qp")


class CycleResult(NamedTuple):
    """One control cycle's outcome. Arrays are views into the controller's buffers."""

    qdot: np.ndarray  # controlled joint velocities, rad/s or m/s
    yd_dot: np.ndarray  # modified desired output velocities from the constraint controllers
    b: np.ndarray  # right-hand side yd_dot + B chi_u_dot
    y: np.ndarray  # outputs at the start of the cycle


class TaskController:
    """Runs a :class:`TaskSpec` with switchable constraint controllers and a solver."""

    def __init__(
        self,
        spec: TaskSpec,
        constraints: dict[str | int, Constraint] | None = None,
        solver: str = "pseudoinverse",
        damping: Damping = Damping(),
        feedforward: bool = True,
        qp_position_gain: float = 10.0,
    ):
        if solver not in SOLVERS:
            raise TaskSpecError(f"solver: unknown solver {solver!r}; allowed: {', '.join(SOLVERS)}")
        self.spec = spec
        self.chain = FeatureChain(spec)
        self.constraints = ConstraintBank(spec, constraints)
        self.feedforward = feedforward
        self.objectives: list = []
        self.solver_name = solver
        robot = spec.robot
        controlled = self.chain.controlled
        if solver == "qp":
            self.solver = JointLimitQP(
                spec.joint_weights,
                robot.position_lower[controlled],
                robot.position_upper[controlled],
                robot.velocity_limit[controlled],
                output_weights=spec.output_weights,
                position_gain=qp_position_gain,
                damping=damping,
            )
        else:
            self.solver = WeightedPseudoInverse(spec.joint_weights, spec.output_weights, damping)
        self._b = np.zeros(len(spec.outputs))
        self._feedforward = np.zeros(len(spec.outputs))  # B chi_u_dot
        self._qdot_0 = np.zeros(len(controlled))
        self._no_motion = np.zeros(len(spec.uncertain_joints))

    def add_objective(self, objective) -> None:
        """Add a null-space objective (see :mod:`mobitasc.task.objectives`) built on ``self.chain``."""
        if getattr(objective, "chain", None) is not self.chain:
            raise TaskSpecError("objective: must be built on this controller's chain (controller.chain)")
        self.objectives.append(objective)

    def step(
        self,
        q: np.ndarray,
        chi_u: np.ndarray | None = None,
        chi_u_dot: np.ndarray | None = None,
        force: np.ndarray | None = None,
        dt: float = 0.004,
    ) -> CycleResult:
        """One control cycle.

        Args:
            q: controlled joint positions (spec.controlled_joints order).
            chi_u: uncertainty coordinates (spec.uncertain_joints order), e.g. the estimated base pose.
            chi_u_dot: their rates, for the feed-forward (zero when None).
            force: generalized force on f2 along each output (spec.outputs order), or None.
            dt: control period, s.
        """
        state = self.chain.update(self.chain.full_configuration(q, chi_u))
        yd_dot = self.constraints.update(state.y, force, dt)
        b = self._b
        if self.feedforward and chi_u_dot is not None and state.B.shape[1]:
            np.add(yd_dot, np.dot(state.B, chi_u_dot, out=self._feedforward), out=b)
        else:
            b[:] = yd_dot
        qdot_0 = None
        if self.objectives:
            qdot_0 = self._qdot_0
            qdot_0[:] = 0.0
            for objective in self.objectives:
                qdot_0 += objective.velocity()
        if self.solver_name == "qp":
            qdot = self.solver.solve(state.A, b, q, qdot_0)
        else:
            qdot = self.solver.solve(state.A, b, qdot_0)
        return CycleResult(qdot, yd_dot, b, state.y)
