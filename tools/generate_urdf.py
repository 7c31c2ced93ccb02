"""Write the robot part URDFs shipped in ``src/mobitasc/robots/urdf`` from their numbers.

The arm numbers are the public YuMi (IRB 14000) left arm, as tabled in the public YuMi URDFs (BSD) and docs/method.md.
Links are meshless: a cylinder from each joint origin to the next, which is enough for contact
and for the elbow-clearance task. Run ``python tools/generate_urdf.py`` after changing a number;
``tests/test_robots.py`` checks the shipped files still match this script.
"""

from __future__ import annotations

import math
import pathlib
import sys

import numpy as np

OUT = pathlib.Path(__file__).resolve().parents[1] / "src" / "mobitasc" / "robots" / "urdf"
DEG = math.pi / 180.0
HALF_PI = math.pi / 2

# (joint, child link, xyz, rpy, lower deg, upper deg, vmax deg/s, child mass kg, link radius m)
ARM_LEFT = [
    ("joint_1_l", "link_1_l", (0.05355, 0.07250, 0.41492), (0.9781, -0.5716, 2.3180), -168.5, 168.5, 180, 1.68, 0.045),
    ("joint_2_l", "link_2_l", (0.03, 0.0, 0.1), (HALF_PI, 0.0, 0.0), -143.5, 43.5, 180, 1.17, 0.045),
    ("joint_7_l", "link_3_l", (-0.03, 0.17283, 0.0), (-HALF_PI, 0.0, 0.0), -168.5, 168.5, 180, 1.75, 0.04),
    ("joint_3_l", "link_4_l", (-0.04188, 0.0, 0.07873), (HALF_PI, -HALF_PI, 0.0), -123.5, 80.0, 180, 1.22, 0.04),
    ("joint_4_l", "link_5_l", (0.0405, 0.16461, 0.0), (-HALF_PI, 0.0, 0.0), -290.0, 290.0, 400, 0.57, 0.035),
    ("joint_5_l", "link_6_l", (-0.027, 0.0, 0.10039), (HALF_PI, 0.0, 0.0), -88.0, 138.0, 400, 0.61, 0.03),
    ("joint_6_l", "link_7_l", (0.027, 0.029, 0.0), (-HALF_PI, 0.0, 0.0), -229.0, 229.0, 400, 0.23, 0.025),
]
FLANGE_TO_TOOL = ((0.0, 0.0, 0.007), (0.0, 0.0, math.pi))
SUCTION_LENGTH = 0.09  # tool base to suction-cup lip (the TCP), m
SUCTION_RADIUS = 0.018
TOOL_MASS = 0.25

BASE_SIZE = (0.60, 0.50, 0.45)  # body box, m
BASE_BOTTOM = 0.08  # wheel clearance, m
BASE_MASS = 60.0
BASE_VMAX, BASE_WMAX = 0.6, 0.5  # m/s, rad/s

PLATE_SIZE = 0.30  # square plate, outer edge, m
PLATE_THICKNESS = 0.008
BORDER_HEIGHT, BORDER_THICKNESS = 0.04, 0.01
FT_HEIGHT, FT_RADIUS = 0.0357, 0.02  # ATI Mini40 body
PLATE_MASS, BORDER_MASS = 0.55, 0.08


def fmt(values) -> str:
    return " ".join(f"{float(v):.10g}" for v in values)


def rpy_matrix(rpy) -> np.ndarray:
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    return rz @ ry @ rx


def matrix_rpy(rot: np.ndarray) -> tuple[float, float, float]:
    pitch = math.asin(max(-1.0, min(1.0, -rot[2, 0])))
    return math.atan2(rot[2, 1], rot[2, 2]), pitch, math.atan2(rot[1, 0], rot[0, 0])


