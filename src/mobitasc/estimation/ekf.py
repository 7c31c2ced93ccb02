"""EKF predict and update on caller-owned arrays, without allocation.

The history buffer (:mod:`mobitasc.estimation.oosm`) holds every posterior; the core reads one
slot and writes the next into preallocated scratch. :meth:`EkfCore.predict` is one compiled kernel
and :meth:`EkfCore.update` the model's residual plus one, doing the same BLAS products as
:meth:`EkfCore.innovation` and :meth:`EkfCore.apply`, which Al1 uses; with the paper's model a
new node (:meth:`EkfCore.append`: predict, residual, update) is one kernel. Each kernel stands beside
its numpy definition, written as the equations (:mod:`mobitasc.jit`); the kernels' products stay
``np.dot``, which numba maps to the BLAS routines numpy calls.
The update is Joseph's form, so that the covariance stays symmetric positive semi-definite through
any gain (a first frame after a long gap, a re-anchored sensor); and the gate is applied only once
the covariance says the filter has converged (``converged_sigma_p``, ``converged_sigma_psi``):
before that its distances mean nothing.
Every measurement has three components, so S is 3x3 and is inverted in closed form (cofactors),
which is cheaper than any LAPACK call at this size.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import special

from mobitasc.estimation.config import EstimatorConfig
from mobitasc.estimation.model import (
    N_STATES,
    PSI,
    Discretization,
    PlanarBaseModel,
    measurement_noise,
    noise_kernel,
    noise_matrix,
    paper_residual,
    residual_kernel,
    transition_kernel,
    transition_matrix,
)
from mobitasc.jit import choose, compiled


def ekf_predict(dt, f_stack, q_stack, psi, x0, P0, F, Q, scratch, x1, P1) -> None:
    """x1 = F x0 (yaw state ``psi`` wrapped to [-pi, pi] when outside), P1 = F P0 F' + Q, F and Q over dt."""
    transition_matrix(dt, f_stack, F)
    noise_matrix(dt, q_stack, Q)
    x1[:] = F @ x0
    if not -math.pi <= x1[psi] <= math.pi:
        x1[psi] = (x1[psi] + math.pi) % (2.0 * math.pi) - math.pi
    P1[:] = F @ P0 @ F.T + Q


def _ekf_predict_loops(dt, f_stack, q_stack, psi, x0, P0, F, Q, scratch, x1, P1):
    """ekf_predict in one call: F P0 into ``scratch``, then (F P0) F' and + Q in place."""
    transition_kernel(dt, f_stack, F)
    np.dot(F, x0, x1)
    yaw = x1[psi]
    if yaw > math.pi or yaw < -math.pi:
        x1[psi] = (yaw + math.pi) % (2.0 * math.pi) - math.pi
    np.dot(F, P0, scratch)
    np.dot(scratch, F.T, P1)
    noise_kernel(dt, q_stack, Q)
    n = P1.shape[0]
    for i in range(n):
        for j in range(n):
            P1[i, j] += Q[i, j]


def ekf_update(r0, r1, r2, jacobian_t, n0, n1, n2, gate, x, P, pht, s, gain, scratch, joseph) -> tuple[float, bool]:
    """Correct (x, P) in place by residual r with H' = ``jacobian_t`` and noise R = diag(n0, n1, n2).

    S = H P H' + R, d2 = r' S^-1 r; gated (nothing applied, (d2, False)) if d2 > gate, and
    (inf, False) if S is not positive definite; otherwise K = P H' S^-1, x += K r and, in Joseph's
    form, P = (I - K H) P (I - K H)' + K R K', symmetrized: positive semi-definite whatever the
    gain, where P - K S K' can cancel to a negative variance.
    P H' is left in ``pht``, H P H' in ``s`` and K in ``gain``.
    """
    r = np.array([r0, r1, r2])
    pht[:] = P @ jacobian_t
    s[:] = jacobian_t.T @ pht
    R = np.diag([n0, n1, n2])
    S = s + R
    if not np.linalg.det(S) > 0.0:
        return math.inf, False
    S_inv = np.linalg.inv(S)
    d2 = float(r @ S_inv @ r)
    if d2 > gate:
        return d2, False
    gain[:] = pht @ S_inv
    x += gain @ r
    A = np.eye(x.size) - gain @ jacobian_t.T
    P[:] = A @ P @ A.T + gain @ R @ gain.T
    P[:] = 0.5 * (P + P.T)
    return d2, True


