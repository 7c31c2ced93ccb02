"""Secondary objectives for the redundancy: a joint velocity qdot_0 the solver projects into the
null space of the outputs, so that they change no output.

Each objective reads the kinematics the chain already computed this cycle (Pinocchio data after
:meth:`FeatureChain.update`) and returns qdot_0 over the controlled joints.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from mobitasc._kernels import manipulability_kernel, plane_distance_kernel, posture_kernel
from mobitasc.task.chain import FeatureChain
from mobitasc.task.spec import TaskSpecError


class PreferredJointValue:
    """Steer one controlled joint towards a preferred value: qdot_0[j] = gain (value - q_j)."""

    def __init__(self, chain: FeatureChain, joint: str, value: float, gain: float = 1.0):
        names = chain.spec.controlled_joints
        if joint not in names:
            raise TaskSpecError(f"joint: {joint!r} is not a controlled joint; controlled: {', '.join(names)}")
        if not (math.isfinite(gain) and gain >= 0):
            raise TaskSpecError(f"gain: {gain!r} must be finite and >= 0 (1/s)")
        self.chain = chain
        self.column = names.index(joint)
        self.q_index = int(chain.controlled[self.column])
        self.value = float(value)
        self.gain = gain
        self.qdot_0 = np.zeros(len(names))

    def velocity(self) -> np.ndarray:
        self.qdot_0[self.column] = self.gain * (self.value - self.chain.q_full[self.q_index])
        return self.qdot_0


class PlaneClearance:
    """Keep a point of the arm (the elbow) at least ``min_distance`` on the positive side of a plane.

    The plane is fixed in ``plane_frame``: through ``point`` with unit normal ``normal`` (both in
    that frame's coordinates), so it moves with the shelf. Inside the margin the objective pushes
    the point along the normal, qdot_0 = gain (min_distance - d) J_p' n; outside it is zero.
    """

    def __init__(self, chain: FeatureChain, point_frame: str, plane_frame: str, point, normal, min_distance: float, gain: float = 1.0):
        robot = chain.spec.robot
        self.chain = chain
        self.point_frame = robot.frame_id(point_frame, "point_frame")
        self.plane_frame = robot.frame_id(plane_frame, "plane_frame")
        self.point = np.asarray(point, dtype=float)
        normal = np.asarray(normal, dtype=float)
        if self.point.shape != (3,) or normal.shape != (3,) or not np.all(np.isfinite(normal)) or np.linalg.norm(normal) < 1e-9:
            raise TaskSpecError(f"normal: {normal!r} must be a finite, nonzero 3-vector (point {point!r} a 3-vector)")
        self.normal = normal / np.linalg.norm(normal)
        if not (math.isfinite(min_distance) and min_distance >= 0):
            raise TaskSpecError(f"min_distance: {min_distance!r} must be finite and >= 0 (m)")
        if not (math.isfinite(gain) and gain >= 0):
            raise TaskSpecError(f"gain: {gain!r} must be finite and >= 0 (1/s)")
        self.min_distance = min_distance
        self.gain = gain
        self.distance = math.inf
        self.qdot_0 = np.zeros(len(chain.controlled))
        self._world_normal = np.zeros(3)

    def _distance_and_normal(self) -> tuple[float, np.ndarray]:
        """Signed distance of the point from the plane (m) and the plane normal in the world."""
        model, data = self.chain.model, self.chain.data
        point = pin.updateFramePlacement(model, data, self.point_frame).translation
        plane = pin.updateFramePlacement(model, data, self.plane_frame)
        distance = plane_distance_kernel(plane.rotation, self.normal, point, plane.act(self.point), self._world_normal)
        return distance, self._world_normal

    def velocity(self) -> np.ndarray:
        self.distance, normal = self._distance_and_normal()
        if self.distance >= self.min_distance:
            self.qdot_0[:] = 0.0
            return self.qdot_0
        model, data = self.chain.model, self.chain.data
        jacobian = pin.getFrameJacobian(model, data, self.point_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        gradient = normal @ jacobian[:3, self.chain.controlled]
        np.multiply(gradient, self.gain * (self.min_distance - self.distance), out=self.qdot_0)
        return self.qdot_0


class PreferredPosture:
    """Pull every controlled joint towards a preferred posture: qdot_0 = gain (posture - q).

    In the null space this only uses the redundancy, so the arm keeps a familiar shape instead of
    drifting towards its joint limits over long tasks.
    """

    def __init__(self, chain: FeatureChain, posture, gain: float = 0.5):
        self.posture = np.asarray(posture, dtype=float)
        if self.posture.shape != (len(chain.controlled),) or not np.all(np.isfinite(self.posture)):
            raise TaskSpecError(f"posture: expected {len(chain.controlled)} finite joint values, got {posture!r}")
        if not (math.isfinite(gain) and gain >= 0):
            raise TaskSpecError(f"gain: {gain!r} must be finite and >= 0 (1/s)")
        self.chain = chain
        self.gain = gain
        self.qdot_0 = np.zeros(len(chain.controlled))

    def velocity(self) -> np.ndarray:
        posture_kernel(self.posture, self.chain.q_full, self.chain.controlled, self.gain, self.qdot_0)
        return self.qdot_0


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

    def __init__(self, chain: FeatureChain, frame: str, gain: float = 0.05, length: float = 0.3, max_speed: float = 0.5):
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
            if model.joints[j].shortname() not in ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned"):
                raise TaskSpecError(f"controlled joint {name!r} is {model.joints[j].shortname()}: Manipulability needs revolute joints")
        self._ancestor = np.array([[jk in model.supports[jj] for jj in joints] for jk in joints])
        self.chain = chain
        self.gain, self.length, self.max_speed = float(gain), float(length), float(max_speed)
        self.log_det = -math.inf  # at the last call
        self.qdot_0 = np.zeros(len(chain.controlled))
        self._columns = np.asarray(chain.controlled, dtype=np.int64)

    def velocity(self) -> np.ndarray:
        chain = self.chain
        point = pin.updateFramePlacement(chain.model, chain.data, self.frame).translation
        self.log_det = manipulability_kernel(chain.data.J, self._columns, self._ancestor, point, self.length, self.qdot_0)
        self.qdot_0 *= self.gain
        speed = math.sqrt(float(self.qdot_0 @ self.qdot_0))
        if speed > self.max_speed:
            self.qdot_0 *= self.max_speed / speed
        return self.qdot_0
