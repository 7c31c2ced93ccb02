"""A URDF's kinematic tree as ROS TF edges: each joint is the transform from its parent link to its child.

What ``robot_state_publisher`` does for a ROS robot: a fixed joint gives a constant edge, written
once on ``/tf_static``; a moving joint (revolute, continuous, prismatic) gives an edge that
depends on its position, written on ``/tf`` with the joint states. With T_origin the joint's
``<origin>`` (translation t_o, rotation R_o from roll-pitch-yaw about fixed axes, R = Rz Ry Rx) and
a its unit axis in the joint frame, a joint at position q is the transform

    revolute:   R = R_o Rot(a, q),  t = t_o
    prismatic:  R = R_o,            t = t_o + R_o a q

Rotations are quaternions (x, y, z, w) as in ROS; the moving joints are computed together, as
arrays, since the log writes every arm joint each control cycle. An edge is
(parent link, child link, translation (3,), rotation (4,)), what
:meth:`~mobitasc.io.logs.bag.McapLogWriter.write_tf` takes.
"""

from __future__ import annotations

import dataclasses
import xml.etree.ElementTree as ET

import numpy as np

from mobitasc.errors import RobotModelError

__all__ = ["JointTransforms", "TfTree", "quaternion_multiply", "quaternion_rotate", "rpy_quaternion"]

MOVING = ("revolute", "continuous", "prismatic")
KINDS = ("fixed", *MOVING)


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b over the last axis (numpy's cross costs more than the arithmetic on 3-vectors)."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx], axis=-1)


def quaternion_multiply(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """p q for quaternions (..., 4) as (x, y, z, w): the rotation q, then p."""
    pv, pw = p[..., :3], p[..., 3:]
    qv, qw = q[..., :3], q[..., 3:]
    vector = pw * qv + qw * pv + _cross(pv, qv)
    scalar = pw * qw - (pv[..., :1] * qv[..., :1] + pv[..., 1:2] * qv[..., 1:2] + pv[..., 2:] * qv[..., 2:])
    return np.concatenate([vector, scalar], axis=-1)


def quaternion_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """q v q*: the vectors v (..., 3) rotated by the unit quaternions q (..., 4)."""
    u, w = q[..., :3], q[..., 3:]
    uv = _cross(u, v)
    return v + 2.0 * (w * uv + _cross(u, uv))


def rpy_quaternion(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """The URDF's roll-pitch-yaw (about the fixed x, y, z axes, in that order) as a quaternion."""

    def about(axis: int, angle: float) -> np.ndarray:
        q = np.zeros(4)
        q[axis], q[3] = np.sin(angle / 2), np.cos(angle / 2)
        return q

    return quaternion_multiply(about(2, yaw), quaternion_multiply(about(1, pitch), about(0, roll)))


@dataclasses.dataclass(frozen=True)
class TreeJoint:
    name: str
    kind: str  # one of KINDS
    parent: str
    child: str
    translation: np.ndarray  # (3,) m, the origin's
    rotation: np.ndarray  # (4,) (x, y, z, w), the origin's
    axis: np.ndarray  # (3,) unit, in the joint frame


def _floats(element, attribute: str, default: str) -> np.ndarray:
    text = default if element is None else element.get(attribute, default)
    return np.array([float(v) for v in text.split()], dtype=float)


class TfTree:
    """The links and joints of a URDF (its text), as TF edges."""

    def __init__(self, urdf: str):
        root = ET.fromstring(urdf)
        self.name = root.get("name", "")
        self.links: tuple[str, ...] = tuple(link.get("name") for link in root.iter("link"))
        self.joints: dict[str, TreeJoint] = {}
        for element in root.iter("joint"):
            name, kind = element.get("name"), element.get("type")
            if kind not in KINDS:
                raise RobotModelError(
                    f"URDF {self.name!r} joint {name!r}: type {kind!r} has no TF edge here; allowed: {', '.join(KINDS)}"
                )
            origin = element.find("origin")
            axis = _floats(element.find("axis"), "xyz", "1 0 0")
            self.joints[name] = TreeJoint(
                name,
                kind,
                element.find("parent").get("link"),
                element.find("child").get("link"),
                _floats(origin, "xyz", "0 0 0"),
                rpy_quaternion(*_floats(origin, "rpy", "0 0 0")),
                axis / np.linalg.norm(axis),
            )
        self.parent_joint = {joint.child: joint for joint in self.joints.values()}

    def static_transforms(self) -> list[tuple]:
        """The fixed joints' edges, for ``/tf_static``."""
        return [
            (joint.parent, joint.child, joint.translation, joint.rotation)
            for joint in self.joints.values()
            if joint.kind == "fixed"
        ]

    def joint_transforms(self, names) -> JointTransforms:
        """The edges of the moving joints ``names``, as a function of their positions in that order."""
        unknown = [n for n in names if n not in self.joints or self.joints[n].kind not in MOVING]
        if unknown:
            moving = [n for n, j in self.joints.items() if j.kind in MOVING]
            raise RobotModelError(
                f"URDF {self.name!r}: no moving joint {', '.join(map(repr, unknown))}; moving joints: {', '.join(moving)}"
            )
        return JointTransforms([self.joints[n] for n in names])


class JointTransforms:
    """The edges of a list of moving joints at given positions (see the module's formulas)."""

    def __init__(self, joints: list[TreeJoint]):
        self.frames = [(j.parent, j.child) for j in joints]
        self.translation = np.array([j.translation for j in joints]).reshape(-1, 3)
        self.rotation = np.array([j.rotation for j in joints]).reshape(-1, 4)
        self.axis = np.array([j.axis for j in joints]).reshape(-1, 3)
        self.revolute = np.array([j.kind != "prismatic" for j in joints])[:, None]
        self.slide = quaternion_rotate(self.rotation, self.axis)  # R_o a: a prismatic joint's direction

    def __call__(self, q) -> list[tuple]:
        q = np.asarray(q, dtype=float)[:, None]
        half = np.where(self.revolute, q / 2, 0.0)
        motion = np.concatenate([self.axis * np.sin(half), np.cos(half)], axis=1)
        rotation = quaternion_multiply(self.rotation, motion)
        translation = self.translation + np.where(self.revolute, 0.0, self.slide * q)
        return [(parent, child, translation[i], rotation[i]) for i, (parent, child) in enumerate(self.frames)]
