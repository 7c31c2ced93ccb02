"""The weighted pseudoinverse with variable damping (paper eq. 4).

Solves min qdot' W qdot subject to A qdot = b, whose solution is
qdot = A# b with A# = W^-1 A' (A W^-1 A')^-1, and with a secondary joint velocity qdot_0 projected
into the null space: qdot = qdot_0 + A# (b - A qdot_0) = A# b + (I - A# A) qdot_0.

Near a singularity A W^-1 A' loses rank and qdot grows without bound. The solver then switches to
the damped least-squares solution of min |A qdot - b|^2_{Wy} + lambda^2 |qdot|^2_W, i.e.
(A W^-1 A' + lambda^2 Wy^-1) in place of A W^-1 A', with a damping that grows smoothly from zero as
the smallest singular value sigma of A W^-1/2 falls below a threshold (Nakamura's variable damping):
lambda^2 = lambda_max^2 (1 - (sigma / threshold)^2). sigma is estimated from the Cholesky factor as
1/sqrt(trace((A W^-1 A')^-1)), a lower bound within a factor sqrt(m) of the true one, from the
Cholesky factor: no SVD on the hot path. :func:`damped_pseudoinverse` states it in numpy; the kernel
beside it, which runs, does the same in scalar loops (:mod:`mobitasc.jit`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mobitasc.errors import SolverError
from mobitasc.jit import choose, compiled


def damped_pseudoinverse(
    A, b, inverse_weights, qdot_0, use_qdot_0, threshold, max_damping, damping_diag, aw, gram, lower, rhs, qdot
):
    """qdot = qdot_0 + W^-1 A' (A W^-1 A' + lambda^2 Wy^-1)^-1 (b - A qdot_0) into ``qdot``.

    ``inverse_weights`` is diag(W^-1), ``damping_diag`` diag(Wy^-1); aw, gram, lower and rhs are
    scratch (m x n, m x m, m x m, m). Returns (sigma, lambda^2), or (-1, -1) when the system is
    singular with damping off.
    """
    aw[:] = A * inverse_weights  # A W^-1
    gram[:] = aw @ A.T  # A W^-1 A'
    rhs[:] = b - A @ qdot_0 if use_qdot_0 else b
    sigma = 0.0
    if _positive_definite(gram):
        sigma = 1.0 / math.sqrt(np.trace(np.linalg.inv(gram)))  # <= the smallest singular value of A W^-1/2
    damping_squared = 0.0
    if sigma < threshold:
        damping_squared = max_damping**2 * (1.0 - (sigma / threshold) ** 2)
        gram += damping_squared * np.diag(damping_diag)
        if not _positive_definite(gram):
            return -1.0, -1.0
    elif sigma == 0.0:
        return -1.0, -1.0
    rhs[:] = np.linalg.solve(gram, rhs)
    qdot[:] = aw.T @ rhs + (qdot_0 if use_qdot_0 else 0.0)
    return sigma, damping_squared


def _positive_definite(matrix) -> bool:
    if not np.all(np.isfinite(matrix)):
        return False
    try:
        np.linalg.cholesky(matrix)
    except np.linalg.LinAlgError:
        return False
    return True


def _cholesky_loops(gram, lower):
    """Lower Cholesky factor of a symmetric matrix into ``lower``; False if not positive definite."""
    m = gram.shape[0]
    for j in range(m):
        s = gram[j, j]
        for k in range(j):
            s -= lower[j, k] * lower[j, k]
        if s <= 0.0 or not math.isfinite(s):
            return False
        ljj = math.sqrt(s)
        lower[j, j] = ljj
        for i in range(j + 1, m):
            s = gram[i, j]
            for k in range(j):
                s -= lower[i, k] * lower[j, k]
            lower[i, j] = s / ljj
        for i in range(j):
            lower[i, j] = 0.0
    return True


def _pseudoinverse_loops(
    A, b, inverse_weights, qdot_0, use_qdot_0, threshold, max_damping, damping_diag, aw, gram, lower, rhs, qdot
):
    """damped_pseudoinverse in scalar loops, one compiled call (the arithmetic that runs)."""
    m, n = A.shape
    for i in range(m):
        for j in range(n):
            aw[i, j] = A[i, j] * inverse_weights[j]
    for i in range(m):
        for j in range(i + 1):
            s = 0.0
            for k in range(n):
                s += aw[i, k] * A[j, k]
            gram[i, j] = s
            gram[j, i] = s
        r = b[i]
        if use_qdot_0:
            for k in range(n):
                r -= A[i, k] * qdot_0[k]
        rhs[i] = r
    sigma = 0.0
    if _cholesky_kernel(gram, lower):
        # trace((L L')^-1) = |L^-1|_F^2, column by column of L^-1 by forward substitution.
        trace = 0.0
        column = np.empty(m)
        for c in range(m):
            for i in range(m):
                s = 1.0 if i == c else 0.0
                for k in range(c, i):
                    s -= lower[i, k] * column[k]
                column[i] = s / lower[i, i] if i >= c else 0.0
                if i >= c:
                    trace += column[i] * column[i]
        sigma = 1.0 / math.sqrt(trace)
    damping_squared = 0.0
    if sigma < threshold:
        ratio = sigma / threshold
        damping_squared = max_damping * max_damping * (1.0 - ratio * ratio)
        for i in range(m):
            gram[i, i] += damping_squared * damping_diag[i]
        if not _cholesky_kernel(gram, lower):
            return -1.0, -1.0
    elif sigma == 0.0:
        return -1.0, -1.0
    # Solve L L' x = rhs in place.
    for i in range(m):
        s = rhs[i]
        for k in range(i):
            s -= lower[i, k] * rhs[k]
        rhs[i] = s / lower[i, i]
    for i in range(m - 1, -1, -1):
        s = rhs[i]
        for k in range(i + 1, m):
            s -= lower[k, i] * rhs[k]
        rhs[i] = s / lower[i, i]
    for j in range(n):
        s = qdot_0[j] if use_qdot_0 else 0.0
        for i in range(m):
            s += aw[i, j] * rhs[i]
        qdot[j] = s
    return sigma, damping_squared


_cholesky_kernel = compiled(_cholesky_loops)
pseudoinverse_kernel = compiled(_pseudoinverse_loops)
pseudoinverse = choose(pseudoinverse_kernel, damped_pseudoinverse)


@dataclasses.dataclass(frozen=True)
class Damping:
    """Variable damping: ``threshold`` on sigma (singular value units), ``max_damping`` lambda_max.

    threshold = 0 turns damping off (an exact but unbounded solution at singularities).
    """

    threshold: float = 0.01
    max_damping: float = 0.05

    def __post_init__(self):
        if not (math.isfinite(self.threshold) and self.threshold >= 0):
            raise SolverError(f"threshold: {self.threshold!r} must be finite and >= 0")
        if not (math.isfinite(self.max_damping) and self.max_damping > 0):
            raise SolverError(f"max_damping: {self.max_damping!r} must be finite and > 0")


class WeightedPseudoInverse:
    """qdot = qdot_0 + W^-1 A' (A W^-1 A' + lambda^2 Wy^-1)^-1 (b - A qdot_0), lambda from :class:`Damping`."""

    def __init__(self, joint_weights, output_weights=None, damping: Damping = Damping()):
        self.joint_weights = np.asarray(joint_weights, dtype=float)
        n = self.joint_weights.size
        if np.any(~np.isfinite(self.joint_weights)) or np.any(self.joint_weights <= 0):
            raise SolverError(f"joint_weights: every weight must be finite and > 0, got {self.joint_weights}")
        self.inverse_weights = 1.0 / self.joint_weights
        self.output_weights = None if output_weights is None else np.asarray(output_weights, dtype=float)
        if self.output_weights is not None and (
            np.any(~np.isfinite(self.output_weights)) or np.any(self.output_weights <= 0)
        ):
            raise SolverError(f"output_weights: every weight must be finite and > 0, got {self.output_weights}")
        self.damping = damping
        self.qdot = np.zeros(n)
        self.sigma = math.inf  # estimated smallest singular value of A W^-1/2 at the last solve
        self.damping_squared = 0.0  # lambda^2 used at the last solve
        self.softened = False  # the last solve was damped: the outputs were relaxed
        self._shape = None

    def _buffers(self, m: int, n: int):
        if self._shape != (m, n):
            if n != self.joint_weights.size:
                raise SolverError(f"A: has {n} columns, the solver has {self.joint_weights.size} joint weights")
            if self.output_weights is not None and self.output_weights.size != m:
                raise SolverError(f"A: has {m} rows, the solver has {self.output_weights.size} output weights")
            self._aw = np.zeros((m, n))
            self._gram = np.zeros((m, m))
            self._lower = np.zeros((m, m))
            self._rhs = np.zeros(m)
            self._damping_diag = np.ones(m) if self.output_weights is None else 1.0 / self.output_weights
            self._shape = (m, n)

    def solve(
        self, A: np.ndarray, b: np.ndarray, q: np.ndarray, qdot_0: np.ndarray | None = None, limits=None
    ) -> np.ndarray:
        """Joint velocities for A qdot = b (a view of the solver's buffer: copy to keep); q and limits unused."""
        m, n = A.shape
        self._buffers(m, n)
        sigma, damping_squared = pseudoinverse(
            A,
            b,
            self.inverse_weights,
            self.qdot if qdot_0 is None else qdot_0,
            qdot_0 is not None,
            self.damping.threshold,
            self.damping.max_damping,
            self._damping_diag,
            self._aw,
            self._gram,
            self._lower,
            self._rhs,
            self.qdot,
        )
        if sigma < 0.0:
            raise np.linalg.LinAlgError("A W^-1 A' is singular and damping is off (threshold 0)")
        self.sigma, self.damping_squared = sigma, damping_squared
        self.softened = damping_squared > 0.0
        return self.qdot
