"""Compiled inner loops of the control cycle (numba).

A control cycle is a few hundred flops on 6x10 matrices; done as numpy calls it costs ~1 us of
interpreter overhead per call, which dominated the cycle (about 30 us). Each kernel here is one
call instead of 10-20, with as few arguments as it can (each array argument costs ~0.1 us to
unbox: buffers are packed and their users keep views). They are private: the modules that own the
mathematics (task.chain, task.constraints, solver.*, estimation.ekf) document
it and call them. ``cache=True`` keeps the compiled code between processes.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from mobitasc.spatial import GIMBAL_MARGIN


@njit(cache=True)
def feature_kernel(J, sign, pose1, pose2, indices, m, n_controlled, out):
    """chi_f, the feature Jacobian (chi_f_dot per joint velocity), y, A and B of a chain.

    J is Pinocchio's joint Jacobian (world frame, at the world origin); sign is +1/-1/0 per joint
    for joints moving f2 only / f1 only / both or neither; pose1, pose2 the frames' 4x4 world
    placements. ``indices`` holds the m output feature indices, then the n_controlled controlled
    and then the uncertain joints' velocity indices; ``out`` receives chi_f (6), the feature
    Jacobian (6 x nv), y (m), A (m x n_controlled) and B (m x n_uncertain), row-major, in that
    order (task.chain keeps views). Returns False at gimbal lock.
    """
    nv = J.shape[1]
    n_uncertain = indices.size - m - n_controlled
    chi_f = out[:6]
    features = out[6 : 6 + 6 * nv].reshape((6, nv))
    y = out[6 + 6 * nv : 6 + 6 * nv + m]
    a_start = 6 + 6 * nv + m
    A = out[a_start : a_start + m * n_controlled].reshape((m, n_controlled))
    b_start = a_start + m * n_controlled
    B = out[b_start : b_start + m * n_uncertain].reshape((m, n_uncertain))
    rot1, rot2 = pose1[:3, :3], pose2[:3, :3]
    d0, d1, d2 = pose2[0, 3] - pose1[0, 3], pose2[1, 3] - pose1[1, 3], pose2[2, 3] - pose1[2, 3]
    for i in range(3):
        chi_f[i] = rot1[0, i] * d0 + rot1[1, i] * d1 + rot1[2, i] * d2
    # The entries of R1' R2 that the ZYX angles need.
    rel00 = rot1[0, 0] * rot2[0, 0] + rot1[1, 0] * rot2[1, 0] + rot1[2, 0] * rot2[2, 0]
    rel10 = rot1[0, 1] * rot2[0, 0] + rot1[1, 1] * rot2[1, 0] + rot1[2, 1] * rot2[2, 0]
    rel20 = rot1[0, 2] * rot2[0, 0] + rot1[1, 2] * rot2[1, 0] + rot1[2, 2] * rot2[2, 0]
    rel21 = rot1[0, 2] * rot2[0, 1] + rot1[1, 2] * rot2[1, 1] + rot1[2, 2] * rot2[2, 1]
    rel22 = rot1[0, 2] * rot2[0, 2] + rot1[1, 2] * rot2[1, 2] + rot1[2, 2] * rot2[2, 2]
    phi = math.atan2(rel10, rel00)
    theta = math.asin(min(1.0, max(-1.0, -rel20)))
    chi_f[3], chi_f[4], chi_f[5] = phi, theta, math.atan2(rel21, rel22)
    cth = math.cos(theta)
    if abs(cth) < GIMBAL_MARGIN:
        return False
    cphi, sphi, tth = math.cos(phi), math.sin(phi), math.sin(theta) / cth
    e00, e01, e02 = cphi * tth, sphi * tth, 1.0  # E^-1, the inverse ZYX rate map
    e10, e11, e12 = -sphi, cphi, 0.0
    e20, e21, e22 = cphi / cth, sphi / cth, 0.0
    px, py, pz = pose2[0, 3], pose2[1, 3], pose2[2, 3]
    # The relative twist moved to reference point p2 and axes of f1: linear R1'(v + w x p2), angular R1' w.
    for col in range(nv):
        s = sign[col]
        if s == 0.0:
            for row in range(6):
                features[row, col] = 0.0
            continue
        v0, v1, v2 = s * J[0, col], s * J[1, col], s * J[2, col]
        w0, w1, w2 = s * J[3, col], s * J[4, col], s * J[5, col]
        l0 = v0 + w1 * pz - w2 * py
        l1 = v1 + w2 * px - w0 * pz
        l2 = v2 + w0 * py - w1 * px
        for i in range(3):
            features[i, col] = rot1[0, i] * l0 + rot1[1, i] * l1 + rot1[2, i] * l2
        a0 = rot1[0, 0] * w0 + rot1[1, 0] * w1 + rot1[2, 0] * w2
        a1 = rot1[0, 1] * w0 + rot1[1, 1] * w1 + rot1[2, 1] * w2
        a2 = rot1[0, 2] * w0 + rot1[1, 2] * w1 + rot1[2, 2] * w2
        features[3, col] = e00 * a0 + e01 * a1 + e02 * a2
        features[4, col] = e10 * a0 + e11 * a1 + e12 * a2
        features[5, col] = e20 * a0 + e21 * a1 + e22 * a2
    for r in range(m):
        row = indices[r]
        y[r] = chi_f[row]
        for c in range(n_controlled):
            A[r, c] = features[row, indices[m + c]]
        for c in range(n_uncertain):
            B[r, c] = -features[row, indices[m + n_controlled + c]]
    return True


@njit(cache=True)
def constraint_kernel(params, y, force, dt, rotational, yd_dot, integral):
    """One implicit step of the constraint law for every output (see task.constraints)."""
    for i in range(y.size):
        m, d, k, ki, g, fref, ref, rate = params[i, 0], params[i, 1], params[i, 2], params[i, 3], params[i, 4], params[i, 5], params[i, 6], params[i, 7]
        e = y[i] - ref
        if rotational[i]:
            e = (e + math.pi) % (2.0 * math.pi) - math.pi
        integral[i] += e * dt
        num = m * yd_dot[i] + dt * (g * (force[i] - fref) + d * rate - k * e - ki * integral[i])
        yd_dot[i] = num / (m + dt * d)
        params[i, 6] = ref + rate * dt



@njit(cache=True)
def track_kernel(params, positional, reference, rate):
    """Reference and rate (params columns 6, 7) of the positional rows from ``reference``, ``rate``.

    Returns False, writing nothing, unless both hold one finite value per row.
    """
    m = positional.size
    if reference.size != m or rate.size != m:
        return False
    for i in range(m):
        if not (math.isfinite(reference[i]) and math.isfinite(rate[i])):
            return False
    for i in range(m):
        if positional[i]:
            params[i, 6] = reference[i]
            params[i, 7] = rate[i]
    return True


@njit(cache=True)
def plane_distance_kernel(plane_rotation, local_normal, point, plane_point, normal):
    """normal = plane_rotation local_normal (the plane's normal in the world); returns the signed
    distance normal . (point - plane_point). np.dot, as numpy's @ on these shapes: the same BLAS calls."""
    np.dot(plane_rotation, local_normal, normal)
    return np.dot(normal, point - plane_point)


@njit(cache=True)
def posture_kernel(posture, q_full, controlled, gain, qdot_0):
    """qdot_0 = gain (posture - q_full[controlled]); see solver.nullspace.PreferredPosture."""
    for i in range(qdot_0.size):
        qdot_0[i] = (posture[i] - q_full[controlled[i]]) * gain


@njit(cache=True)
def _cross(a, b):
    """a x b of two 3-vectors, as a tuple."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


@njit(cache=True)
def manipulability_kernel(J, columns, ancestor, point, length, gradient):
    """log det(Js Js^T) of a point's Jacobian over the joint velocity indices ``columns``, and its
    gradient over them into ``gradient``; see solver.nullspace.Manipulability.

    J is Pinocchio's joint Jacobian (world axes, at the world origin), point the frame's origin in
    the world; Js is the point's Jacobian with the angular rows times ``length`` (m). ancestor[k, j]:
    column k's joint supports column j's (itself included). All joints revolute: d omega_j / dq_k =
    omega_k x omega_j and d v_j / dq_k = omega_k x v_j where k supports j, and d v_j / dq_k =
    omega_j x v_k where j supports k. Returns -inf at a singularity (gradient left at zero).
    """
    n = columns.size
    omega = np.empty((3, n))
    v = np.empty((3, n))
    for c in range(n):
        col = columns[c]
        for r in range(3):
            omega[r, c] = J[3 + r, col]
        # The velocity of the point, from that of the world origin: v + omega x p.
        v[0, c] = J[0, col] + omega[1, c] * point[2] - omega[2, c] * point[1]
        v[1, c] = J[1, col] + omega[2, c] * point[0] - omega[0, c] * point[2]
        v[2, c] = J[2, col] + omega[0, c] * point[1] - omega[1, c] * point[0]
    js = np.empty((6, n))
    js[:3] = v
    js[3:] = length * omega
    gram = js @ js.T
    sign, log_det = np.linalg.slogdet(gram)
    gradient[:] = 0.0
    if sign <= 0.0:
        return -math.inf
    weights = np.linalg.solve(gram, js)  # (Js Js^T)^-1 Js: d log det = 2 sum(weights * dJs)
    for k in range(n):
        total = 0.0
        for j in range(n):
            if ancestor[k, j]:
                rot, lin = _cross(omega[:, k], omega[:, j]), _cross(omega[:, k], v[:, j])
            elif ancestor[j, k]:
                rot, lin = (0.0, 0.0, 0.0), _cross(omega[:, j], v[:, k])
            else:
                continue
            for r in range(3):
                total += weights[r, j] * lin[r] + weights[3 + r, j] * length * rot[r]
        gradient[k] = 2.0 * total
    return log_det


@njit(cache=True)
def _cholesky(gram, lower):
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


@njit(cache=True)
def pseudoinverse_kernel(A, b, inverse_weights, qdot_0, use_qdot_0, threshold, max_damping, damping_diag, aw, gram, lower, rhs, qdot):
    """qdot = qdot_0 + W^-1 A' (A W^-1 A' + lambda^2 Wy^-1)^-1 (b - A qdot_0); see solver.wpinv.

    Returns (sigma, lambda^2), or (-1, -1) when the system is singular with damping off.
    """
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
    if _cholesky(gram, lower):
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
        if not _cholesky(gram, lower):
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


@njit(cache=True)
def joint_limit_bounds_kernel(q, position_lower, position_upper, velocity_limit, gain, lower, upper):
    """Velocity bounds of solver.qp into lower[:n], upper[:n] (n = q.size); see JointLimitQP.bounds."""
    for i in range(q.size):
        high = min(velocity_limit[i], gain * (position_upper[i] - q[i]))
        low = max(-velocity_limit[i], gain * (position_lower[i] - q[i]))
        lower[i] = min(low, high)
        upper[i] = max(high, low)


def joint_limit_qp_work_size(m: int, n: int) -> int:
    """Length of joint_limit_qp_kernel's scratch for m outputs and n joints."""
    return m * n + 2 * m * m + m + n


