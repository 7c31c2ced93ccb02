"""The kinematic chain of a task: feature coordinates and the Jacobians of the loop closure.

Differentiating the loop w -> o1 -> f1 -> f2 -> o2 -> w gives (twists of f2 relative to f1,
expressed in f1, reference point at f2's origin):

    Jq qdot + Jf chi_f_dot + Ju chi_u_dot = 0

with Jf = blockdiag(I, E(phi, theta)) (E the ZYX rate map), Jq = -T_q and Ju = -T_u, where
T_q, T_u are the columns of the relative-twist Jacobian T for the controlled joints and the
uncertainty coordinates. With outputs y = C_f chi_f the output equation (paper eq. 3) is

    A qdot = yd_dot + B chi_u_dot,   A = -C_f Jf^-1 Jq,   B = C_f Jf^-1 Ju.

All of it is computed analytically from Pinocchio's joint Jacobians, once per cycle, into
preallocated arrays (one compiled kernel, :mod:`mobitasc._kernels`).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from mobitasc._kernels import feature_kernel
from mobitasc.spatial import zyx_rate_matrix
from mobitasc.task.spec import TaskSpec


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
        # The kernel's inputs and outputs packed (few arguments per call), in its order.
        self._indices = np.concatenate([self.outputs, self.controlled, self.uncertain]).astype(np.int64)
        self._out = np.zeros(6 + 6 * nv + m * (1 + nc + nu))
        sizes = np.cumsum([6, 6 * nv, m, m * nc])
        chi_f, features, y, A, B = np.split(self._out, sizes)
        self.chi_f = chi_f
        self.feature_jacobian = features.reshape(6, nv)  # Jf^-1 T: chi_f_dot per joint velocity
        self.y = y
        self.A = A.reshape(m, nc)
        self.B = B.reshape(m, nu)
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
        if not feature_kernel(
            self._jacobian, self._support_sign, pose1.homogeneous, pose2.homogeneous, self._indices, self.y.size, self.A.shape[1], self._out,
        ):
            raise ValueError(f"chi_f: ZYX Euler angles at gimbal lock (theta = {self.chi_f[4]:.6f} rad, allowed |theta| < pi/2)")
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
