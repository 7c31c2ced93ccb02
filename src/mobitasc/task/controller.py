"""The iTaSC control cycle: kinematics -> constraint controllers -> solver, in one function.

Each cycle (:meth:`TaskController.step`):
1. the chain evaluates chi_f, y, A and B at the joint positions q and the estimated chi_u;
2. the constraint controllers turn y (and the measured forces) into yd_dot;
3. the feed-forward adds B chi_u_dot, the motion of the uncertainty coordinates (the base);
4. the solver (any :class:`~mobitasc.solver.Solver`) finds qdot with A qdot = yd_dot + B chi_u_dot,
   using the redundancy for the secondary objectives, within the limits' velocity bounds.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from mobitasc.errors import TaskSpecError
from mobitasc.jit import choose, compiled
from mobitasc.solver.protocol import Solver
from mobitasc.solver.qp import JointLimitQP
from mobitasc.solver.wpinv import Damping, WeightedPseudoInverse
from mobitasc.task.chain import FeatureChain
from mobitasc.task.constraints import Constraint, ConstraintBank
from mobitasc.task.limits import JointPositionLimit, JointVelocityLimit
from mobitasc.task.objectives import Objective
from mobitasc.task.spec import TaskSpec

SOLVERS = ("pseudoinverse", "qp")


def all_finite(*arrays: np.ndarray) -> bool:
    """Every entry of every array is finite (not NaN, not +-inf)."""
    return all(bool(np.isfinite(array).all()) for array in arrays)


def _all_finite_loops(a, b, c):
    for array in (a, b, c):
        for value in array:
            if not math.isfinite(value):
                return False
    return True


all_finite_kernel = compiled(_all_finite_loops)
_finite = choose(all_finite_kernel, all_finite)


class CycleResult(NamedTuple):
    """One control cycle's outcome. Arrays are views into the controller's buffers."""

    qdot: np.ndarray  # controlled joint velocities, rad/s or m/s
    yd_dot: np.ndarray  # modified desired output velocities from the constraint controllers
    b: np.ndarray  # right-hand side yd_dot + B chi_u_dot
    y: np.ndarray  # outputs at the start of the cycle


class TaskController:
    """Runs a :class:`TaskSpec` with switchable constraint controllers and a solver.

    ``solver`` is "pseudoinverse", "qp" (built from the spec's weights) or any object satisfying
    :class:`~mobitasc.solver.Solver`. ``limits`` are the controlled joints' position limits
    (rate ``qp_position_gain``) and velocity limits from the robot; a solver without bounds ignores them.
    """

    def __init__(
        self,
        spec: TaskSpec,
        constraints: dict[str | int, Constraint] | None = None,
        solver: str | Solver = "pseudoinverse",
        damping: Damping = Damping(),
        feedforward: bool = True,
        qp_position_gain: float = 10.0,
    ):
        self.spec = spec
        self.chain = FeatureChain(spec)
        self.constraints = ConstraintBank(spec, constraints)
        self.feedforward = feedforward
        self.objectives: list[Objective] = []
        robot = spec.robot
        controlled = self.chain.controlled
        self.limits = [
            JointPositionLimit(
                robot.position_lower[controlled], robot.position_upper[controlled], gain=qp_position_gain
            ),
            JointVelocityLimit(robot.velocity_limit[controlled]),
        ]
        if solver == "qp":
            self.solver = JointLimitQP(spec.joint_weights, output_weights=spec.output_weights, damping=damping)
        elif solver == "pseudoinverse":
            self.solver = WeightedPseudoInverse(spec.joint_weights, spec.output_weights, damping)
        elif isinstance(solver, Solver):
            self.solver = solver
        else:
            raise TaskSpecError(
                f"solver: unknown solver {solver!r}; allowed: {', '.join(SOLVERS)} or a Solver (solve(A, b, q, qdot_0, limits), softened)"
            )
        self._q_shape = (len(controlled),)
        self._chi_u_shape = (len(spec.uncertain_joints),)
        self._output_shape = (len(spec.outputs),)
        self._b = np.zeros(len(spec.outputs))
        self._feedforward = np.zeros(len(spec.outputs))  # B chi_u_dot
        self._qdot_0 = np.zeros(len(controlled))
        self._nothing = np.zeros(0)  # an argument not given, to the finiteness check

    def add_objective(self, objective: Objective) -> None:
        """Add a null-space objective (see :mod:`mobitasc.task.objectives`) built on ``self.chain``."""
        if not isinstance(objective, Objective):
            raise TaskSpecError(f"objective: {objective!r} is not an Objective (needs velocity() and chain)")
        if objective.chain is not self.chain:
            raise TaskSpecError("objective: must be built on this controller's chain (controller.chain)")
        self.objectives.append(objective)

    def _check(self, name: str, value, shape: tuple[int, ...], what: str) -> None:
        """Raise naming ``name`` unless ``value`` is a finite array of ``shape`` (the slow path of step's checks)."""
        given = np.shape(value)
        if given != shape:
            raise TaskSpecError(f"{name}: expected {shape[0]} {what}, got shape {given}")
        if not np.all(np.isfinite(value)):
            raise TaskSpecError(f"{name}: expected {shape[0]} finite {what}, got {np.asarray(value)!r}")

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

        Raises:
            TaskSpecError: an argument of the wrong size or not finite, or no force while a
                ForceConstraint is on.
        """
        # Shapes in Python, then finiteness in one compiled call (the cycle is ~15 us); the slow
        # path (_check) names the argument at fault.
        q = np.asarray(q)
        if q.shape != self._q_shape:
            self._check("q", q, self._q_shape, "controlled joint positions")
        if chi_u is None:
            if self._chi_u_shape[0]:
                raise TaskSpecError(
                    f"chi_u: expected {self._chi_u_shape[0]} uncertainty coordinates ({', '.join(self.spec.uncertain_joints)}), got None"
                )
        elif getattr(chi_u, "shape", None) != self._chi_u_shape:
            self._check("chi_u", chi_u, self._chi_u_shape, "uncertainty coordinates")
        if chi_u_dot is not None and getattr(chi_u_dot, "shape", None) != self._chi_u_shape:
            self._check("chi_u_dot", chi_u_dot, self._chi_u_shape, "uncertainty coordinate rates")
        if force is None:
            if self.constraints.needs_force:
                raise TaskSpecError("force: expected one force per output, got None while a ForceConstraint is on")
        elif getattr(force, "shape", None) != self._output_shape:
            self._check("force", force, self._output_shape, "forces along the outputs")
        q_full = self.chain.full_configuration(q, chi_u)
        if not _finite(
            q_full, self._nothing if chi_u_dot is None else chi_u_dot, self._nothing if force is None else force
        ):
            for name, value, shape, what in (
                ("q", q, self._q_shape, "controlled joint positions"),
                ("chi_u", chi_u, self._chi_u_shape, "uncertainty coordinates"),
                ("chi_u_dot", chi_u_dot, self._chi_u_shape, "uncertainty coordinate rates"),
                ("force", force, self._output_shape, "forces along the outputs"),
            ):
                if value is not None:
                    self._check(name, value, shape, what)
        state = self.chain.update(q_full)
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
        qdot = self.solver.solve(state.A, b, q, qdot_0, self.limits)
        return CycleResult(qdot, yd_dot, b, state.y)
