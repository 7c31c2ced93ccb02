"""A robot description loaded with Pinocchio, with name-based look-ups and limits in SI units."""

from __future__ import annotations

import pathlib
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from mobitasc.errors import RobotModelError
from mobitasc.robots.assembly import arrangement_urdf


class Robot:
    """A kinematic tree (Pinocchio model) with joints that are all 1-DOF (nq == nv).

    Joint positions are in rad or m, velocities in rad/s or m/s, indexed as Pinocchio's ``q``.
    """

    def __init__(self, model: pin.Model, urdf: str, name: str):
        if model.nq != model.nv:
            raise RobotModelError(
                f"robot {name!r}: every joint must be 1-DOF (revolute or prismatic); got nq={model.nq}, nv={model.nv}"
            )
        self.model = model
        self.data = model.createData()
        self.urdf = urdf
        self.name = name
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self.position_lower = np.array(model.lowerPositionLimit, dtype=float)
        self.position_upper = np.array(model.upperPositionLimit, dtype=float)
        self.velocity_limit = np.array(model.velocityLimit, dtype=float)

    @property
    def nq(self) -> int:
        return self.model.nq

    def joint_index(self, name: str) -> int:
        """Index of a joint in ``q``."""
        if not self.model.existJointName(name):
            raise RobotModelError(
                f"unknown joint {name!r} in robot {self.name!r}; joints: {', '.join(self.joint_names)}"
            )
        return self.model.joints[self.model.getJointId(name)].idx_q

    def joint_indices(self, names) -> np.ndarray:
        return np.array([self.joint_index(n) for n in names], dtype=int)

    def frame_id(self, name: str, field: str = "frame") -> int:
        """Pinocchio frame id; an unknown name raises an error naming ``field``."""
        if not self.model.existFrame(name):
            raise RobotModelError(f"{field}: unknown frame {name!r} in robot {self.name!r}")
        return self.model.getFrameId(name)

    def frame_pose(self, q: np.ndarray, name: str) -> pin.SE3:
        """World pose of a frame at configuration q (a fresh forward-kinematics pass)."""
        frame = self.frame_id(name)
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return pin.SE3(self.data.oMf[frame])

    def frame_offset(self, frame: str, reference: str) -> np.ndarray:
        """Position of ``frame`` in ``reference`` at the neutral configuration, m (for frames fixed to each other)."""
        neutral = self.neutral()
        return np.array(self.frame_pose(neutral, reference).actInv(self.frame_pose(neutral, frame)).translation)

    def plate_inner_size(self) -> float:
        """Side of the plate's inner square, m: the corner frame f1 sits at (-s/2, -s/2) in the plate frame."""
        return float(2 * abs(self.frame_offset("plate_corner", "plate")[0]))

    def link_mass(self, name: str) -> float:
        """Mass of one URDF link, kg (Pinocchio lumps fixed links into their joint's body)."""
        for link in ET.fromstring(self.urdf).iter("link"):
            if link.get("name") == name:
                mass = link.find("inertial/mass")
                return 0.0 if mass is None else float(mass.get("value"))
        raise RobotModelError(f"unknown link {name!r} in robot {self.name!r}")

    def neutral(self) -> np.ndarray:
        return np.zeros(self.nq)


def load_urdf(source: str | pathlib.Path, name: str | None = None) -> Robot:
    """Load a user URDF, given as a path or as the XML text itself."""
    text = pathlib.Path(source).read_text() if not str(source).lstrip().startswith("<") else str(source)
    model = pin.buildModelFromXML(text)
    return Robot(model, text, name or model.name)


def load_arrangement(arrangement: str = "arm_fixed") -> Robot:
    """Load one of the shipped arrangements (see :mod:`mobitasc.robots.assembly`)."""
    return load_urdf(arrangement_urdf(arrangement), name=arrangement)
