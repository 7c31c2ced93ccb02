import importlib.util
import math
import pathlib

import numpy as np
import pytest

from mobitasc.robots import ARM_JOINTS, BASE_JOINTS, arrangement_urdf, load_arrangement, load_urdf, part_urdf

ROOT = pathlib.Path(__file__).resolve().parents[2]

# Standard DH of the YuMi left arm from docs/method.md (section 4): (theta0 deg, d m, a m, alpha deg) per joint.
DH = [
    (0, 0.100, 0.030, 90),
    (-180, 0, 0.030, 90),
    (0, 0.25156, 0.04188, -90),
    (-90, 0, 0.0405, -90),
    (180, 0.265, 0.027, -90),
    (180, 0, 0.027, -90),
    (0, 0.029, 0, 0),
]


def homogeneous(rot, pos):
    t = np.eye(4)
    t[:3, :3], t[:3, 3] = rot, pos
    return t


def dh_flange(q):
    r, p, y = 0.9781, -0.5716, 2.3180
    rz = np.array([[math.cos(y), -math.sin(y), 0], [math.sin(y), math.cos(y), 0], [0, 0, 1]])
    ry = np.array([[math.cos(p), 0, math.sin(p)], [0, 1, 0], [-math.sin(p), 0, math.cos(p)]])
    rx = np.array([[1, 0, 0], [0, math.cos(r), -math.sin(r)], [0, math.sin(r), math.cos(r)]])
    t = homogeneous(rz @ ry @ rx, [0.05355, 0.07250, 0.41492])
    for qi, (theta0, d, a, alpha) in zip(q, DH):
        th, al = qi + math.radians(theta0), math.radians(alpha)
        t = t @ np.array(
            [
                [math.cos(th), -math.sin(th) * math.cos(al), math.sin(th) * math.sin(al), a * math.cos(th)],
                [math.sin(th), math.cos(th) * math.cos(al), -math.cos(th) * math.sin(al), a * math.sin(th)],
                [0, math.sin(al), math.cos(al), d],
                [0, 0, 0, 1],
            ]
        )
    return t


def test_shipped_urdfs_match_their_generator():
    spec = importlib.util.spec_from_file_location("generate_urdf", ROOT / "tools" / "generate_urdf.py")
    generator = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(generator)
    for name, build in generator.PARTS.items():
        assert part_urdf(name.removesuffix(".urdf")) == build(), f"{name} is stale: run tools/generate_urdf.py"


def test_arm_forward_kinematics_matches_the_dh_model(arm_fixed):
    rng = np.random.default_rng(3)
    arm = arm_fixed.joint_indices(ARM_JOINTS)
    for _ in range(20):
        q = arm_fixed.neutral()
        q[arm] = rng.uniform(arm_fixed.position_lower[arm], arm_fixed.position_upper[arm])
        pose = arm_fixed.frame_pose(q, "link_7_l")
        expected = dh_flange(q[arm])
        assert np.allclose(pose.translation, expected[:3, 3], atol=1e-9)
        assert np.allclose(pose.rotation, expected[:3, :3], atol=1e-9)
    assert np.allclose(
        arm_fixed.frame_pose(arm_fixed.neutral(), "link_7_l").translation, [0.5646, -0.0007, 0.4174], atol=1e-4
    )


def test_limits_are_the_yumi_table_in_si_units(arm_fixed):
    j2 = arm_fixed.joint_index("joint_2_l")
    assert arm_fixed.position_lower[j2] == pytest.approx(math.radians(-143.5))
    assert arm_fixed.position_upper[j2] == pytest.approx(math.radians(43.5))
    j4 = arm_fixed.joint_index("joint_4_l")
    assert arm_fixed.velocity_limit[j4] == pytest.approx(math.radians(400))
    assert arm_fixed.velocity_limit[arm_fixed.joint_index("base_x")] == pytest.approx(0.6)


def test_tcp_is_the_tool_length_beyond_the_flange(arm_fixed):
    q = arm_fixed.neutral()
    flange, tcp = arm_fixed.frame_pose(q, "link_7_l"), arm_fixed.frame_pose(q, "tcp_l")
    assert np.linalg.norm(tcp.translation - flange.translation) == pytest.approx(0.007 + 0.09)


@pytest.mark.parametrize("arrangement", ["arm_fixed", "arm_on_base"])
def test_arrangements_share_the_parts(arrangement):
    robot = load_arrangement(arrangement)
    assert set(robot.joint_names) == set(ARM_JOINTS + BASE_JOINTS)
    q = robot.neutral()
    before = {f: robot.frame_pose(q, f).translation.copy() for f in ("plate_corner", "tcp_l")}
    q[robot.joint_index("base_x")] = 0.1
    after = {f: robot.frame_pose(q, f).translation for f in ("plate_corner", "tcp_l")}
    moved = "plate_corner" if arrangement == "arm_fixed" else "tcp_l"
    still = "tcp_l" if arrangement == "arm_fixed" else "plate_corner"
    assert np.allclose(after[moved] - before[moved], [0.1, 0, 0])
    assert np.allclose(after[still], before[still])


def test_a_user_urdf_loads_from_a_file(tmp_path):
    path = tmp_path / "mine.urdf"
    path.write_text(arrangement_urdf("arm_fixed"))
    robot = load_urdf(path)
    assert robot.nq == 10
    with pytest.raises(ValueError, match="unknown joint 'nope'"):
        robot.joint_index("nope")


def test_plate_inner_size_follows_the_shelf_geometry():
    # From the shipped part: a 0.30 m plate with 1 cm borders on every side.
    for arrangement in ("arm_fixed", "arm_on_base"):
        assert load_arrangement(arrangement).plate_inner_size() == pytest.approx(0.30 - 2 * 0.01, abs=1e-12)
