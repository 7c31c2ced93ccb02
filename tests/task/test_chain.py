"""Feature coordinates and the Jacobians of the loop closure against independent truth."""

import math

import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from mobitasc.robots import load_urdf
from mobitasc.task import FeatureChain, TaskSpec
from mobitasc.task.presets import shelf_corner_task


def random_configuration(robot, rng):
    q = rng.uniform(np.maximum(robot.position_lower, -1.5), np.minimum(robot.position_upper, 1.5))
    return q


def chi_f_reference(robot, q, f1, f2):
    """chi_f from Pinocchio poses and scipy's intrinsic ZYX Euler angles (independent of the chain)."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)
    rel = data.oMf[robot.model.getFrameId(f1)].actInv(data.oMf[robot.model.getFrameId(f2)])
    return np.r_[rel.translation, Rotation.from_matrix(rel.rotation).as_euler("ZYX")]


def finite_difference(robot, q, f1, f2, h=1e-6):
    columns = []
    for i in range(robot.nq):
        step = np.zeros(robot.nq)
        step[i] = h
        diff = chi_f_reference(robot, q + step, f1, f2) - chi_f_reference(robot, q - step, f1, f2)
        diff[3:] = (diff[3:] + math.pi) % (2 * math.pi) - math.pi
        columns.append(diff / (2 * h))
    return np.column_stack(columns)


@pytest.mark.parametrize(
    "arrangement,control_base", [("arm_fixed", False), ("arm_on_base", True), ("arm_on_base", False)]
)
def test_a_and_b_equal_finite_differences(request, arrangement, control_base):
    robot = request.getfixturevalue(arrangement)
    spec = shelf_corner_task(robot, control_base=control_base)
    chain = FeatureChain(spec)
    rng = np.random.default_rng(7)
    checked = 0
    while checked < 10:
        q = random_configuration(robot, rng)
        state = chain.update(q)
        if abs(state.chi_f[4]) > 1.3:  # keep away from gimbal lock, where chi_f has no derivative
            continue
        assert np.allclose(state.chi_f, chi_f_reference(robot, q, "plate_corner", "tcp_l"), atol=1e-12)
        numeric = finite_difference(robot, q, "plate_corner", "tcp_l")
        a_ref = numeric[:, chain.controlled]
        b_ref = -numeric[:, chain.uncertain]
        scale = max(1.0, np.abs(numeric).max())
        assert np.abs(state.A - a_ref).max() <= 1e-6 * scale
        if chain.uncertain.size:
            assert np.abs(state.B - b_ref).max() <= 1e-6 * scale
        checked += 1


def test_loop_closure_holds_with_the_papers_matrices(arm_fixed):
    """Jq qdot + Jf chi_f_dot + Ju chi_u_dot = 0 along a random motion, chi_f_dot by finite differences."""
    spec = shelf_corner_task(arm_fixed)
    chain = FeatureChain(spec)
    rng = np.random.default_rng(11)
    q = random_configuration(arm_fixed, rng)
    direction = rng.normal(size=arm_fixed.nq)
    h = 1e-6
    chi_dot = (
        chi_f_reference(arm_fixed, q + h * direction, "plate_corner", "tcp_l")
        - chi_f_reference(arm_fixed, q - h * direction, "plate_corner", "tcp_l")
    ) / (2 * h)
    chain.update(q)
    residual = chain.jq() @ direction[chain.controlled] + chain.jf() @ chi_dot + chain.ju() @ direction[chain.uncertain]
    assert np.abs(residual).max() < 1e-7
    a = -np.linalg.solve(chain.jf(), chain.jq())
    assert np.allclose(a, chain.A, atol=1e-12)
    assert np.allclose(np.linalg.solve(chain.jf(), chain.ju()), chain.B, atol=1e-12)


CARTESIAN_ROBOT = """<robot name="cartesian">
<link name="world"/><link name="f1"/><link name="lx"/><link name="ly"/><link name="lz"/><link name="ra"/><link name="rb"/><link name="f2"/>
<joint name="to_f1" type="fixed"><parent link="world"/><child link="f1"/><origin xyz="1 2 3" rpy="0 0 0"/></joint>
<joint name="x" type="prismatic"><parent link="world"/><child link="lx"/><axis xyz="1 0 0"/><limit lower="-9" upper="9" velocity="1" effort="1"/></joint>
<joint name="y" type="prismatic"><parent link="lx"/><child link="ly"/><axis xyz="0 1 0"/><limit lower="-9" upper="9" velocity="1" effort="1"/></joint>
<joint name="z" type="prismatic"><parent link="ly"/><child link="lz"/><axis xyz="0 0 1"/><limit lower="-9" upper="9" velocity="1" effort="1"/></joint>
<joint name="yaw" type="revolute"><parent link="lz"/><child link="ra"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
<joint name="pitch" type="revolute"><parent link="ra"/><child link="rb"/><axis xyz="0 1 0"/><limit lower="-1.5" upper="1.5" velocity="1" effort="1"/></joint>
<joint name="roll" type="revolute"><parent link="rb"/><child link="f2"/><axis xyz="1 0 0"/><limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
</robot>"""


def test_chi_f_of_known_poses_and_identity_a():
    """A robot whose joints are exactly the feature coordinates: chi_f = q - offset and A = I."""
    robot = load_urdf(CARTESIAN_ROBOT)
    joints = ("x", "y", "z", "yaw", "pitch", "roll")
    chain = FeatureChain(TaskSpec(robot, o1="f1", f1="f1", o2="f2", f2="f2", controlled_joints=joints))
    for q in ([1.0, 2.0, 3.0, 0.0, 0.0, 0.0], [1.5, 1.0, 3.2, 0.3, -0.7, 1.1], [0.0, 0.0, 0.0, -2.0, 1.2, -2.5]):
        q = np.array(q)
        state = chain.update(q)
        assert np.allclose(state.chi_f, q - [1, 2, 3, 0, 0, 0], atol=1e-12)
        assert np.allclose(state.A, np.eye(6), atol=1e-12)
