"""A QP variant of the solver (daqp) that keeps the joint velocities within the limits' bounds.

    minimize    1/2 |qdot - qdot_0|^2_W
    subject to  A qdot = b                       (outputs: hard constraints)
                lower <= qdot <= upper           (the intersection of the limits' bounds)

e.g. with :mod:`mobitasc.task.limits`' joint position and velocity limits,
upper = min(v_max, k (q_max - q)), lower = max(-v_max, k (q_min - q)): a joint approaches its
position limit no faster than exponentially with rate k (1/s). Bounds that cross (a joint outside
its position limit) are swapped, so the joint may only move back inside. Without active bounds
the solution is the weighted pseudoinverse's, qdot_0 + A# (b - A qdot_0). When the outputs cannot
all be met within the bounds, the outputs become soft: a second QP over (qdot, s) with
A qdot - s = b and the slack s weighted by slack_weight * Wy, so the bounds always hold. Near a
singularity (the pseudoinverse's variable damping, :class:`Damping`, is on) the outputs are soft
too, with the slack weighted by Wy / lambda^2: the damped least-squares solution, within the bounds.
"""

from __future__ import annotations

import math

import daqp
import numpy as np

from mobitasc.errors import SolverError
from mobitasc.jit import choose, compiled
from mobitasc.solver.wpinv import Damping, WeightedPseudoInverse, damped_pseudoinverse, pseudoinverse_kernel

_EQUALITY = 5
_UNBOUNDED = 1e30
_W, _W_INVERSE = 0, 1  # rows of the kernel's weight table: diag(W), diag(W^-1)


def tighten_bounds(lower: np.ndarray, upper: np.ndarray, limit_lower: np.ndarray, limit_upper: np.ndarray) -> None:
    """lower = max(lower, limit_lower), upper = min(upper, limit_upper): one more limit kept."""
    np.maximum(lower, limit_lower, out=lower)
    np.minimum(upper, limit_upper, out=upper)


def _tighten_bounds_loops(lower, upper, limit_lower, limit_upper):
    for i in range(lower.size):
        lower[i] = max(lower[i], limit_lower[i])
        upper[i] = min(upper[i], limit_upper[i])


tighten_bounds_kernel = compiled(_tighten_bounds_loops)
_tighten = choose(tighten_bounds_kernel, tighten_bounds)


