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

from mobitasc.estimation.ekf import EkfCore
from mobitasc.estimation.model import N_STATES, PSI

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
    """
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

    def update(self, code: int, z, tau: float, x_s, P_s, t_s: float, x_k, P_k, t_k: float, gate: bool) -> bool | None:
        """Fuse z captured at tau (t_s <= tau < t_k) into (x_k, P_k) in place.

        Returns True if applied, False if gated, None if P- was not positive definite.
        """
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
