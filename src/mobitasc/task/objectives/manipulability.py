"""Manipulability: steer the redundancy away from singular configurations, up log det(Js Js')."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from mobitasc.errors import TaskSpecError
from mobitasc.jit import choose, compiled
from mobitasc.task.chain import FeatureChain


def log_manipulability(J, columns, ancestor, point, length, gradient):
    """log det(Js Js') of a point's Jacobian over the joint velocity indices ``columns``, and its
    gradient over them into ``gradient``.

    J is Pinocchio's joint Jacobian (world axes, at the world origin), point the frame's origin in
    the world; Js is the point's Jacobian with the angular rows times ``length`` (m). ancestor[k, j]:
    column k's joint supports column j's (itself included). All joints revolute: d omega_j / dq_k =
    omega_k x omega_j and d v_j / dq_k = omega_k x v_j where k supports j, and d v_j / dq_k =
    omega_j x v_k where j supports k; d log det(G) / dq_k = 2 tr(G^-1 Js dJs_k'), G = Js Js'.
    Returns -inf at a singularity (gradient left at zero).
    """
    omega = J[3:, columns]
    v = J[:3, columns] + np.cross(omega, point[:, None], axis=0)  # the point's velocity, not the origin's
    js = np.vstack([v, length * omega])
    gram = js @ js.T
    sign, log_det = np.linalg.slogdet(gram)
    gradient[:] = 0.0
    if sign <= 0.0:
        return -math.inf
    weights = np.linalg.solve(gram, js)  # G^-1 Js
    for k in range(columns.size):
        supported, supporting = ancestor[k], ancestor[:, k] & ~ancestor[k]
        d_linear = np.where(supported, np.cross(omega[:, k : k + 1], v, axis=0), 0.0) + np.where(
            supporting, np.cross(omega, v[:, k : k + 1], axis=0), 0.0
        )
        d_angular = np.where(supported, length * np.cross(omega[:, k : k + 1], omega, axis=0), 0.0)
        gradient[k] = 2.0 * np.sum(weights * np.vstack([d_linear, d_angular]))
    return log_det


def _cross_tuple(a, b):
    """a x b of two 3-vectors, as a tuple."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


_cross_kernel = compiled(_cross_tuple)


def _manipulability_loops(J, columns, ancestor, point, length, gradient):
    """log_manipulability in scalar loops, one compiled call."""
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
                rot, lin = _cross_kernel(omega[:, k], omega[:, j]), _cross_kernel(omega[:, k], v[:, j])
            elif ancestor[j, k]:
                rot, lin = (0.0, 0.0, 0.0), _cross_kernel(omega[:, j], v[:, k])
            else:
                continue
            for r in range(3):
                total += weights[r, j] * lin[r] + weights[3 + r, j] * length * rot[r]
        gradient[k] = 2.0 * total
    return log_det


manipulability_kernel = compiled(_manipulability_loops)
_log_manipulability = choose(manipulability_kernel, log_manipulability)


class Manipulability:
    """Steer the redundancy away from singular configurations: qdot_0 = gain grad log det(Js Js^T).

    Js is the Jacobian of ``frame``'s origin (world axes) over the controlled joints, with its
    angular rows scaled by ``length`` (m) so that turning and moving weigh alike. log det(Js Js^T)
    is the log of Yoshikawa's manipulability squared: it falls to -inf at a singularity, where the
    solver's joint speeds grow without bound, so its gradient pushes hardest where it matters. The
    gradient is analytic (revolute joints), from the Jacobian the chain already computed this cycle.
    ``gain`` in rad^2/s (the gradient is per rad); qdot_0 is capped at ``max_speed`` (rad/s, 2-norm).
    A base that carries the whole arm changes neither value nor gradient.
    """

    def __init__(
        self, chain: FeatureChain, frame: str, gain: float = 0.05, length: float = 0.3, max_speed: float = 0.5
    ):
        robot = chain.spec.robot
        model = chain.model
        self.frame = robot.frame_id(frame, "frame")
        for name, value in (("gain", gain), ("max_speed", max_speed)):
            if not (math.isfinite(value) and value >= 0):
                raise TaskSpecError(f"{name}: {value!r} must be finite and >= 0")
        if not (math.isfinite(length) and length > 0):
            raise TaskSpecError(f"length: {length!r} must be > 0 (m)")
        joint_of = {model.joints[j].idx_v: j for j in range(1, model.njoints)}
        joints = [joint_of[int(v)] for v in chain.controlled]
        for name, j in zip(chain.spec.controlled_joints, joints):
            if model.joints[j].shortname() not in (
                "JointModelRX",
                "JointModelRY",
                "JointModelRZ",
                "JointModelRevoluteUnaligned",
            ):
                raise TaskSpecError(
                    f"controlled joint {name!r} is {model.joints[j].shortname()}: Manipulability needs revolute joints"
                )
        self._ancestor = np.array([[jk in model.supports[jj] for jj in joints] for jk in joints])
        self.chain = chain
        self.gain, self.length, self.max_speed = float(gain), float(length), float(max_speed)
        self.log_det = -math.inf  # at the last call
        self.qdot_0 = np.zeros(len(chain.controlled))
        self._columns = np.asarray(chain.controlled, dtype=np.int64)

    def velocity(self) -> np.ndarray:
        chain = self.chain
        point = pin.updateFramePlacement(chain.model, chain.data, self.frame).translation
        self.log_det = _log_manipulability(chain.data.J, self._columns, self._ancestor, point, self.length, self.qdot_0)
        self.qdot_0 *= self.gain
        speed = math.sqrt(float(self.qdot_0 @ self.qdot_0))
        if speed > self.max_speed:
            self.qdot_0 *= self.max_speed / speed
        return self.qdot_0