def intersect_bounds(limits, q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> None:
    """lower, upper = the tightest of every limit's velocity bounds at q (unbounded without limits)."""
    if not limits:
        lower.fill(-_UNBOUNDED)
        upper.fill(_UNBOUNDED)
        return
    first = limits[0].bounds(q)
    lower[:], upper[:] = first.lower, first.upper
    for limit in limits[1:]:
        bounds = limit.bounds(q)
        _tighten(lower, upper, bounds.lower, bounds.upper)


def bound_tolerance(upper):
    """How near a joint velocity bound a solution counts as at it: 1e-9 (1 + |upper|)."""
    return 1e-9 * (1.0 + abs(upper))


def work_layout(m: int, n: int) -> tuple[int, int, int, int, int]:
    """Where the QP kernel's scratch holds A W^-1 (m x n, from 0), A W^-1 A' (m x m), its Cholesky
    factor (m x m), the right-hand side (m) and the pseudoinverse's qdot (n): their starts from the
    second on, and the total length."""
    gram = m * n
    cholesky = gram + m * m
    rhs = cholesky + m * m
    qdot = rhs + m
    return gram, cholesky, rhs, qdot, qdot + n


def _work_views(work, m, n):
    gram, cholesky, rhs, qdot, end = work_layout(m, n)
    return (
        work[:gram].reshape((m, n)),
        work[gram:cholesky].reshape((m, m)),
        work[cholesky:rhs].reshape((m, m)),
        work[rhs:qdot],
        work[qdot:end],
    )


def joint_limit_qp_data(weights, A, b, qdot_0, use_qdot_0, threshold, max_damping, damping_diag, work, lower, upper, f):
    """The QP's data in place and the damping it needs.

    ``lower``, ``upper`` (n + m) hold the joint bounds in their first n entries (crossed ones are
    swapped here); b is written after them (daqp's equality rows), and f = -W qdot_0. ``weights``
    holds diag(W) and diag(W^-1) as rows. Returns damped_pseudoinverse's (sigma, lambda^2) for A, b
    and whether its solution (in ``work``, see :func:`work_layout`) lies inside every joint bound
    by more than :func:`bound_tolerance`.
    """
    m, n = A.shape
    joint_lower, joint_upper = np.minimum(lower[:n], upper[:n]), np.maximum(upper[:n], lower[:n])
    lower[:n], upper[:n] = joint_lower, joint_upper
    lower[n:], upper[n:] = b, b
    f[:] = -weights[_W] * qdot_0 if use_qdot_0 else 0.0
    aw, gram, cholesky, rhs, qdot = _work_views(work, m, n)
    sigma, damping_squared = damped_pseudoinverse(
        A,
        b,
        weights[_W_INVERSE],
        qdot_0,
        use_qdot_0,
        threshold,
        max_damping,
        damping_diag,
        aw,
        gram,
        cholesky,
        rhs,
        qdot,
    )
    tolerance = bound_tolerance(joint_upper)
    inside = sigma > 0.0 and bool(np.all((joint_lower + tolerance < qdot) & (qdot < joint_upper - tolerance)))
    return sigma, damping_squared, inside


def active_bounds(x, lower, upper, active):
    """active[i]: x[i] within bound_tolerance of either bound, for each of the active.size joints."""
    n = active.size
    tolerance = bound_tolerance(upper[:n])
    active[:] = (x[:n] >= upper[:n] - tolerance) | (x[:n] <= lower[:n] + tolerance)


_bound_tolerance_kernel = compiled(bound_tolerance)
_work_layout_kernel = compiled(work_layout)


def _joint_limit_qp_loops(
    weights, A, b, qdot_0, use_qdot_0, threshold, max_damping, damping_diag, work, lower, upper, f
):
    """joint_limit_qp_data in scalar loops, one compiled call."""
    m, n = A.shape
    for i in range(n):
        low, high = lower[i], upper[i]
        lower[i] = min(low, high)
        upper[i] = max(high, low)
    for i in range(m):
        lower[n + i] = b[i]
        upper[n + i] = b[i]
    joint_weights = weights[_W]
    for i in range(n):
        f[i] = -joint_weights[i] * qdot_0[i] if use_qdot_0 else 0.0
    gram_start, cholesky_start, rhs_start, qdot_start, end = _work_layout_kernel(m, n)
    qdot = work[qdot_start:end]
    sigma, damping_squared = pseudoinverse_kernel(
        A,
        b,
        weights[_W_INVERSE],
        qdot_0,
        use_qdot_0,
        threshold,
        max_damping,
        damping_diag,
        work[:gram_start].reshape((m, n)),
        work[gram_start:cholesky_start].reshape((m, m)),
        work[cholesky_start:rhs_start].reshape((m, m)),
        work[rhs_start:qdot_start],
        qdot,
    )
    inside = sigma > 0.0
    for i in range(n):
        tolerance = _bound_tolerance_kernel(upper[i])
        if not (lower[i] + tolerance < qdot[i] < upper[i] - tolerance):
            inside = False
    return sigma, damping_squared, inside


def _active_bounds_loops(x, lower, upper, active):
    """active_bounds in scalar loops."""
    for i in range(active.size):
        tolerance = _bound_tolerance_kernel(upper[i])
        active[i] = x[i] >= upper[i] - tolerance or x[i] <= lower[i] + tolerance


joint_limit_qp_kernel = compiled(_joint_limit_qp_loops)
active_bounds_kernel = compiled(_active_bounds_loops)
_qp_data = choose(joint_limit_qp_kernel, joint_limit_qp_data)
_active = choose(active_bounds_kernel, active_bounds)


class JointLimitQP:
    """Joint velocities for A qdot = b within the velocity bounds of the limits given to :meth:`solve`."""

    def __init__(self, joint_weights, output_weights=None, slack_weight: float = 1e4, damping: Damping = Damping()):
        # The damping near singularities is the pseudoinverse's (computed by this solver's kernel);
        # it also checks the joint and output weights.
        weights = WeightedPseudoInverse(joint_weights, output_weights, damping)
        self.joint_weights = weights.joint_weights
        self.damping = damping
        n = self.joint_weights.size
        if not (math.isfinite(slack_weight) and slack_weight > 0):
            raise SolverError(f"slack_weight: {slack_weight!r} must be finite and > 0")
        self.output_weights = None if output_weights is None else np.asarray(output_weights, dtype=float)
        self.slack_weight = slack_weight
        self.hessian = np.diag(self.joint_weights)
        self._weights = np.array([self.joint_weights, weights.inverse_weights])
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
            raise SolverError(f"A: has {m} rows, the solver has {output_weights.size} output weights")
        self._output_weights = output_weights
        self._damping_diag = 1.0 / output_weights
        self._work = np.zeros(work_layout(m, n)[-1])
        self._pseudoinverse_qdot = _work_views(self._work, m, n)[-1]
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

    def bounds(self, q: np.ndarray, limits) -> tuple[np.ndarray, np.ndarray]:
        """The velocity bounds the QP keeps at configuration q (controlled joints) under ``limits``."""
        q = np.asarray(q, dtype=float)
        if q.shape != self.joint_weights.shape:
            raise SolverError(f"q: expected {self.joint_weights.size} joint positions, got shape {q.shape}")
        lower, upper = np.empty(q.size), np.empty(q.size)
        intersect_bounds(limits, q, lower, upper)
        return np.minimum(lower, upper), np.maximum(upper, lower)

    def solve(
        self, A: np.ndarray, b: np.ndarray, q: np.ndarray, qdot_0: np.ndarray | None = None, limits=None
    ) -> np.ndarray:
        m, n = A.shape
        if n != self.joint_weights.size:
            raise SolverError(f"A: has {n} columns, the solver has {self.joint_weights.size} joints")
        q = np.asarray(q, dtype=float)
        if q.shape != (n,) or b.shape != (m,):
            # The kernel does not check sizes.
            raise SolverError(
                f"q, b: expected {n} joint positions and {m} right-hand sides, got shapes {q.shape}, {b.shape}"
            )
        self._buffers(m)
        f, lower, upper = self._f, self._joint_lower, self._joint_upper
        intersect_bounds(limits, q, lower, upper)
        damping = self.damping
        sigma, damping_squared, inside = _qp_data(
            self._weights,
            A,
            b,
            f if qdot_0 is None else qdot_0,
            qdot_0 is not None,
            damping.threshold,
            damping.max_damping,
            self._damping_diag,
            self._work,
            self._lower,
            self._upper,
            f,
        )
        if sigma < 0.0:
            raise np.linalg.LinAlgError("A W^-1 A' is singular and damping is off (threshold 0)")
        self.sigma, self.damping_squared = sigma, damping_squared
        if damping_squared == 0.0 and inside:
            # The equality-constrained optimum meets every bound, so it is the QP's optimum (the
            # problem is strictly convex): no active set to search, daqp is not needed.
            self.softened = False
            self.active[:] = False
            return self._pseudoinverse_qdot.copy()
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
            x, _, exitflag, _ = daqp.solve(
                self._soft_hessian, self._soft_f, self._soft_a, self._soft_upper, self._soft_lower, self._soft_sense
            )
            if exitflag < 0:
                raise RuntimeError(f"joint-limit QP with soft outputs failed (daqp exit flag {exitflag})")
            x = x[:n]
        _active(x, lower, upper, self.active)
        return x
