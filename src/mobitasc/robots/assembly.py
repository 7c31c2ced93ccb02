"""Assemble the shipped part URDFs into one robot description per arrangement.

Parts (``urdf/``): ``yumi_left_arm`` (7-DOF arm, vacuum tool, frames ``tcp_l`` and ``elbow_l``),
``omni_base`` (holonomic base: joints ``base_x``, ``base_y``, ``base_yaw`` from ``odom``), and
``plate_shelf`` (F/T sensor with a bordered plate on top; frames ``plate`` and ``plate_corner``).

Arrangements:
- ``arm_fixed`` (the paper's setup): the arm is bolted to the world, whose frame w is the arm's
  mounting surface; the base drives next to it carrying the shelf. The base joints are the
  uncertainty coordinates chi_u (the base pose, known only through the estimator).
- ``arm_on_base`` (the paper's future work): the arm is bolted on top of the base, the shelf stands
  in the world at the height of the base top. The base joints are controlled (10-DOF), or, when the
  base follows its own path, uncertainty coordinates.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import xml.etree.ElementTree as ET

from mobitasc.errors import RobotModelError

ARRANGEMENTS = ("arm_fixed", "arm_on_base")
ARM_JOINTS = ("joint_1_l", "joint_2_l", "joint_7_l", "joint_3_l", "joint_4_l", "joint_5_l", "joint_6_l")
BASE_JOINTS = ("base_x", "base_y", "base_yaw")
PARTS = ("yumi_left_arm", "omni_base", "plate_shelf")


@dataclasses.dataclass(frozen=True)
class Mount:
    """Where a part's root link is fixed: a parent link and an offset (xyz m, rpy rad)."""

    parent: str
    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)


def part_urdf(name: str) -> str:
    """The text of one shipped part URDF."""
    if name not in PARTS:
        raise RobotModelError(f"unknown robot part {name!r}; allowed: {', '.join(PARTS)}")
    return importlib.resources.files("mobitasc.robots").joinpath("urdf", f"{name}.urdf").read_text()


def base_top_height() -> float:
    """Height of the base's top surface above the floor (the ``odom`` frame), m."""
    root = ET.fromstring(part_urdf("omni_base"))
    for joint in root.iter("joint"):
        if joint.get("name") == "base_top_joint":
            return float(joint.find("origin").get("xyz").split()[2])
    raise RuntimeError("omni_base.urdf has no base_top_joint")


def arrangement_mounts(arrangement: str) -> dict[str, Mount]:
    """The mount of each part's root link for an arrangement."""
    if arrangement == "arm_fixed":
        return {
            "yumi_left_arm": Mount("world"),
            "omni_base": Mount("world", (0.0, 0.0, -base_top_height())),
            "plate_shelf": Mount("base_top"),
        }
    if arrangement == "arm_on_base":
        top = base_top_height()
        return {
            "omni_base": Mount("world"),
            "yumi_left_arm": Mount("base_top"),
            # The same place relative to the arm as the shelf of arm_fixed at the base's nominal pose.
            "plate_shelf": Mount("world", (0.42, 0.22, top)),
        }
    raise RobotModelError(f"unknown arrangement {arrangement!r}; allowed: {', '.join(ARRANGEMENTS)}")


def assemble_urdf(mounts: dict[str, Mount], name: str = "mobitasc_robot") -> str:
    """One URDF with root link ``world`` holding each named part at its mount."""
    robot = ET.Element("robot", name=name)
    ET.SubElement(robot, "link", name="world")
    for part, mount in mounts.items():
        root = ET.fromstring(part_urdf(part))
        links = [child for child in root if child.tag == "link"]
        joints = [child for child in root if child.tag == "joint"]
        children = {joint.find("child").get("link") for joint in joints}
        (part_root,) = [link.get("name") for link in links if link.get("name") not in children]
        robot.extend(links)
        robot.extend(joints)
        joint = ET.SubElement(robot, "joint", name=f"{mount.parent}_to_{part_root}", type="fixed")
        ET.SubElement(joint, "parent", link=mount.parent)
        ET.SubElement(joint, "child", link=part_root)
        ET.SubElement(joint, "origin", xyz=" ".join(map(repr, mount.xyz)), rpy=" ".join(map(repr, mount.rpy)))
    return ET.tostring(robot, encoding="unicode")


def arrangement_urdf(arrangement: str) -> str:
    """The assembled URDF of a named arrangement."""
    return assemble_urdf(arrangement_mounts(arrangement), name=f"mobitasc_{arrangement}")
