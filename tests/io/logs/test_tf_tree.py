"""The URDF's TF edges compose to Pinocchio's forward kinematics of the same URDF."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from mobitasc.errors import RobotModelError
from mobitasc.io.logs.tf_tree import TfTree, rpy_quaternion
from mobitasc.robots import ARM_JOINTS, ARRANGEMENTS, BASE_JOINTS, load_arrangement


def _se3(translation, rotation) -> pin.SE3:
    x, y, z, w = rotation
    return pin.SE3(pin.Quaternion(w, x, y, z).matrix(), np.asarray(translation, dtype=float))


def _world_poses(edges) -> dict[str, pin.SE3]:
    """Each frame's pose in world, composing the edges (parent, child, translation, rotation) down the tree."""
    children = {}
    for parent, child, translation, rotation in edges:
        children.setdefault(parent, []).append((child, _se3(translation, rotation)))
    poses, todo = {"world": pin.SE3.Identity()}, ["world"]
    while todo:
        parent = todo.pop()
        for child, edge in children.get(parent, []):
            poses[child] = poses[parent] * edge
            todo.append(child)
    return poses


@pytest.mark.parametrize("arrangement", ARRANGEMENTS)
def test_the_edges_compose_to_pinocchio_fk_at_every_link(arrangement):
    robot = load_arrangement(arrangement)
    tree = TfTree(robot.urdf)
    joints = (*ARM_JOINTS, *BASE_JOINTS)
    moving = tree.joint_transforms(joints)
    data = robot.model.createData()
    rng = np.random.default_rng(11)
    for _ in range(20):
        q = rng.uniform(-2.5, 2.5, robot.nq)
        values = q[robot.joint_indices(joints)]
        poses = _world_poses(tree.static_transforms() + moving(values))
        assert set(poses) == set(tree.links)  # one tree, every link reached from world
        pin.framesForwardKinematics(robot.model, data, q)
        for link in tree.links:
            expected = data.oMf[robot.frame_id(link)]
            assert np.allclose(poses[link].translation, expected.translation, atol=1e-12), link
            assert np.allclose(poses[link].rotation, expected.rotation, atol=1e-12), link


def test_rpy_is_about_the_fixed_axes_as_in_urdf():
    rng = np.random.default_rng(5)
    for roll, pitch, yaw in rng.uniform(-3, 3, (10, 3)):
        x, y, z, w = rpy_quaternion(roll, pitch, yaw)
        assert np.allclose(pin.Quaternion(w, x, y, z).matrix(), pin.rpy.rpyToMatrix(roll, pitch, yaw), atol=1e-14)


def test_a_joint_the_tree_cannot_move_is_named():
    tree = TfTree(load_arrangement().urdf)
    with pytest.raises(RobotModelError, match=r"no moving joint 'tool_tcp_l', 'elbow'; moving joints: joint_1_l"):
        tree.joint_transforms(["joint_1_l", "tool_tcp_l", "elbow"])
    floating = '<robot name="f"><link name="a"/><link name="b"/><joint name="j" type="floating">'
    with pytest.raises(RobotModelError, match=r"joint 'j': type 'floating' .* allowed: fixed, revolute"):
        TfTree(floating + '<parent link="a"/><child link="b"/></joint></robot>')
