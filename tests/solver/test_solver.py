"""Solvers against closed-form (KKT) and brute-force references."""

import numpy as np
import pinocchio as pin
import pytest

from mobitasc.robots import ARM_JOINTS
from mobitasc.solver import Damping, JointLimitQP, WeightedPseudoInverse
from mobitasc.task import FeatureChain, TaskController
from mobitasc.task.limits import JointPositionLimit, JointVelocityLimit
from mobitasc.task.objectives import Manipulability, PlaneClearance, PreferredJointValue
from mobitasc.task.presets import shelf_corner_task
from mobitasc.task.spec import TaskSpecError
from tests.conftest import ARM_HOME, BASE_NOMINAL


def kkt_solution(A, b, weights, qdot_0):
    """min 1/2 (qdot - qdot_0)' W (qdot - qdot_0) s.t. A qdot = b, from the full KKT system."""
    n, m = A.shape[1], A.shape[0]
    kkt = np.block([[np.diag(weights), A.T], [A, np.zeros((m, m))]])
    rhs = np.r_[weights * qdot_0, b]
    return np.linalg.solve(kkt, rhs)[:n]


def test_weighted_pseudoinverse_meets_the_constraint_and_equals_kkt():
    rng = np.random.default_rng(0)
    for n, m in ((7, 6), (10, 6), (7, 3)):
        for _ in range(10):
            A, b = rng.normal(size=(m, n)), rng.normal(size=m)
            weights, qdot_0 = rng.uniform(0.1, 10, n), rng.normal(size=n)
            solver = WeightedPseudoInverse(weights, damping=Damping(threshold=0.0))
            qdot = solver.solve(A, b, np.zeros(n)).copy()
            assert np.abs(A @ qdot - b).max() < 1e-9
            assert np.allclose(qdot, kkt_solution(A, b, weights, np.zeros(n)), atol=1e-9)
            qdot_ns = solver.solve(A, b, np.zeros(n), qdot_0)
            assert np.abs(A @ qdot_ns - b).max() < 1e-9
            assert np.allclose(qdot_ns, kkt_solution(A, b, weights, qdot_0), atol=1e-9)


def test_weights_move_motion_between_base_and_arm(arm_on_base):
    chain = FeatureChain(shelf_corner_task(arm_on_base, control_base=True))
    q = np.r_[0.0, 0.0, 0.0, ARM_HOME]
    state = chain.update(q)
    b = np.array([0.1, 0.05, 0.0, 0.0, 0.0, 0.0])  # a translation of the TCP relative to the corner
    base_share = []
    for base_weight in (0.01, 1.0, 1e4):
        weights = np.r_[np.full(3, base_weight), np.ones(7)]
        qdot = WeightedPseudoInverse(weights).solve(state.A, b, q)
        assert np.abs(state.A @ qdot - b).max() < 1e-9
        base_share.append(np.linalg.norm(qdot[:3]) / np.linalg.norm(qdot))
    assert base_share[0] > 0.9 and base_share[2] < 0.05
    assert base_share[0] > base_share[1] > base_share[2]


def test_null_space_objectives_change_no_output(arm_fixed):
    controller = TaskController(shelf_corner_task(arm_fixed))
    chain = controller.chain
    q = ARM_HOME.copy()
    chain.update(chain.full_configuration(q, BASE_NOMINAL))
    elbow_plane = PlaneClearance(
        chain, "elbow_l", "plate", point=[0, 0, 0.5], normal=[0, 0, 1], min_distance=0.3, gain=2.0
    )
    redundant = PreferredJointValue(chain, "joint_7_l", value=0.0, gain=1.0)
    A, b = chain.A.copy(), np.array([0.02, -0.01, 0.03, 0.0, 0.1, 0.0])
    solver = WeightedPseudoInverse(np.ones(7))
    plain = solver.solve(A, b, q).copy()
    for objective in (elbow_plane, redundant):
        qdot_0 = objective.velocity().copy()
        assert np.linalg.norm(qdot_0) > 1e-3, "the objective should be active here"
        with_objective = solver.solve(A, b, q, qdot_0)
        assert np.abs(A @ with_objective - A @ plain).max() < 1e-9
        assert np.linalg.norm(with_objective - plain) > 1e-4


def test_elbow_clearance_raises_the_elbow_distance_in_closed_loop(arm_fixed):
    controller = TaskController(shelf_corner_task(arm_fixed))
    chain = controller.chain
    q = ARM_HOME.copy()
    chain.update(chain.full_configuration(q, BASE_NOMINAL))
    clearance = PlaneClearance(
        chain, "elbow_l", "plate", point=[0, 0, 0.5], normal=[0, 0, 1], min_distance=0.5, gain=20.0
    )
    controller.add_objective(clearance)
    y0 = chain.chi_f.copy()
    clearance.velocity()
    start = clearance.distance
    for _ in range(500):
        q = q + controller.step(q, BASE_NOMINAL, np.zeros(3), dt=0.004).qdot * 0.004
    assert clearance.distance > start + 0.005
    assert np.abs(chain.chi_f - y0).max() < 1e-3


