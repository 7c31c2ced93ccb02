"""Out-of-sequence measurements (OOSM): the time-indexed history, rewind/replay and Al1.

The history holds one node per distinct measurement time (IMU grid points, wheel and camera capture
times between them): the node's time, the posterior (x, P) after its measurements, and the
measurements themselves. A late measurement either

* is inserted at its capture time and every later node is recomputed (``replay``: exact, the
  result equals the in-order filter; cost grows with the lag), or
* is fused into the newest posterior by Bar-Shalom, Chen and Mallick's (2004) Al1 retrodiction
  (``al1``: constant cost; exact for a one-step lag on a linear model, approximate beyond).

Al1 in the form used here (docs/method.md, section 3), with s the node at or before the capture
time tau, k the newest node, P- = F(t_k - t_s) P_s F' + Q(t_k - t_s), x- = F x_s and Q = Q(t_k - tau):
every update in (t_s, t_k] is replaced by one equivalent measurement of x_k, and with
M = P-^-1 Q, N = I - M (one Cholesky solve) Algorithm A reads

    v      = M' (x_k - x-)                    process noise over [tau, t_k], retrodicted
    x(tau) = F(tau - t_k) (x_k - v)
    P(tau) = F(tau - t_k) (N' P_k N + Q N) F(tau - t_k)'
    P_xz   = P_k N F(tau - t_k)' H'
    S = H P(tau) H' + R ;  x_k += P_xz S^-1 (z - h(x(tau))) ;  P_k -= P_xz S^-1 P_xz'

(the note's P_vv, P_xv and S*^-1 collapse to these because P- S*^-1 = I - P_k P-^-1). This
avoids the equivalent measurement's R*, which is infinite in directions no measurement informs.
With the paper's model it runs as one compiled kernel (:func:`_al1_loops`), beside its numpy
definition :meth:`Al1.retrodict`.

Accuracy against replay at a 30-step (300 ms) lag, |x_al1 - x_replay| / sigma per frame (tests in
test_estimation_filter.py): on the note's 1-axis toy (this model with the yaw frozen at 0 is that toy
per axis) median 0.07 and 95% within 0.2 after the start-up; on the 11-state model median 0.25, max
about 1 (0.7 after the start-up). The excess is the yaw block, not the code: the equivalent
measurement informs x_k only, so Al1 cannot see that the 100 Hz gyro pins psi_k - psi(tau) far below
Q_psipsi(k, tau) = q_omega (lT)^3 / 3, which with the default noise is 0.9 times the camera's yaw
variance. It under-weights the frame's yaw (its P_psi ends near twice replay's), and the yaw error
reaches the position through the body-frame wheel and accelerometer models.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import lapack

from mobitasc.estimation.ekf import EkfCore, ekf_predict_kernel, ekf_update_kernel
from mobitasc.estimation.model import N_STATES, PSI, noise_kernel, residual_kernel, transition_kernel
from mobitasc.jit import JIT_ENABLED, compiled

# Fusion methods for camera frames; the CLI also accepts hyphens for underscores.
#   replay           insert at the capture time and recompute every later node (exact)
#   al1              fuse into the newest posterior by Al1 retrodiction (constant cost)
#   apply_as_current fuse as if the frame had been captured at the newest node (no compensation)
#   ignore_camera    drop every camera frame (dead reckoning on IMU and wheels)
#   oracle           like replay; the zero-delay reference when frames are pushed at capture time
OOSM_METHODS = ("replay", "al1", "apply_as_current", "ignore_camera", "oracle")

TWO_PI = 2.0 * math.pi
# A history entry that is no measurement: the covariance reset of a re-anchored sensor (see
# BaseEstimator), kept with the node so that a replay through the node repeats it.
REANCHOR = -1


def reanchor(P: np.ndarray, states: tuple[int, ...], variances: tuple[float, ...]) -> None:
    """Forget what P knows about ``states``: no correlation left, the given variances on the diagonal."""
    for i, variance in zip(states, variances):
        P[i, :] = 0.0
        P[:, i] = 0.0
        P[i, i] = variance


class History:
    """Time-ordered nodes (time, posterior x and P, measurements) in preallocated arrays.

    Capacity grows when the window holds more nodes than fit; old nodes are dropped in bulk when the
    arrays fill up, so appending is O(1) amortized.
    """

    def __init__(self, capacity: int):
        self.times = np.empty(capacity)
        self.X = np.empty((capacity, N_STATES))
        self.P = np.empty((capacity, N_STATES, N_STATES))
        self.measurements: list[list[tuple[int, tuple]]] = []
        self.n = 0

    @property
    def capacity(self) -> int:
        return len(self.times)

    def reset(self, t: float, x: np.ndarray, P: np.ndarray) -> None:
        self.times[0], self.X[0], self.P[0] = t, x, P
        self.measurements = [[]]
        self.n = 1

    def last_time(self) -> float:
        return self.times[self.n - 1]

    def index_at_or_before(self, t: float) -> int:
        """The last node with time <= t (-1 if t precedes every node)."""
        return int(np.searchsorted(self.times[: self.n], t, side="right")) - 1

    def make_room(self, cutoff: float) -> None:
        """Ensure one free slot: drop the nodes no frame at or after ``cutoff`` can need, else grow."""
        if self.n < self.capacity:
            return
        # Keep the last node at or before the cutoff: it is the base for a frame captured right at it.
        first = max(0, self.index_at_or_before(cutoff))
        if first > self.capacity // 4:
            keep = self.n - first
            self.times[:keep] = self.times[first : self.n]
            self.X[:keep] = self.X[first : self.n]
            self.P[:keep] = self.P[first : self.n]
            del self.measurements[:first]
            self.n = keep
            return
        capacity = 2 * self.capacity
        for name in ("times", "X", "P"):
            old = getattr(self, name)
            new = np.empty((capacity,) + old.shape[1:])
            new[: self.n] = old[: self.n]
            setattr(self, name, new)

    def insert(self, i: int, t: float) -> None:
        """Open an empty node at index i (0 < i <= n) with time t, shifting later nodes up by one."""
        n = self.n
        if i < n:
            self.times[i + 1 : n + 1] = self.times[i:n]
            self.X[i + 1 : n + 1] = self.X[i:n]
            self.P[i + 1 : n + 1] = self.P[i:n]
        self.times[i] = t
        self.measurements.insert(i, [])
        self.n = n + 1


def replay(core: EkfCore, history: History, start: int) -> None:
    """Recompute nodes start..n-1 from node start-1: predict to each node and re-apply its measurements.

    Gating was decided when each measurement first arrived; the replay re-applies what was accepted.
    With the paper's model and no re-anchoring among them, the nodes' measurements are packed into
    arrays and the whole replay is one compiled call (:func:`_replay_loops`).
    """
    if not (JIT_ENABLED and core.fused and replay_compiled(core, history, start)):
        replay_definition(core, history, start)


def replay_compiled(core: EkfCore, history: History, start: int) -> bool:
    """:func:`replay` by the compiled kernel (the paper's model); False, nothing done, if a node
    holds a re-anchoring."""
    packed = _packed(history, start)
    if packed is None:
        return False
    disc = core.discretization
    replay_kernel(
        history.times, history.X, history.P, start, history.n, *packed, core.noise,
        disc.transition_stack, disc.noise_stack, core.model.jacobians, core.work, core.work3,
    )  # fmt: skip
    return True


def _packed(history: History, start: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(node index, sensor code, z) of every measurement of nodes start..n-1, in order; None if one
    of them is a re-anchoring (which the kernel does not repeat)."""
    nodes, codes, values = [], [], []
    for i in range(start, history.n):
        for code, z in history.measurements[i]:
            if code == REANCHOR:
                return None
            nodes.append(i)
            codes.append(code)
            values.append(z)
    return (
        np.array(nodes, dtype=np.int64),
        np.array(codes, dtype=np.int64),
        np.array(values, dtype=float).reshape(-1, 3),
    )


def replay_definition(core: EkfCore, history: History, start: int) -> None:
    """:func:`replay` step by step in Python, for any model and re-anchorings: the kernel's definition."""
    times, X, P, measurements = history.times.tolist(), history.X, history.P, history.measurements
    for i in range(start, history.n):
        dt, fused = times[i] - times[i - 1], measurements[i]
        if fused and fused[0][0] != REANCHOR:  # the usual node: predict and its first update in one call
            core.append(X, P, i, dt, *fused[0], gate=False)
            fused = fused[1:]
        else:
            core.predict(X[i - 1], P[i - 1], dt, X[i], P[i])
        for code, z in fused:
            if code == REANCHOR:
                reanchor(P[i], *z)
            else:
                core.update(code, X[i], P[i], z, gate=False)


class Al1:
    """Al1 retrodiction of one late measurement into the newest posterior, with its own scratch."""

    def __init__(self, core: EkfCore):
        self.core = core
        n = N_STATES
        self._x_minus = np.empty(n)
        self._p_minus = np.empty((n, n))
        self._q = np.empty((n, n))
        self._m = np.empty((n, n), order="F")
        self._f_back = np.empty((n, n))
        self._n = np.empty((n, n))
        self._pk_n = np.empty((n, n))
        self._c = np.empty((n, n))
        self._t = np.empty((n, n))
        self._p_tau = np.empty((n, n))
        self._pxz = np.empty((n, n))
        self._x_tau = np.empty(n)
        self._d = np.empty(n)
        self._n3 = np.empty((n, 3))
        self._eye = np.eye(n)
        self._work = np.empty((14, n, n))  # the kernel's scratch (_al1_loops)
        self._vectors = np.empty((3, n))

    def update(self, code: int, z, tau: float, x_s, P_s, t_s: float, x_k, P_k, t_k: float, gate: bool) -> bool | None:
        """Fuse z captured at tau (t_s <= tau < t_k) into (x_k, P_k) in place.

        Returns True if applied, False if gated, None if P- was not positive definite. With the
        paper's model this is one compiled call (:func:`_al1_loops`), else :meth:`retrodict`.
        """
        if JIT_ENABLED and self.core.fused:
            return self.compiled(code, z, tau, x_s, P_s, t_s, x_k, P_k, t_k, gate)
        return self.retrodict(code, z, tau, x_s, P_s, t_s, x_k, P_k, t_k, gate)

    def compiled(self, code: int, z, tau: float, x_s, P_s, t_s: float, x_k, P_k, t_k: float, gate: bool) -> bool | None:
        """:meth:`update` by the compiled kernel, for the paper's model (``core.fused``)."""
        core = self.core
        disc = core.discretization
        d2, status, converged = al1_kernel(
            code, z[0], z[1], z[2], tau, x_s, P_s, t_s, x_k, P_k, t_k, core.gate if gate else math.inf,
            core.limits, core.converged, core.noise, disc.transition_stack, disc.noise_stack,
            core.model.jacobians, self._work, self._vectors,
        )  # fmt: skip
        if gate:
            core.converged = converged
        core.last_mahalanobis2 = d2
        return None if status < 0 else status > 0

    def retrodict(
        self, code: int, z, tau: float, x_s, P_s, t_s: float, x_k, P_k, t_k: float, gate: bool
    ) -> bool | None:
        """:meth:`update` in numpy, for any model: the definition the compiled kernel must agree with."""
        core = self.core
        disc = core.discretization
        # Prior of x_k from node s without the updates in (t_s, t_k].
        core.predict(x_s, P_s, t_k - t_s, self._x_minus, self._p_minus)
        q = disc.noise(t_k - tau, self._q)
        # M = P-^-1 Q. Both are symmetric, so their transposes are the Fortran-ordered views LAPACK wants.
        np.copyto(self._m, q)
        _, m, info = lapack.dposv(self._p_minus.T, self._m, lower=0, overwrite_a=1, overwrite_b=1)
        if info != 0:
            return None
        np.subtract(x_k, self._x_minus, out=self._d)
        self._d[PSI] = (self._d[PSI] + math.pi) % TWO_PI - math.pi
        nm = np.subtract(self._eye, m, out=self._n)
        f_back = disc.transition(tau - t_k, self._f_back)
        # x(tau) = F_b (x_k - M' d)
        np.dot(m.T, self._d, out=self._x_tau)
        np.subtract(x_k, self._x_tau, out=self._d)
        np.dot(f_back, self._d, out=self._x_tau)
        # P(tau) = F_b (N' P_k N + Q N) F_b'
        np.dot(P_k, nm, out=self._pk_n)
        np.dot(nm.T, self._pk_n, out=self._c)
        np.dot(q, nm, out=self._t)
        self._c += self._t
        np.dot(f_back, self._c, out=self._t)
        np.dot(self._t, f_back.T, out=self._p_tau)
        # P_xz (before H') = P_k N F_b'
        np.dot(self._pk_n, f_back.T, out=self._pxz)
        r, jacobian_t = core.model.residual(code, self._x_tau, z)
        np.dot(self._p_tau, jacobian_t, out=self._n3)
        np.dot(jacobian_t.T, self._n3, out=core.s)
        s_inv = core.inverse_s(code)
        np.dot(self._pxz, jacobian_t, out=core.pht)
        return core.apply(r, s_inv, x_k, P_k, gate)


def _cholesky_solve_loops(A, B, L) -> bool:
    """B <- A^-1 B for a symmetric positive definite A, by A = L L' (L in ``L``); False if A is not.
    What LAPACK's dposv does for :meth:`Al1.retrodict`, in loops that a kernel can call."""
    n = A.shape[0]
    for j in range(n):
        pivot = A[j, j]
        for k in range(j):
            pivot -= L[j, k] * L[j, k]
        if not pivot > 0.0:  # NaN too
            return False
        L[j, j] = math.sqrt(pivot)
        for i in range(j + 1, n):
            total = A[i, j]
            for k in range(j):
                total -= L[i, k] * L[j, k]
            L[i, j] = total / L[j, j]
    for c in range(B.shape[1]):
        for i in range(n):  # L y = b
            total = B[i, c]
            for k in range(i):
                total -= L[i, k] * B[k, c]
            B[i, c] = total / L[i, i]
        for i in range(n - 1, -1, -1):  # L' x = y
            total = B[i, c]
            for k in range(i + 1, n):
                total -= L[k, i] * B[k, c]
            B[i, c] = total / L[i, i]
    return True


cholesky_solve_kernel = compiled(_cholesky_solve_loops)


def _al1_loops(code, z0, z1, z2, tau, x_s, P_s, t_s, x_k, P_k, t_k, gate, limits, converged, noise, f_stack,
               q_stack, jacobians, work, vectors):  # fmt: skip
    """:meth:`Al1.retrodict` for the paper's model in one compiled call: the same steps (module
    docstring), M by a Cholesky solve. Returns (d2, status, converged), status 1 applied, 0 gated or
    numerically refused, -1 P- not positive definite; ``gate`` is the threshold (inf: none)."""
    n = x_k.size
    p_minus, q, m, f_back, nm, pk_n, c, t = work[0], work[1], work[2], work[3], work[4], work[5], work[6], work[7]
    p_tau, pxz, chol, F, Q, scratch = work[8], work[9], work[10], work[11], work[12], work[13]
    x_minus, d, x_tau = vectors[0], vectors[1], vectors[2]
    ekf_predict_kernel(t_k - t_s, f_stack, q_stack, PSI, x_s, P_s, F, Q, scratch, x_minus, p_minus)
    noise_kernel(t_k - tau, q_stack, q)
    m[:] = q
    if not cholesky_solve_kernel(p_minus, m, chol):
        return math.inf, -1, converged
    for i in range(n):
        d[i] = x_k[i] - x_minus[i]
    d[PSI] = (d[PSI] + math.pi) % TWO_PI - math.pi
    for i in range(n):
        for j in range(n):
            nm[i, j] = (1.0 if i == j else 0.0) - m[i, j]
    transition_kernel(tau - t_k, f_stack, f_back)
    np.dot(m.T, d, x_tau)  # x(tau) = F_b (x_k - M' d)
    for i in range(n):
        d[i] = x_k[i] - x_tau[i]
    np.dot(f_back, d, x_tau)
    np.dot(P_k, nm, pk_n)  # P(tau) = F_b (N' P_k N + Q N) F_b'
    np.dot(nm.T, pk_n, c)
    np.dot(q, nm, t)
    c += t
    np.dot(f_back, c, t)
    np.dot(t, f_back.T, p_tau)
    np.dot(pk_n, f_back.T, pxz)  # P_xz before H'
    jacobian_t = jacobians[code]
    r0, r1, r2 = residual_kernel(code, x_tau, z0, z1, z2, jacobian_t)
    n3 = np.dot(p_tau, jacobian_t)
    s = np.dot(jacobian_t.T, n3)
    pht = np.dot(pxz, jacobian_t)
    a, b, e3, dd, e, f = (
        s[0, 0] + noise[code, 0],
        s[0, 1],
        s[0, 2],
        s[1, 1] + noise[code, 1],
        s[1, 2],
        s[2, 2] + noise[code, 2],
    )
    c00, c01, c02 = dd * f - e * e, e3 * e - b * f, b * e - e3 * dd
    c11, c12, c22 = a * f - e3 * e3, b * e3 - a * e, a * dd - b * b
    det = a * c00 + b * c01 + e3 * c02
    if not det > 0.0:
        return math.inf, 0, converged
    k = 1.0 / det
    s_inv = np.array(((c00 * k, c01 * k, c02 * k), (c01 * k, c11 * k, c12 * k), (c02 * k, c12 * k, c22 * k)))
    w0 = s_inv[0, 0] * r0 + s_inv[0, 1] * r1 + s_inv[0, 2] * r2
    w1 = s_inv[1, 0] * r0 + s_inv[1, 1] * r1 + s_inv[1, 2] * r2
    w2 = s_inv[2, 0] * r0 + s_inv[2, 1] * r1 + s_inv[2, 2] * r2
    d2 = r0 * w0 + r1 * w1 + r2 * w2
    if not converged and not (P_k[0, 0] > limits[0] or P_k[1, 1] > limits[0] or P_k[PSI, PSI] > limits[1]):
        converged = True
    if d2 > (gate if converged else math.inf):
        return d2, 0, converged
    gain = np.dot(pht, s_inv)
    nn = np.dot(gain, pht.T)
    for i in range(n):
        if P_k[i, i] < nn[i, i]:
            return math.inf, 0, converged
    for i in range(n):
        x_k[i] += pht[i, 0] * w0 + pht[i, 1] * w1 + pht[i, 2] * w2
    for i in range(n):
        for j in range(i, n):
            value = 0.5 * ((P_k[i, j] - nn[i, j]) + (P_k[j, i] - nn[j, i]))
            P_k[i, j] = value
            P_k[j, i] = value
    return d2, 1, converged


al1_kernel = compiled(_al1_loops)


def _replay_loops(times, X, P, start, stop, nodes, codes, values, noise, f_stack, q_stack, jacobians, work, work3):
    """replay_definition for the paper's model in one call: ``nodes``, ``codes``, ``values`` are the
    measurements of nodes start..stop-1 in order (:func:`_packed`), re-applied without the gate."""
    j = 0
    for i in range(start, stop):
        x, cov = X[i], P[i]
        ekf_predict_kernel(times[i] - times[i - 1], f_stack, q_stack, PSI, X[i - 1], P[i - 1], work[0], work[1],
                           work[2], x, cov)  # fmt: skip
        while j < nodes.size and nodes[j] == i:
            code = codes[j]
            jacobian_t = jacobians[code]
            r0, r1, r2 = residual_kernel(code, x, values[j, 0], values[j, 1], values[j, 2], jacobian_t)
            ekf_update_kernel(
                r0, r1, r2, jacobian_t, noise[code, 0], noise[code, 1], noise[code, 2], math.inf, x, cov,
                work3[0], work3[3, :3], work3[1], work[2], work[3],
            )  # fmt: skip
            j += 1


replay_kernel = compiled(_replay_loops)