@njit(cache=True)
def _bound_tolerance(upper):
    """How near a joint velocity bound a solution counts as at it: 1e-9 (1 + |upper|)."""
    return 1e-9 * (1.0 + abs(upper))


@njit(cache=True)
def joint_limit_qp_kernel(q, limits, gain, A, b, qdot_0, use_qdot_0, threshold, max_damping, damping_diag, work, lower, upper, f):
    """The QP's data in place and the damping it needs, in one call (see solver.qp).

    ``limits`` holds one row each of the position lower and upper limits, the velocity limits, the
    joint weights W and their inverses. Writes the bounds then b into lower and upper (n + m) and
    the linear term f = -W qdot_0; returns pseudoinverse_kernel's (sigma, lambda^2) for A, b, and
    whether its solution (the last n entries of ``work``, joint_limit_qp_work_size long, its
    scratch) lies inside every joint bound by more than active_bounds_kernel's tolerance.
    """
    m, n = A.shape
    joint_limit_bounds_kernel(q, limits[0], limits[1], limits[2], gain, lower, upper)
    for i in range(m):
        lower[n + i] = b[i]
        upper[n + i] = b[i]
    joint_weights = limits[3]
    for i in range(n):
        f[i] = -joint_weights[i] * qdot_0[i] if use_qdot_0 else 0.0
    gram_start = m * n
    cholesky_start = gram_start + m * m
    rhs_start = cholesky_start + m * m
    qdot = work[rhs_start + m : rhs_start + m + n]
    sigma, damping_squared = pseudoinverse_kernel(
        A, b, limits[4], qdot_0, use_qdot_0, threshold, max_damping, damping_diag,
        work[:gram_start].reshape((m, n)), work[gram_start:cholesky_start].reshape((m, m)),
        work[cholesky_start:rhs_start].reshape((m, m)), work[rhs_start : rhs_start + m], qdot,
    )
    inside = sigma > 0.0
    for i in range(n):
        tolerance = _bound_tolerance(upper[i])
        if not (lower[i] + tolerance < qdot[i] < upper[i] - tolerance):
            inside = False
    return sigma, damping_squared, inside


