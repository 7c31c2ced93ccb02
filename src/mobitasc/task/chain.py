"""The kinematic chain of a task: feature coordinates and the Jacobians of the loop closure.

Differentiating the loop w -> o1 -> f1 -> f2 -> o2 -> w gives (twists of f2 relative to f1,
expressed in f1, reference point at f2's origin):

    Jq qdot + Jf chi_f_dot + Ju chi_u_dot = 0

with Jf = blockdiag(I, E(phi, theta)) (E the ZYX rate map), Jq = -T_q and Ju = -T_u, where
T_q, T_u are the columns of the relative-twist Jacobian T for the controlled joints and the
uncertainty coordinates. With outputs y = C_f chi_f the output equation (paper eq. 3) is

    A qdot = yd_dot + B chi_u_dot,   A = -C_f Jf^-1 Jq,   B = C_f Jf^-1 Ju.

All of it is computed analytically from Pinocchio's joint Jacobians, once per cycle, into
preallocated arrays: :func:`relative_features` states it in numpy, the kernel beside it runs it
in one compiled call (:mod:`mobitasc.jit`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from mobitasc.errors import TaskSpecError
from mobitasc.jit import choose, compiled
from mobitasc.spatial import GIMBAL_MARGIN, zyx_rate_matrix
from mobitasc.task.spec import TaskSpec


def output_layout(nv: int, m: int, n_controlled: int, n_uncertain: int) -> tuple[int, int, int, int, int]:
    """Where the packed output of :func:`relative_features` holds chi_f (6, from 0), the feature
    Jacobian (6 x nv), y (m), A (m x n_controlled) and B (m x n_uncertain), row-major: the starts
    from the second on, and the total length."""
    features = 6
    y = features + 6 * nv
    a = y + m
    b = a + m * n_controlled
    return features, y, a, b, b + m * n_uncertain


def output_views(out, nv, m, n_controlled, n_uncertain):
    """chi_f, the feature Jacobian, y, A and B: views of the packed output."""
    features, y, a, b, end = output_layout(nv, m, n_controlled, n_uncertain)
    return (
        out[:features],
        out[features:y].reshape((6, nv)),
        out[y:a],
        out[a:b].reshape((m, n_controlled)),
        out[b:end].reshape((m, n_uncertain)),
    )


def relative_features(J, sign, pose1, pose2, indices, m, n_controlled, out):
    """chi_f, the feature Jacobian Jf^-1 T (chi_f_dot per joint velocity), y, A and B of a chain.

    J is Pinocchio's joint Jacobian (world frame, at the world origin); sign is +1/-1/0 per joint
    for joints moving f2 only / f1 only / both or neither; pose1, pose2 the frames' 4x4 world
    placements. ``indices`` holds the m output feature indices, then the n_controlled controlled
    and then the uncertain joints' velocity indices; ``out`` receives the results packed as
    :func:`output_layout` says. Returns False at gimbal lock.
    """
    nv = J.shape[1]
    n_uncertain = indices.size - m - n_controlled
    chi_f, features, y, A, B = output_views(out, nv, m, n_controlled, n_uncertain)
    R1, p1, p2 = pose1[:3, :3], pose1[:3, 3], pose2[:3, 3]
    R = R1.T @ pose2[:3, :3]  # orientation of f2 in f1
    chi_f[:3] = R1.T @ (p2 - p1)
    chi_f[3:] = math.atan2(R[1, 0], R[0, 0]), math.asin(min(1.0, max(-1.0, -R[2, 0]))), math.atan2(R[2, 1], R[2, 2])
    if abs(math.cos(chi_f[4])) < GIMBAL_MARGIN:
        return False
    twist = sign * J  # the relative twist J2 - J1 (world axes, at the world origin)
    linear, angular = twist[:3], twist[3:]
    features[:3] = R1.T @ (linear + np.cross(angular, p2, axis=0))  # reference point f2, axes f1
    features[3:] = np.linalg.inv(zyx_rate_matrix(chi_f[3:])) @ (R1.T @ angular)  # Jf^-1 T
    outputs, controlled, uncertain = indices[:m], indices[m : m + n_controlled], indices[m + n_controlled :]
    y[:] = chi_f[outputs]  # y = Cf chi_f
    A[:] = features[outputs][:, controlled]  # A = -Cf Jf^-1 Jq, Jq = -T_q
    B[:] = -features[outputs][:, uncertain]  # B = Cf Jf^-1 Ju, Ju = -T_u
    return True


_output_layout_kernel = compiled(output_layout)


def _feature_loops(J, sign, pose1, pose2, indices, m, n_controlled, out):
    """relative_features in scalar loops, one compiled call (the arithmetic that runs)."""
    nv = J.shape[1]
    n_uncertain = indices.size - m - n_controlled
    features_at, y_at, a_at, b_at, end = _output_layout_kernel(nv, m, n_controlled, n_uncertain)
    chi_f, features, y = out[:features_at], out[features_at:y_at].reshape((6, nv)), out[y_at:a_at]
    A, B = out[a_at:b_at].reshape((m, n_controlled)), out[b_at:end].reshape((m, n_uncertain))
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


feature_kernel = compiled(_feature_loops)
_relative_features = choose(feature_kernel, relative_features)


class ChainState(NamedTuple):
    """The chain at one configuration. Arrays are views into the chain's buffers: copy to keep."""

    chi_f: np.ndarray  # (6,) feature coordinates x, y, z [m], phi, theta, psi [rad]
    y: np.ndarray  # (m,) outputs
    A: np.ndarray  # (m, n_controlled)
    B: np.ndarray  # (m, n_uncertain)