def _ekf_update_loops(r0, r1, r2, jacobian_t, n0, n1, n2, gate, x, P, pht, s, gain, scratch, joseph):
    """ekf_update in one call: S inverted by cofactors, (I - K H) P in ``joseph``, (I - K H) P H' in ``scratch``."""
    np.dot(P, jacobian_t, pht)
    np.dot(jacobian_t.T, pht, s)
    a, b, c, d, e, f = s[0, 0] + n0, s[0, 1], s[0, 2], s[1, 1] + n1, s[1, 2], s[2, 2] + n2
    c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
    c11, c12, c22 = a * f - c * c, b * c - a * e, a * d - b * b
    det = a * c00 + b * c01 + c * c02
    if not det > 0.0:
        return math.inf, False
    k = 1.0 / det
    s_inv = np.empty((3, 3))
    s_inv[0, 0], s_inv[0, 1], s_inv[0, 2] = c00 * k, c01 * k, c02 * k
    s_inv[1, 0], s_inv[1, 1], s_inv[1, 2] = c01 * k, c11 * k, c12 * k
    s_inv[2, 0], s_inv[2, 1], s_inv[2, 2] = c02 * k, c12 * k, c22 * k
    w = np.empty(3)
    for i in range(3):
        w[i] = s_inv[i, 0] * r0 + s_inv[i, 1] * r1 + s_inv[i, 2] * r2
    d2 = r0 * w[0] + r1 * w[1] + r2 * w[2]
    if d2 > gate:
        return d2, False
    dx = np.dot(pht, w)
    for i in range(x.size):
        x[i] += dx[i]
    np.dot(pht, s_inv, gain)
    # Joseph's form in O(n^2) loops (faster than BLAS calls at n = 11): B = (I - K H) P = P - K (P H')',
    # then P = sym(B - (B H') K') + K R K', B H' in ``scratch``'s first three columns.
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            joseph[i, j] = P[i, j] - (gain[i, 0] * pht[j, 0] + gain[i, 1] * pht[j, 1] + gain[i, 2] * pht[j, 2])
    for i in range(n):
        for m in range(3):
            total = 0.0
            for k in range(n):
                total += joseph[i, k] * jacobian_t[k, m]
            scratch[i, m] = total
    for i in range(n):
        for j in range(i, n):
            upper = joseph[i, j] - (
                scratch[i, 0] * gain[j, 0] + scratch[i, 1] * gain[j, 1] + scratch[i, 2] * gain[j, 2]
            )
            lower = joseph[j, i] - (
                scratch[j, 0] * gain[i, 0] + scratch[j, 1] * gain[i, 1] + scratch[j, 2] * gain[i, 2]
            )
            kr = gain[i, 0] * n0 * gain[j, 0] + gain[i, 1] * n1 * gain[j, 1] + gain[i, 2] * n2 * gain[j, 2]
            value = 0.5 * (upper + lower) + kr
            P[i, j] = value
            P[j, i] = value
    return d2, True


ekf_predict_kernel = compiled(_ekf_predict_loops)
ekf_update_kernel = compiled(_ekf_update_loops)
_predict = choose(ekf_predict_kernel, ekf_predict)
_update = choose(ekf_update_kernel, ekf_update)


def ekf_node(X, P, i, dt, code, z0, z1, z2, gate, limits, converged, noise, f_stack, q_stack, jacobians, work, work3):
    """Node i of the history from node i-1: predict over dt, then fuse z of sensor ``code`` by the
    paper's model (:func:`~mobitasc.estimation.model.paper_residual`); returns (d2, applied, converged).

    The gate applies once converged (:meth:`EkfCore.gate_for`): ``converged`` latches when the
    predicted variances of x, y and yaw are within ``limits`` (two variances). ``work`` holds F, Q
    and two n x n scratch arrays, ``work3`` P H', K and an n x 3 scratch, ``work3[3, :3]`` S.
    """
    x, cov = X[i], P[i]
    ekf_predict(dt, f_stack, q_stack, PSI, X[i - 1], P[i - 1], work[0], work[1], work[2], x, cov)
    jacobian_t = jacobians[code]
    r0, r1, r2 = paper_residual(code, x, z0, z1, z2, jacobian_t)
    if not converged and not (cov[0, 0] > limits[0] or cov[1, 1] > limits[0] or cov[PSI, PSI] > limits[1]):
        converged = True
    n0, n1, n2 = noise[code]
    threshold = gate if converged else math.inf
    d2, applied = ekf_update(
        r0, r1, r2, jacobian_t, n0, n1, n2, threshold, x, cov, work3[0], work3[3, :3], work3[1], work[2], work[3]
    )
    return d2, applied, converged


