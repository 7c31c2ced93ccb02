"""A QP variant of the solver (daqp) that adds joint position and velocity limits.

    minimize    1/2 |qdot - qdot_0|^2_W
    subject to  A qdot = b                       (outputs: hard constraints)
                lower <= qdot <= upper           (joint limits)

with upper = min(v_max, k (q_max - q)), lower = max(-v_max, k (q_min - q)): a joint approaches its
position limit no faster than exponentially with rate k (1/s). Without active limits the solution
is the weighted pseudoinverse's, qdot_0 + A# (b - A qdot_0). When the outputs cannot all be met
within the limits, the outputs become soft: a second QP over (qdot, s) with A qdot - s = b and
the slack s weighted by slack_weight * Wy, so the limits always hold. Near a singularity (the
pseudoinverse's variable damping, :class:`Damping`, is on) the outputs are soft too, with the
slack weighted by Wy / lambda^2: the damped least-squares solution, within the limits.
"""

from __future__ import annotations

import math

import daqp
import numpy as np

from mobitasc._kernels import active_bounds_kernel, joint_limit_bounds_kernel, joint_limit_qp_kernel, joint_limit_qp_work_size
from mobitasc.solver.wpinv import Damping, WeightedPseudoInverse
from mobitasc.task.spec import TaskSpecError

_EQUALITY = 5
_UNBOUNDED = 1e30