@njit(cache=True)
def active_bounds_kernel(x, lower, upper, active):
    """active[i]: x[i] within 1e-9 (1 + |upper[i]|) of either bound, for each of the active.size joints."""
    for i in range(active.size):
        tolerance = _bound_tolerance(upper[i])
        active[i] = x[i] >= upper[i] - tolerance or x[i] <= lower[i] + tolerance


# The base-pose EKF (estimation.ekf). Its products stay np.dot, which numba maps to the same BLAS
# routines numpy calls, so the kernels reproduce the numpy code bit for bit.


@njit(cache=True)
def transition_kernel(dt, stack, out):
    """F(dt) = stack[0] + dt stack[1] + dt^2 stack[2] into out (n x n); see estimation.model.

    Every entry has one nonzero term at most, so the sum is exact in any order.
    """
    n = out.shape[0]
    d2 = dt * dt
    for i in range(n):
        for j in range(n):
            k = i * n + j
            out[i, j] = stack[0, k] + dt * stack[1, k] + d2 * stack[2, k]


@njit(cache=True)
def noise_kernel(dt, stack, out):
    """Q(dt) = sum_p dt^(p+1) stack[p] into out (n x n), like transition_kernel."""
    n = out.shape[0]
    d2 = dt * dt
    d3, d4 = d2 * dt, d2 * d2
    d5 = d4 * dt
    for i in range(n):
        for j in range(n):
            k = i * n + j
            out[i, j] = dt * stack[0, k] + d2 * stack[1, k] + d3 * stack[2, k] + d4 * stack[3, k] + d5 * stack[4, k]


@njit(cache=True)
def ekf_predict_kernel(dt, f_stack, q_stack, psi, x0, P0, F, Q, scratch, x1, P1):
    """x1 = F x0 (yaw state ``psi`` wrapped to [-pi, pi] when outside), P1 = F P0 F' + Q."""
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


@njit(cache=True)
def ekf_update_kernel(r0, r1, r2, jacobian_t, n0, n1, n2, gate, x, P, pht, s, gain, scratch):
    """EkfCore.innovation then EkfCore.apply for residual r, H' and noise variances n0..n2.

    Returns (d2, applied): the Mahalanobis distance^2 (inf if S is singular) and whether the
    correction was applied (d2 <= gate).
    """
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
    np.dot(gain, pht.T, scratch)
    n = P.shape[0]
    for i in range(n):
        for j in range(n):
            P[i, j] -= scratch[i, j]
    return d2, True