def _ekf_node_loops(
    X, P, i, dt, code, z0, z1, z2, gate, limits, converged, noise, f_stack, q_stack, jacobians, work, work3
):
    """ekf_node in one compiled call: the kernels of its three steps."""
    x, cov = X[i], P[i]
    ekf_predict_kernel(dt, f_stack, q_stack, PSI, X[i - 1], P[i - 1], work[0], work[1], work[2], x, cov)
    jacobian_t = jacobians[code]
    r0, r1, r2 = residual_kernel(code, x, z0, z1, z2, jacobian_t)
    if not converged and not (cov[0, 0] > limits[0] or cov[1, 1] > limits[0] or cov[PSI, PSI] > limits[1]):
        converged = True
    threshold = gate if converged else math.inf
    d2, applied = ekf_update_kernel(
        r0, r1, r2, jacobian_t, noise[code, 0], noise[code, 1], noise[code, 2], threshold, x, cov,
        work3[0], work3[3, :3], work3[1], work[2], work[3],
    )  # fmt: skip
    return d2, applied, converged


ekf_node_kernel = compiled(_ekf_node_loops)
_node = choose(ekf_node_kernel, ekf_node)


def gate_threshold(probability: float, dof: int = 3) -> float:
    """Chi-square quantile for the innovation gate; infinite (no gating) at probability 1.

    ``chdtri`` is the inverse of the chi-square survival function, so the quantile is that of 1 - p
    (scipy.stats' ``chi2.ppf`` gives the same, but importing scipy.stats costs 70 MB).
    """
    return math.inf if probability >= 1.0 else float(special.chdtri(dof, 1.0 - probability))


