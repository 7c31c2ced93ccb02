"""A URDF's kinematic tree as ROS TF edges: each joint is the transform from its parent link to its child.

What ``robot_state_publisher`` does for a ROS robot: a fixed joint gives a constant edge, written
once on ``/tf_static``; a moving joint (revolute, continuous, prismatic) gives an edge that
depends on its position, written on ``/tf`` with the joint states. With T_origin the joint's
``<origin>`` (translation t_o, rotation R_o from roll-pitch-yaw about fixed axes, R = Rz Ry Rx) and
a its unit axis in the joint frame, a joint at position q is the transform

    revolute:   R = R_o Rot(a, q),  t = t_o
    prismatic:  R = R_o,            t = t_o + R_o a q

Rotations are quaternions (x, y, z, w) as in ROS, in plain floats: for the seven arm joints
numpy's per-call cost would be most of the time. An edge is
(parent link, child link, translation (3,), rotation (4,)), what
:meth:`~mobitasc.io.logs.bag.McapLogWriter.write_tf` takes.
"""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET

import numpy as np

from mobitasc.errors import RobotModelError

__all__ = ["JointTransforms", "TfTree", "quaternion_multiply", "quaternion_rotate", "rpy_quaternion"]

MOVING = ("revolute", "continuous", "prismatic")
KINDS = ("fixed", *MOVING)


def quaternion_multiply(p, q) -> tuple[float, float, float, float]:
    """p q for quaternions (x, y, z, w): the rotation q, then p."""
    px, py, pz, pw = p
    qx, qy, qz, qw = q
    return (
        pw * qx + qw * px + py * qz - pz * qy,
        pw * qy + qw * py + pz * qx - px * qz,
        pw * qz + qw * pz + px * qy - py * qx,
        pw * qw - px * qx - py * qy - pz * qz,
    )


def quaternion_rotate(q, v) -> tuple[float, float, float]:
    """q v q*: the vector v rotated by the unit quaternion q (x, y, z, w)."""
    x, y, z, _ = quaternion_multiply(quaternion_multiply(q, (*v, 0.0)), (-q[0], -q[1], -q[2], q[3]))
    return (x, y, z)


def rpy_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """The URDF's roll-pitch-yaw (about the fixed x, y, z axes, in that order) as a quaternion."""
    qx = (math.sin(roll / 2), 0.0, 0.0, math.cos(roll / 2))
    qy = (0.0, math.sin(pitch / 2), 0.0, math.cos(pitch / 2))
    qz = (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))
    return quaternion_multiply(qz, quaternion_multiply(qy, qx))


@dataclasses.dataclass(frozen=True)
class TreeJoint:
    name: str
    kind: str  # one of KINDS
    parent: str
    child: str
    translation: tuple[float, float, float]  # m, the origin's
    rotation: tuple[float, float, float, float]  # (x, y, z, w), the origin's
    axis: tuple[float, float, float]  # unit, in the joint frame


def _floats(element, attribute: str, default: str) -> tuple[float, ...]:
    text = default if element is None else element.get(attribute, default)
    return tuple(float(v) for v in text.split())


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
                tuple(a / math.hypot(*axis) for a in axis),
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
        self.joints = joints
        # a prismatic joint's direction in its parent, R_o a
        self.slides = [quaternion_rotate(j.rotation, j.axis) if j.kind == "prismatic" else None for j in joints]

    def __call__(self, q) -> list[tuple]:
        edges = []
        for joint, slide, position in zip(self.joints, self.slides, np.asarray(q, dtype=float).tolist(), strict=True):
            if slide is None:  # revolute: R_o Rot(a, q)
                s, c = math.sin(position / 2), math.cos(position / 2)
                ax, ay, az = joint.axis
                rotation = quaternion_multiply(joint.rotation, (ax * s, ay * s, az * s, c))
                translation = joint.translation
            else:  # prismatic: t_o + R_o a q
                rotation = joint.rotation
                translation = tuple(t + d * position for t, d in zip(joint.translation, slide, strict=True))
            edges.append((joint.parent, joint.child, translation, rotation))
        return edges