def test_damping_bounds_qdot_at_a_singular_pose(arm_fixed):
    chain = FeatureChain(shelf_corner_task(arm_fixed))
    q = np.r_[BASE_NOMINAL, np.zeros(7)]  # the stretched arm: A loses rank
    state = chain.update(q)
    assert np.linalg.svd(state.A, compute_uv=False)[-1] < 1e-9
    damping = Damping(threshold=0.01, max_damping=0.05)
    rng = np.random.default_rng(2)
    for _ in range(20):
        b = rng.normal(size=6)
        b /= np.linalg.norm(b)
        solver = WeightedPseudoInverse(np.ones(7), damping=damping)
        qdot = solver.solve(state.A, b, q[3:])
        # Damped least squares: |qdot| <= |b| / (2 lambda) for W = I.
        assert np.linalg.norm(qdot) <= 1.0 / (2 * damping.max_damping) + 1e-9
        assert solver.damping_squared == pytest.approx(damping.max_damping**2)
    # Approaching the singularity, the undamped norm grows while the damped one stays bounded.
    b = np.linalg.svd(state.A)[0][:, -1]
    for scale in (1e-2, 1e-3, 1e-4):
        near = np.r_[BASE_NOMINAL, np.full(7, scale)]
        A = chain.update(near).A
        damped = np.linalg.norm(WeightedPseudoInverse(np.ones(7), damping=damping).solve(A, b, near[3:]))
        assert damped <= 1.0 / (2 * damping.max_damping) + 1e-9