def cylinder_between(start, end, radius) -> str:
    """A cylinder whose axis joins two points of a link frame."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    axis = end - start
    length = float(np.linalg.norm(axis))
    z = axis / length
    helper = np.array([1.0, 0, 0]) if abs(z[0]) < 0.9 else np.array([0, 1.0, 0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    rot = np.column_stack([x, np.cross(z, x), z])
    geometry = f'<geometry><cylinder radius="{radius}" length="{length:.6f}"/></geometry>'
    origin = f'<origin xyz="{fmt((start + end) / 2)}" rpy="{fmt(matrix_rpy(rot))}"/>'
    return f"<visual>{origin}{geometry}</visual><collision>{origin}{geometry}</collision>"


def inertial(mass, com, box) -> str:
    a, b, c = box
    ixx, iyy, izz = mass * (b * b + c * c) / 12, mass * (a * a + c * c) / 12, mass * (a * a + b * b) / 12
    return (
        f'<inertial><origin xyz="{fmt(com)}" rpy="0 0 0"/><mass value="{mass}"/>'
        f'<inertia ixx="{ixx:.6g}" ixy="0" ixz="0" iyy="{iyy:.6g}" iyz="0" izz="{izz:.6g}"/></inertial>'
    )


def box_element(size, center) -> str:
    geometry = f'<geometry><box size="{fmt(size)}"/></geometry>'
    origin = f'<origin xyz="{fmt(center)}" rpy="0 0 0"/>'
    return f"<visual>{origin}{geometry}</visual><collision>{origin}{geometry}</collision>"


def fixed_joint(name, parent, child, xyz=(0, 0, 0), rpy=(0, 0, 0)) -> str:
    return (
        f'<joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/></joint>'
    )


def arm_urdf() -> str:
    parts = ['<robot name="yumi_left_arm">', '<link name="yumi_body"/>']
    parent = "yumi_body"
    for index, (joint, link, xyz, rpy, lo, hi, vmax, mass, radius) in enumerate(ARM_LEFT):
        parts.append(
            f'<joint name="{joint}" type="revolute"><parent link="{parent}"/><child link="{link}"/>'
            f'<origin xyz="{fmt(xyz)}" rpy="{fmt(rpy)}"/><axis xyz="0 0 1"/>'
            f'<limit lower="{lo * DEG:.10g}" upper="{hi * DEG:.10g}" velocity="{vmax * DEG:.10g}" effort="40"/></joint>'
        )
        next_origin = ARM_LEFT[index + 1][2] if index + 1 < len(ARM_LEFT) else (0.0, 0.0, FLANGE_TO_TOOL[0][2])
        length = max(float(np.linalg.norm(next_origin)), 0.02)
        com = np.asarray(next_origin) / 2
        parts.append(
            f'<link name="{link}">{inertial(mass, com, (2 * radius, 2 * radius, length))}'
            f"{cylinder_between((0, 0, 0), next_origin, radius) if np.linalg.norm(next_origin) > 1e-9 else ''}</link>"
        )
        parent = link
    parts.append(
        f'<link name="tool_l">{inertial(TOOL_MASS, (0, 0, SUCTION_LENGTH / 2), (0.04, 0.04, SUCTION_LENGTH))}'
        f"{cylinder_between((0, 0, 0), (0, 0, SUCTION_LENGTH), SUCTION_RADIUS)}</link>"
    )
    parts.append(fixed_joint("flange_tool_l", "link_7_l", "tool_l", *FLANGE_TO_TOOL))
    parts.append('<link name="tcp_l"/>')
    parts.append(fixed_joint("tool_tcp_l", "tool_l", "tcp_l", (0, 0, SUCTION_LENGTH)))
    # The elbow point that the redundancy task keeps clear of the shelf borders.
    parts.append('<link name="elbow_l"/>')
    parts.append(fixed_joint("elbow_point_l", "link_4_l", "elbow_l"))
    parts.append("</robot>")
    return "\n".join(parts) + "\n"


def base_urdf() -> str:
    _lx, _ly, lz = BASE_SIZE
    top = BASE_BOTTOM + lz
    parts = ['<robot name="omni_base">', '<link name="odom"/>']
    for joint, parent, child, kind, axis, limit, vmax in (
        ("base_x", "odom", "base_x_link", "prismatic", "1 0 0", 50.0, BASE_VMAX),
        ("base_y", "base_x_link", "base_y_link", "prismatic", "0 1 0", 50.0, BASE_VMAX),
        ("base_yaw", "base_y_link", "base_link", "revolute", "0 0 1", 10 * math.pi, BASE_WMAX),
    ):
        parts.append(
            f'<joint name="{joint}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="{axis}"/>'
            f'<limit lower="{-limit:.10g}" upper="{limit:.10g}" velocity="{vmax}" effort="500"/></joint>'
        )
        if child != "base_link":
            parts.append(f'<link name="{child}">{inertial(0.01, (0, 0, 0), (0.01, 0.01, 0.01))}</link>')
    center = (0.0, 0.0, BASE_BOTTOM + lz / 2)
    parts.append(
        f'<link name="base_link">{inertial(BASE_MASS, center, BASE_SIZE)}{box_element(BASE_SIZE, center)}</link>'
    )
    # Where the shelf or the arm is bolted on, the IMU (aligned with the base) and the roof-camera marker.
    for name, xyz in (("base_top", (0, 0, top)), ("imu_link", (0.0, 0.0, top - 0.05)), ("marker", (0, 0, top))):
        parts.append(f'<link name="{name}"/>')
        parts.append(fixed_joint(f"{name}_joint", "base_link", name, xyz))
    parts.append("</robot>")
    return "\n".join(parts) + "\n"


def shelf_urdf() -> str:
    half = PLATE_SIZE / 2
    plate_top = PLATE_THICKNESS
    parts = ['<robot name="plate_shelf">', '<link name="shelf_mount"/>']
    parts.append(
        f'<link name="ft_body">{inertial(0.05, (0, 0, FT_HEIGHT / 2), (0.04, 0.04, FT_HEIGHT))}'
        f"{cylinder_between((0, 0, 0), (0, 0, FT_HEIGHT), FT_RADIUS)}</link>"
    )
    parts.append(fixed_joint("mount_ft", "shelf_mount", "ft_body"))
    # The F/T sensor's measuring frame is the plate frame: origin on the sensor's top face.
    plate = [box_element((PLATE_SIZE, PLATE_SIZE, PLATE_THICKNESS), (0, 0, PLATE_THICKNESS / 2))]
    wall_z = plate_top + BORDER_HEIGHT / 2
    t = BORDER_THICKNESS
    for size, center in (
        ((PLATE_SIZE, t, BORDER_HEIGHT), (0, -half + t / 2, wall_z)),
        ((PLATE_SIZE, t, BORDER_HEIGHT), (0, half - t / 2, wall_z)),
        ((t, PLATE_SIZE - 2 * t, BORDER_HEIGHT), (-half + t / 2, 0, wall_z)),
        ((t, PLATE_SIZE - 2 * t, BORDER_HEIGHT), (half - t / 2, 0, wall_z)),
    ):
        plate.append(box_element(size, center))
    mass = PLATE_MASS + 4 * BORDER_MASS
    parts.append(
        f'<link name="plate">{inertial(mass, (0, 0, 0.012), (PLATE_SIZE, PLATE_SIZE, 0.02))}{"".join(plate)}</link>'
    )
    parts.append(fixed_joint("ft_plate", "ft_body", "plate", (0, 0, FT_HEIGHT)))
    # f1: the inner corner of the -x and -y borders, on the plate's top surface, axes along the plate.
    inner = half - t
    parts.append('<link name="plate_corner"/>')
    parts.append(fixed_joint("plate_corner_joint", "plate", "plate_corner", (-inner, -inner, plate_top)))
    parts.append("</robot>")
    return "\n".join(parts) + "\n"


PARTS = {"yumi_left_arm.urdf": arm_urdf, "omni_base.urdf": base_urdf, "plate_shelf.urdf": shelf_urdf}


def main() -> int:
    OUT.mkdir(parents=True, exist_ok=True)
    for name, build in PARTS.items():
        (OUT / name).write_text(build())
        print(f"wrote {OUT / name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
