"""Closed loops on a kinematic model (qdot integrated exactly as commanded)."""

import math

import numpy as np
import pytest

from mobitasc.task import ForceConstraint, ImpedanceConstraint, PIConstraint, TaskController, VelocityConstraint
from mobitasc.task.presets import shelf_corner_task
from tests.conftest import ARM_HOME, BASE_NOMINAL

DT = 0.004
# Above the plate corner, tool pointing down (f2's z opposite to f1's).
HOLD = np.array([0.10, 0.10, 0.15, 0.0, 0.0, math.pi])


def holding_controller(spec, feedforward=True, stiffness=100.0):
    controller = TaskController(spec, feedforward=feedforward)
    for name, value in zip(spec.outputs, HOLD):
        if name in ("x", "y", "z"):
            constraint = ImpedanceConstraint(M=1.0, D=2 * math.sqrt(stiffness), K=stiffness, reference=value)
        else:
            constraint = PIConstraint(kp=10.0, ki=1.0, reference=value)
        controller.constraints.set(name, constraint)
    return controller


def circle(t, radius=0.1, speed=0.3, center=BASE_NOMINAL):
    w = speed / radius
    pose = center + np.array([radius * math.cos(w * t), radius * math.sin(w * t), 0.0])
    rate = np.array([-radius * w * math.sin(w * t), radius * w * math.cos(w * t), 0.0])
    return pose, rate


def settle(controller, q, seconds=1.5):
    for _ in range(int(seconds / DT)):
        q = q + controller.step(q, BASE_NOMINAL, np.zeros(3), dt=DT).qdot * DT
    return q


def position_error(controller):
    return np.linalg.norm(controller.chain.chi_f[:3] - HOLD[:3])


def test_impedance_converges_at_the_rate_its_gains_imply(arm_fixed):
    spec = shelf_corner_task(arm_fixed)
    controller = holding_controller(spec)
    q = settle(controller, ARM_HOME.copy())
    assert position_error(controller) < 1e-5
    M, K, zeta, e0 = 1.0, 25.0, 0.4, 0.02
    D = 2 * zeta * math.sqrt(K * M)
    controller.constraints.set("x", ImpedanceConstraint(M=M, D=D, K=K, reference=HOLD[0] + e0))
    wn = math.sqrt(K / M)
    wd = wn * math.sqrt(1 - zeta**2)
    worst = 0.0
    for k in range(1, int(2.0 / DT)):
        q = q + controller.step(q, BASE_NOMINAL, np.zeros(3), dt=DT).qdot * DT
        t = k * DT
        # M e'' + D e' + K e = 0 with e(0) = -e0, e'(0) = 0
        expected = (
            -e0 * math.exp(-zeta * wn * t) * (math.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * math.sin(wd * t))
        )
        worst = max(worst, abs((controller.chain.chi_f[0] - HOLD[0] - e0) - expected))
    assert worst < 0.03 * e0


def test_pi_rotation_converges_exponentially_at_kp(arm_fixed):
    spec = shelf_corner_task(arm_fixed)
    controller = holding_controller(spec)
    q = settle(controller, ARM_HOME.copy())
    kp, e0 = 5.0, 0.1
    controller.constraints.set("phi", PIConstraint(kp=kp, reference=HOLD[3] + e0))
    worst = 0.0
    for k in range(1, int(1.0 / DT)):
        q = q + controller.step(q, BASE_NOMINAL, np.zeros(3), dt=DT).qdot * DT
        expected = -e0 * math.exp(-kp * k * DT)
        worst = max(worst, abs(controller.chain.chi_f[3] - HOLD[3] - e0 - expected))
    assert worst < 0.03 * e0


def test_force_constraint_regulates_contact_force_on_a_spring_surface(arm_fixed):
    spec = shelf_corner_task(arm_fixed)
    controller = holding_controller(spec)
    q = settle(controller, ARM_HOME.copy())
    surface, stiffness, f_ref = HOLD[2] - 0.01, 2000.0, 5.0
    z_index = spec.outputs.index("z")
    force = np.zeros(6)
    controller.constraints.set("z", VelocityConstraint(-0.02))
    forces = []
    for _ in range(int(4.0 / DT)):
        z = controller.chain.chi_f[2]
        force[z_index] = stiffness * max(0.0, surface - z)  # the surface pushes f2 up
        if force[z_index] > 4.0 and not isinstance(controller.constraints.kinds[z_index], ForceConstraint):
            controller.constraints.set("z", ForceConstraint(force_reference=f_ref, M=1.0, D=400.0))
        q = q + controller.step(q, BASE_NOMINAL, np.zeros(3), force=force, dt=DT).qdot * DT
        forces.append(force[z_index])
    assert isinstance(controller.constraints.kinds[z_index], ForceConstraint)
    assert abs(np.mean(forces[-100:]) - f_ref) < 0.01