class JointLimitQP:
    """Joint velocities for A qdot = b under joint position and velocity limits."""

    def __init__(
        self,
        joint_weights,
        position_lower,
        position_upper,
        velocity_limit,
        output_weights=None,
        position_gain: float = 10.0,
        slack_weight: float = 1e4,
        damping: Damping = Damping(),
    ):
        # The damping near singularities is the pseudoinverse's (computed by this solver's kernel);
        # it also checks the joint and output weights.
        weights = WeightedPseudoInverse(joint_weights, output_weights, damping)
        self.joint_weights = weights.joint_weights
        self.damping = damping
        n = self.joint_weights.size
        self.position_lower = np.asarray(position_lower, dtype=float)
        self.position_upper = np.asarray(position_upper, dtype=float)
        self.velocity_limit = np.asarray(velocity_limit, dtype=float)
        for field in ("position_lower", "position_upper", "velocity_limit"):
            if getattr(self, field).shape != (n,):
                raise TaskSpecError(f"{field}: expected {n} values (one per controlled joint), got {getattr(self, field).shape}")
        if np.any(self.velocity_limit <= 0):
            raise TaskSpecError(f"velocity_limit: every limit must be > 0, got {self.velocity_limit}")
        if np.any(self.position_lower >= self.position_upper):
            raise TaskSpecError("position_lower: every lower limit must be below its upper limit")
        if not (math.isfinite(position_gain) and position_gain > 0):
            raise TaskSpecError(f"position_gain: {position_gain!r} must be finite and > 0 (1/s)")
        if not (math.isfinite(slack_weight) and slack_weight > 0):
            raise TaskSpecError(f"slack_weight: {slack_weight!r} must be finite and > 0")
        self.output_weights = None if output_weights is None else np.asarray(output_weights, dtype=float)
        self.position_gain = position_gain
        self.slack_weight = slack_weight
        self.hessian = np.diag(self.joint_weights)
        self._limits = np.array([self.position_lower, self.position_upper, self.velocity_limit, self.joint_weights, weights.inverse_weights])
        self.sigma = math.inf  # the pseudoinverse's estimated smallest singular value at the last solve
        self.damping_squared = 0.0  # and its lambda^2: > 0 makes the outputs soft
        self.softened = False  # the last solve had to relax the outputs
        self.active = np.zeros(n, dtype=bool)  # joints at a bound in the last solution (overwritten by each solve)
        self._f = np.zeros(n)
        self._shape = None

    def _buffers(self, m: int):
        if self._shape == m:
            return
        n = self.joint_weights.size
        # Bounds then b: daqp's constraint vectors, whose first n entries are the joint bounds.
        self._upper = np.zeros(n + m)
        self._lower = np.zeros(n + m)
        self._joint_upper = self._upper[:n]
        self._joint_lower = self._lower[:n]
        self._sense = np.r_[np.zeros(n, dtype=np.int32), np.full(m, _EQUALITY, dtype=np.int32)]
        output_weights = np.ones(m) if self.output_weights is None else self.output_weights
        if output_weights.size != m:
            raise TaskSpecError(f"A: has {m} rows, the solver has {output_weights.size} output weights")
        self._output_weights = output_weights
        self._damping_diag = 1.0 / output_weights
        self._work = np.zeros(joint_limit_qp_work_size(m, n))
        self._soft_hessian = np.diag(np.r_[self.joint_weights, self.slack_weight * output_weights])
        self._soft_upper = np.zeros(2 * (n + m) - n)
        self._soft_lower = np.zeros(2 * (n + m) - n)
        self._soft_upper[n : n + m] = _UNBOUNDED
        self._soft_lower[n : n + m] = -_UNBOUNDED
        self._soft_sense = np.r_[np.zeros(n + m, dtype=np.int32), np.full(m, _EQUALITY, dtype=np.int32)]
        self._soft_a = np.zeros((m, n + m))
        self._soft_a[:, n:] = -np.eye(m)
        self._soft_f = np.zeros(n + m)
        self._shape = m

    def bounds(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Velocity bounds at configuration q (controlled joints)."""
        # Outside a limit the bounds cross: the kernel then only allows motion back inside.
        q = np.asarray(q, dtype=float)
        if q.shape != self.position_lower.shape:
            raise TaskSpecError(f"q: expected {self.position_lower.size} joint positions, got shape {q.shape}")
        lower, upper = np.empty(q.size), np.empty(q.size)
        joint_limit_bounds_kernel(q, self.position_lower, self.position_upper, self.velocity_limit, self.position_gain, lower, upper)
        return lower, upper

    def solve(self, A: np.ndarray, b: np.ndarray, q: np.ndarray, qdot_0: np.ndarray | None = None) -> np.ndarray:
        m, n = A.shape
        if n != self.joint_weights.size:
            raise TaskSpecError(f"A: has {n} columns, the solver has {self.joint_weights.size} joints")
        q = np.asarray(q, dtype=float)
        if q.shape != (n,) or b.shape != (m,):
            # The kernel does not check sizes.
            raise TaskSpecError(f"q, b: expected {n} joint positions and {m} right-hand sides, got shapes {q.shape}, {b.shape}")
        self._buffers(m)
        f, lower, upper = self._f, self._joint_lower, self._joint_upper
        damping = self.damping
        sigma, damping_squared, inside = joint_limit_qp_kernel(
            q, self._limits, self.position_gain, A, b, f if qdot_0 is None else qdot_0, qdot_0 is not None,
            damping.threshold, damping.max_damping, self._damping_diag, self._work, self._lower, self._upper, f,
        )
        if sigma < 0.0:
            raise np.linalg.LinAlgError("A W^-1 A' is singular and damping is off (threshold 0)")
        self.sigma, self.damping_squared = sigma, damping_squared
        if damping_squared == 0.0 and inside:
            # The equality-constrained optimum meets every bound, so it is the QP's optimum (the
            # problem is strictly convex): no active set to search, daqp is not needed.
            self.softened = False
            self.active[:] = False
            return self._work[-n:].copy()
        exitflag = -1
        if damping_squared == 0.0:
            x, _, exitflag, _ = daqp.solve(self.hessian, f, A, self._upper, self._lower, self._sense)
        self.softened = exitflag < 0
        if self.softened:
            slack = self.slack_weight if damping_squared == 0.0 else 1.0 / damping_squared
            diagonal = np.einsum("ii->i", self._soft_hessian)
            diagonal[n:] = slack * self._output_weights
            self._soft_a[:, :n] = A
            self._soft_f[:n] = f
            self._soft_upper[:n], self._soft_upper[n + m :] = upper, b
            self._soft_lower[:n], self._soft_lower[n + m :] = lower, b
            x, _, exitflag, _ = daqp.solve(self._soft_hessian, self._soft_f, self._soft_a, self._soft_upper, self._soft_lower, self._soft_sense)
            if exitflag < 0:
                raise RuntimeError(f"joint-limit QP with soft outputs failed (daqp exit flag {exitflag})")
            x = x[:n]
        active_bounds_kernel(x, lower, upper, self.active)
        return x