def _log_manipulability(chain, q_full, length):
    """log det(Js Js^T) from Pinocchio's own frame Jacobian of the TCP: the reference for Manipulability."""
    chain.update(q_full)
    jacobian = pin.getFrameJacobian(chain.model, chain.data, chain.f2, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    scaled = jacobian[:, chain.controlled].copy()
    scaled[3:] *= length
    return np.linalg.slogdet(scaled @ scaled.T)[1]


def test_manipulability_gradient_equals_finite_differences(arm_fixed):
    chain = FeatureChain(shelf_corner_task(arm_fixed))
    objective = Manipulability(chain, "tcp_l", gain=1.0, length=0.3, max_speed=1e9)
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = ARM_HOME + rng.normal(scale=0.4, size=7)
        base = BASE_NOMINAL + rng.normal(scale=[0.1, 0.1, 0.5])
        chain.update(chain.full_configuration(q, base))
        gradient = objective.velocity().copy()
        assert objective.log_det == pytest.approx(
            _log_manipulability(chain, chain.full_configuration(q, base), 0.3), abs=1e-9
        )
        step = 1e-6
        finite = [
            (
                _log_manipulability(chain, chain.full_configuration(q + step * e, base), 0.3)
                - _log_manipulability(chain, chain.full_configuration(q - step * e, base), 0.3)
            )
            / (2 * step)
            for e in np.eye(7)
        ]
        assert np.abs(gradient - finite).max() < 1e-6 * max(1.0, np.abs(finite).max())
        # The base carries the whole arm: it changes neither the value nor the gradient.
        chain.update(chain.full_configuration(q, BASE_NOMINAL))
        assert np.allclose(objective.velocity(), gradient, rtol=0, atol=1e-9)


def test_manipulability_leads_the_arm_out_of_a_singularity_keeping_the_outputs(arm_fixed):
    controller = TaskController(shelf_corner_task(arm_fixed))
    chain = controller.chain
    q = np.radians([-23.0, -15.0, 83.0, 31.0, -89.0, 0.0, -49.0])  # where a campaign episode lost its can
    chain.update(chain.full_configuration(q, BASE_NOMINAL))
    objective = Manipulability(chain, "tcp_l", gain=0.05, max_speed=0.5)
    controller.add_objective(objective)
    y0, smin0 = chain.chi_f.copy(), np.linalg.svd(chain.A, compute_uv=False)[-1]
    for _ in range(500):
        q = q + controller.step(q, BASE_NOMINAL, np.zeros(3), dt=0.004).qdot * 0.004
        assert np.linalg.norm(objective.qdot_0) <= 0.5 + 1e-12
    assert np.linalg.svd(chain.A, compute_uv=False)[-1] > 2 * smin0
    assert np.abs(chain.chi_f - y0).max() < 1e-6


def test_manipulability_rejects_bad_parameters_and_prismatic_joints(arm_fixed, arm_on_base):
    chain = FeatureChain(shelf_corner_task(arm_fixed))
    with pytest.raises(TaskSpecError, match="gain: -1.0 must be finite and >= 0"):
        Manipulability(chain, "tcp_l", gain=-1.0)
    with pytest.raises(TaskSpecError, match=r"length: 0.0 must be > 0 \(m\)"):
        Manipulability(chain, "tcp_l", length=0.0)
    with pytest.raises(TaskSpecError, match="needs revolute joints"):
        Manipulability(FeatureChain(shelf_corner_task(arm_on_base, control_base=True)), "tcp_l")


def qp_for(robot, joints=ARM_JOINTS, weights=None):
    """A QP over ``joints`` and the robot's position (gain 10/s) and velocity limits of them."""
    index = robot.joint_indices(joints)
    weights = np.ones(len(joints)) if weights is None else weights
    limits = [
        JointPositionLimit(robot.position_lower[index], robot.position_upper[index], gain=10.0),
        JointVelocityLimit(robot.velocity_limit[index]),
    ]
    return JointLimitQP(weights), limits


def weighted_place_qp(robot, seed):
    """The place task's A at the home posture, a generator, random joint weights drawn from it and their QP."""
    A = FeatureChain(shelf_corner_task(robot)).update(np.r_[BASE_NOMINAL, ARM_HOME]).A.copy()
    rng = np.random.default_rng(seed)
    weights = rng.uniform(0.5, 2.0, 7)
    return A, rng, weights, *qp_for(robot, weights=weights)


def test_qp_equals_the_pseudoinverse_when_no_limit_is_active(arm_fixed):
    A, rng, weights, qp, limits = weighted_place_qp(arm_fixed, 4)
    for _ in range(10):
        b, qdot_0 = 0.05 * rng.normal(size=6), 0.05 * rng.normal(size=7)
        qdot = qp.solve(A, b, ARM_HOME, qdot_0, limits)
        assert not qp.active.any() and not qp.softened
        reference = WeightedPseudoInverse(weights, damping=Damping(threshold=0.0)).solve(A, b, ARM_HOME, qdot_0)
        assert np.allclose(qdot, reference, atol=1e-9)


def test_qp_respects_limits_and_keeps_outputs_hard_when_feasible(arm_fixed):
    chain = FeatureChain(shelf_corner_task(arm_fixed))
    A = chain.update(np.r_[BASE_NOMINAL, ARM_HOME]).A.copy()
    qp, limits = qp_for(arm_fixed)
    rng = np.random.default_rng(5)
    saw_active = saw_soft = False
    for scale in (0.3, 1.0, 3.0, 10.0):
        for _ in range(10):
            b = scale * rng.normal(size=6)
            qdot = qp.solve(A, b, ARM_HOME, None, limits)
            lower, upper = qp.bounds(ARM_HOME, limits)
            assert np.all(qdot <= upper + 1e-9) and np.all(qdot >= lower - 1e-9)
            if not qp.softened:
                assert np.abs(A @ qdot - b).max() < 1e-8
            saw_active |= bool(qp.active.any()) and not qp.softened
            saw_soft |= qp.softened
    assert saw_active and saw_soft


def test_qp_equals_daqp_on_the_same_problem_inside_and_at_the_bounds(arm_fixed):
    # Where the pseudoinverse's solution meets the bounds the solver returns it without daqp:
    # the same optimum as daqp's own on the QP written out here, active bounds or not.
    import daqp

    A, rng, weights, qp, limits = weighted_place_qp(arm_fixed, 6)
    solved = {True: 0, False: 0}
    for scale in (0.05, 0.3, 1.0, 2.0):
        for _ in range(10):
            b, qdot_0 = scale * rng.normal(size=6), 0.1 * rng.normal(size=7)
            qdot = qp.solve(A, b, ARM_HOME, qdot_0, limits)
            if qp.softened:
                continue
            lower, upper = qp.bounds(ARM_HOME, limits)
            sense = np.r_[np.zeros(7, dtype=np.int32), np.full(6, 5, dtype=np.int32)]
            reference, _, exitflag, _ = daqp.solve(
                np.diag(weights), -weights * qdot_0, A, np.r_[upper, b], np.r_[lower, b], sense
            )
            assert exitflag >= 0
            np.testing.assert_allclose(qdot, reference, atol=1e-9)
            solved[bool(qp.active.any())] += 1
    assert solved[True] > 0 and solved[False] > 0


def test_qp_slows_a_joint_before_its_position_limit(arm_fixed):
    qp, limits = qp_for(arm_fixed)
    j = ARM_JOINTS.index("joint_5_l")
    q = ARM_HOME.copy()
    q[j] = arm_fixed.position_upper[arm_fixed.joint_index("joint_5_l")] - 0.01
    _lower, upper = qp.bounds(q, limits)
    assert upper[j] == pytest.approx(10.0 * 0.01)
    A = np.zeros((1, 7))
    A[0, j] = 1.0
    qdot = qp.solve(A, np.array([1.0]), q, None, limits)  # asks 1 rad/s into the limit
    assert qp.softened and qdot[j] == pytest.approx(upper[j])