def test_switching_is_bumpless_and_resets_the_integral(arm_fixed):
    spec = shelf_corner_task(arm_fixed)
    controller = holding_controller(spec)
    q = settle(controller, ARM_HOME.copy(), seconds=0.5)
    controller.constraints.set("y", VelocityConstraint(0.05))
    for _ in range(50):
        q = q + controller.step(q, BASE_NOMINAL, np.zeros(3), dt=DT).qdot * DT
    before = controller.step(q, BASE_NOMINAL, np.zeros(3), dt=DT).yd_dot[1]
    controller.constraints.set("y", ImpedanceConstraint(M=1.0, D=20.0, K=100.0))  # hold here
    after = controller.step(q, BASE_NOMINAL, np.zeros(3), dt=DT).yd_dot[1]
    assert before == pytest.approx(0.05)
    assert abs(after - before) < 0.05 * 0.1  # one step of the impedance, no jump to zero
    controller.constraints.set("psi", PIConstraint(kp=1.0, ki=5.0))
    assert controller.constraints.integral[5] == 0.0


def track_circle(controller, q, seconds=6.0):
    errors = []
    for k in range(int(seconds / DT)):
        pose, rate = circle(k * DT)
        q = q + controller.step(q, pose, rate, dt=DT).qdot * DT
        errors.append(position_error(controller))
    return np.array(errors)


def test_moving_base_tracked_within_a_millimetre_with_feedforward_and_lagging_without(arm_fixed):
    spec = shelf_corner_task(arm_fixed)
    with_ff = track_circle(holding_controller(spec, feedforward=True), ARM_HOME.copy())
    without_ff = track_circle(holding_controller(spec, feedforward=False), ARM_HOME.copy())
    settled = slice(int(3.0 / DT), None)
    assert with_ff[settled].max() < 1e-3
    assert without_ff[settled].mean() > 10e-3  # the lag of a stiff impedance chasing 0.3 m/s


def test_both_arrangements_run_the_same_task_specification(arm_fixed, arm_on_base):
    # arm_on_base with the base driving its own path: the base pose is the uncertainty coordinate.
    for robot in (arm_fixed, arm_on_base):
        controller = holding_controller(shelf_corner_task(robot))
        q = ARM_HOME.copy()
        if robot is arm_on_base:
            center = np.zeros(3)
            errors = []
            for k in range(int(3.0 / DT)):
                pose, rate = circle(k * DT, radius=0.05, speed=0.1, center=center)
                q = q + controller.step(q, pose, rate, dt=DT).qdot * DT
                errors.append(position_error(controller))
        else:
            errors = track_circle(controller, q, seconds=5.0)
        assert max(errors[-200:]) < 1e-3
    # arm_on_base with the base controlled: 10 DOF, the same outputs and constraints.
    spec10 = shelf_corner_task(arm_on_base, control_base=True)
    controller = holding_controller(spec10)
    q = np.r_[np.zeros(3), ARM_HOME]
    for _ in range(int(3.0 / DT)):
        q = q + controller.step(q, dt=DT).qdot * DT
    assert position_error(controller) < 1e-4
    assert np.linalg.norm(q[:2]) > 1e-3  # the base took part in the motion


def test_track_moves_position_references_only(arm_fixed):
    controller = holding_controller(shelf_corner_task(arm_fixed))
    controller.constraints.set("z", VelocityConstraint(-0.01))
    reference, rate = HOLD + 0.01, np.full(6, 0.02)
    controller.constraints.track(reference, rate)
    params = controller.constraints.params
    assert np.allclose(params[[0, 1, 3, 4, 5], 6], reference[[0, 1, 3, 4, 5]])
    assert np.allclose(params[[0, 1, 3, 4, 5], 7], 0.02)
    assert params[2, 7] == -0.01  # the velocity search keeps its own rate


def test_the_track_kernel_equals_boolean_indexing_and_rejects_bad_values():
    from mobitasc.task.constraints import track_kernel

    rng = np.random.default_rng(5)
    for _ in range(50):
        params = rng.normal(size=(6, 8))
        positional = rng.random(6) < 0.5
        reference, rate = rng.normal(size=6), rng.normal(size=6)
        expected = params.copy()
        expected[positional, 6], expected[positional, 7] = reference[positional], rate[positional]
        assert track_kernel(params, positional, reference, rate)
        assert np.array_equal(params, expected)
        before = params.copy()
        reference[rng.integers(6)] = rng.choice([np.nan, np.inf])
        assert not track_kernel(params, positional, reference, rate)
        assert not track_kernel(params, positional, rate[:5], rate[:5])
        assert np.array_equal(params, before)  # nothing written


def test_track_rejects_non_finite_or_missing_values(arm_fixed):
    from mobitasc.task.spec import TaskSpecError

    controller = holding_controller(shelf_corner_task(arm_fixed))
    with pytest.raises(TaskSpecError, match="finite"):
        controller.constraints.track(np.full(6, np.nan), np.zeros(6))
    with pytest.raises(TaskSpecError, match="6 finite values"):
        controller.constraints.track(np.zeros(5), np.zeros(5))