class FeatureChain:
    """Evaluates chi_f, A and B of a :class:`TaskSpec` for a full joint vector."""

    def __init__(self, spec: TaskSpec):
        self.spec = spec
        self.model = spec.robot.model
        self.data = self.model.createData()
        robot = spec.robot
        self.f1 = robot.frame_id(spec.f1, "f1")
        self.f2 = robot.frame_id(spec.f2, "f2")
        self.controlled = robot.joint_indices(spec.controlled_joints)
        self.uncertain = robot.joint_indices(spec.uncertain_joints)
        self.outputs = spec.output_feature_indices
        nv, m = self.model.nv, len(self.outputs)
        nc, nu = len(self.controlled), len(self.uncertain)
        self.q_full = np.zeros(self.model.nq)
        self._support_sign = self._support_signs()
        # The kernel's inputs and outputs packed (few arguments per call), laid out by output_layout.
        self._indices = np.concatenate([self.outputs, self.controlled, self.uncertain]).astype(np.int64)
        self._out = np.zeros(output_layout(nv, m, nc, nu)[-1])
        self.chi_f, self.feature_jacobian, self.y, self.A, self.B = output_views(
            self._out, nv, m, nc, nu
        )  # feature_jacobian: Jf^-1 T
        self._state = ChainState(self.chi_f, self.y, self.A, self.B)  # the same buffers every update
        self._jacobian = self.data.J  # a view of Pinocchio's joint Jacobian, which updates in place

    def _support_signs(self) -> np.ndarray:
        """+1 for joints moving f2 only, -1 for joints moving f1 only, 0 otherwise."""
        sign = np.zeros(self.model.nv)
        for frame, value in ((self.f2, 1.0), (self.f1, -1.0)):
            for joint in self.model.supports[self.model.frames[frame].parentJoint][1:]:
                sign[self.model.joints[joint].idx_v] += value
        return sign

    def full_configuration(self, q: np.ndarray, chi_u: np.ndarray | None = None) -> np.ndarray:
        """The robot's joint vector from the controlled joints and the uncertainty coordinates."""
        self.q_full[self.controlled] = q
        if len(self.uncertain):
            self.q_full[self.uncertain] = chi_u
        return self.q_full

    def update(self, q_full: np.ndarray) -> ChainState:
        """Kinematics at q_full (all robot joints): feature coordinates, A and B."""
        model, data = self.model, self.data
        pin.computeJointJacobians(model, data, q_full)
        pose1 = pin.updateFramePlacement(model, data, self.f1)
        pose2 = pin.updateFramePlacement(model, data, self.f2)
        # The relative spatial twist (world frame, at the world origin) is J2 - J1: joints
        # supporting both frames cancel, so it is data.J with a +1/-1/0 sign per joint. The kernel
        # moves its reference point to f2, its axes to f1, and maps the angular part through E^-1.
        if not _relative_features(
            self._jacobian,
            self._support_sign,
            pose1.homogeneous,
            pose2.homogeneous,
            self._indices,
            self.y.size,
            self.A.shape[1],
            self._out,
        ):
            raise TaskSpecError(
                f"chi_f: ZYX Euler angles at gimbal lock (theta = {self.chi_f[4]:.6f} rad, allowed |theta| < pi/2)"
            )
        return self._state

    # The loop-closure matrices in the paper's form, for inspection and tests (not the hot path).
    def twist_jacobian(self) -> np.ndarray:
        """T (6 x nv): relative twist of f2 in f1 (f1 axes, reference point f2) per joint velocity."""
        return self.jf() @ self.feature_jacobian

    def jf(self) -> np.ndarray:
        """Jf (6x6): chi_f_dot -> relative twist of f2 in f1, at the last update."""
        jf = np.eye(6)
        jf[3:, 3:] = zyx_rate_matrix(self.chi_f[3:])
        return jf

    def jq(self) -> np.ndarray:
        """Jq (6 x n_controlled) of the loop closure at the last update."""
        return -self.twist_jacobian()[:, self.controlled]

    def ju(self) -> np.ndarray:
        """Ju (6 x n_uncertain) of the loop closure at the last update."""
        return -self.twist_jacobian()[:, self.uncertain]