class EkfCore:
    """Predict and update steps of the 11-state EKF, in place on the arrays passed in."""

    def __init__(self, config: EstimatorConfig, model: PlanarBaseModel):
        self.model = model
        self.discretization = Discretization(config)
        self.noise = measurement_noise(config)
        self.noise_variances = self.noise.tolist()  # per sensor code, 3 variances
        self.gate = gate_threshold(config.gate_probability)
        self._converged_variances = (config.converged_sigma_p**2, config.converged_sigma_psi**2)
        self.limits = np.array(self._converged_variances)
        self.converged = False
        # The paper's model has a compiled residual, so a new node is one kernel call (ekf_node).
        self.fused = type(model) is PlanarBaseModel
        n = N_STATES
        # Scratch in two arrays, so that a kernel takes it in two arguments: F, Q, n x n scratch,
        # Joseph's (I - K H) P; P H', K, n x 3 scratch and (first three rows) S.
        self.work = np.empty((4, n, n))
        self.work3 = np.empty((4, n, 3))
        self.F, self.Q, self._nn, self._joseph = self.work
        self.pht, self._gain = self.work3[0], self.work3[1]
        self.s = self.work3[3, :3]
        self._sinv_arr = np.empty((3, 3))
        self._w = np.empty(3)
        self._dx = np.empty(n)
        self.last_mahalanobis2 = 0.0

    def predict(self, x0: np.ndarray, P0: np.ndarray, dt: float, x1: np.ndarray, P1: np.ndarray) -> None:
        """(x1, P1) = (F x0, F P0 F' + Q) over dt >= 0; x1, P1 may not alias x0, P0."""
        # The kernel keeps the yaw state bounded; every yaw residual is wrapped, so this changes nothing else.
        disc = self.discretization
        _predict(dt, disc.transition_stack, disc.noise_stack, PSI, x0, P0, self.F, self.Q, self._nn, x1, P1)

    def append(self, X: np.ndarray, P: np.ndarray, i: int, dt: float, code: int, z, gate: bool = True) -> bool:
        """Node (X[i], P[i]) from node i-1, dt later, with z of sensor ``code`` fused there; False if
        gated (the node then holds the prediction). The same as :meth:`predict` then :meth:`update`."""
        if not self.fused:
            self.predict(X[i - 1], P[i - 1], dt, X[i], P[i])
            return self.update(code, X[i], P[i], z, gate)
        disc = self.discretization
        # Without the gate (a replay), an infinite threshold, and the convergence latch left as it is.
        threshold = self.gate if gate else math.inf
        d2, applied, converged = _node(
            X, P, i, dt, code, z[0], z[1], z[2], threshold, self.limits, self.converged, self.noise,
            disc.transition_stack, disc.noise_stack, self.model.jacobians, self.work, self.work3,
        )  # fmt: skip
        if gate:
            self.converged = converged
        self.last_mahalanobis2 = d2
        return applied

    def gate_for(self, P: np.ndarray, gate: bool) -> float:
        """The gate threshold for an update of (x, P): infinite when not asked for or not converged.

        Converged latches: once the position and yaw have been certain enough, a later rise of
        their variance (dead reckoning without the camera) does not switch the gate off again;
        only a start or a re-anchoring clears it (:attr:`converged`).
        """
        if not gate:
            return math.inf
        if not self.converged:
            p2, psi2 = self._converged_variances
            if P[0, 0] > p2 or P[1, 1] > p2 or P[PSI, PSI] > psi2:
                return math.inf
            self.converged = True
        return self.gate

    def innovation(self, code: int, x: np.ndarray, P: np.ndarray, z) -> tuple[list, np.ndarray, list]:
        """Residual r, H' and S^-1 (as nested lists) of a measurement at (x, P); P H' is left in ``pht``."""
        r, jacobian_t = self.model.residual(code, x, z)
        np.dot(P, jacobian_t, out=self.pht)
        np.dot(jacobian_t.T, self.pht, out=self.s)
        return r, jacobian_t, self.inverse_s(code)

    def inverse_s(self, code: int) -> list:
        (a, b, c), (_, d, e), (_, _, f) = self.s.tolist()
        n0, n1, n2 = self.noise_variances[code]
        a += n0
        d += n1
        f += n2
        # Symmetric 3x3 inverse by cofactors.
        c00, c01, c02 = d * f - e * e, c * e - b * f, b * e - c * d
        c11, c12, c22 = a * f - c * c, b * c - a * e, a * d - b * b
        det = a * c00 + b * c01 + c * c02
        if not det > 0.0:
            return []
        k = 1.0 / det
        return [[c00 * k, c01 * k, c02 * k], [c01 * k, c11 * k, c12 * k], [c02 * k, c12 * k, c22 * k]]

    def update(self, code: int, x: np.ndarray, P: np.ndarray, z, gate: bool = True) -> bool:
        """Apply measurement z of sensor ``code`` to (x, P) in place; False (nothing applied) if gated."""
        # innovation and apply in one kernel call.
        (r0, r1, r2), jacobian_t = self.model.residual(code, x, z)
        n0, n1, n2 = self.noise_variances[code]
        d2, applied = _update(
            r0,
            r1,
            r2,
            jacobian_t,
            n0,
            n1,
            n2,
            self.gate_for(P, gate),
            x,
            P,
            self.pht,
            self.s,
            self._gain,
            self._nn,
            self._joseph,
        )
        self.last_mahalanobis2 = d2
        return applied

    def apply(self, r: list, s_inv: list, x: np.ndarray, P: np.ndarray, gate: bool) -> bool:
        """Kalman correction with the gain (P H') S^-1, P H' being the last :meth:`innovation`'s.

        P H' here is a cross-covariance (Al1's P_xz), not P times a Jacobian, so Joseph's form does
        not apply: P -= G (P H')' is symmetrized instead, and a variance it would drive below zero
        makes the update count as numerically failed (nothing applied).
        """
        if not s_inv:
            self.last_mahalanobis2 = math.inf
            return False
        r0, r1, r2 = r
        w0 = s_inv[0][0] * r0 + s_inv[0][1] * r1 + s_inv[0][2] * r2
        w1 = s_inv[1][0] * r0 + s_inv[1][1] * r1 + s_inv[1][2] * r2
        w2 = s_inv[2][0] * r0 + s_inv[2][1] * r1 + s_inv[2][2] * r2
        d2 = r0 * w0 + r1 * w1 + r2 * w2
        self.last_mahalanobis2 = d2
        if d2 > self.gate_for(P, gate):
            return False
        w = self._w
        w[0], w[1], w[2] = w0, w1, w2
        pht = self.pht
        np.dot(pht, w, out=self._dx)
        self._sinv_arr[:] = s_inv
        np.dot(pht, self._sinv_arr, out=self._gain)
        np.dot(self._gain, pht.T, out=self._nn)
        if (np.diagonal(P) < np.diagonal(self._nn)).any():
            self.last_mahalanobis2 = math.inf
            return False
        x += self._dx
        P -= self._nn
        P += P.T
        P *= 0.5
        return True
