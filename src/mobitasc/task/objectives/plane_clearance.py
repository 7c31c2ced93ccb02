"""Plane clearance: keep a point of the arm on the positive side of a plane, by a margin."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from mobitasc.errors import TaskSpecError
from mobitasc.jit import choose, compiled
from mobitasc.task.chain import FeatureChain


def plane_distance(plane_rotation, local_normal, point, plane_point, normal):
    """normal = R n (the plane's normal in the world); returns the signed distance n . (point - plane_point)."""
    normal[:] = plane_rotation @ local_normal
    return float(normal @ (point - plane_point))


def _plane_distance_loops(plane_rotation, local_normal, point, plane_point, normal):
    """plane_distance compiled: np.dot, as numpy's @ on these shapes, makes the same BLAS calls."""
    np.dot(plane_rotation, local_normal, normal)
    return np.dot(normal, point - plane_point)


plane_distance_kernel = compiled(_plane_distance_loops)
_plane_distance = choose(plane_distance_kernel, plane_distance)


class PlaneClearance:
    """Keep a point of the arm (the elbow) at least ``min_distance`` on the positive side of a plane.

    The plane is fixed in ``plane_frame``: through ``point`` with unit normal ``normal`` (both in
    that frame's coordinates), so it moves with the shelf. Inside the margin the objective pushes
    the point along the normal, qdot_0 = gain (min_distance - d) J_p' n; outside it is zero.
    """

    def __init__(
        self,
        chain: FeatureChain,
        point_frame: str,
        plane_frame: str,
        point,
        normal,
        min_distance: float,
        gain: float = 1.0,
    ):
        robot = chain.spec.robot
        self.chain = chain
        self.point_frame = robot.frame_id(point_frame, "point_frame")
        self.plane_frame = robot.frame_id(plane_frame, "plane_frame")
        self.point = np.asarray(point, dtype=float)
        normal = np.asarray(normal, dtype=float)
        if (
            self.point.shape != (3,)
            or normal.shape != (3,)
            or not np.all(np.isfinite(normal))
            or np.linalg.norm(normal) < 1e-9
        ):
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
        distance = _plane_distance(plane.rotation, self.normal, point, plane.act(self.point), self._world_normal)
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
