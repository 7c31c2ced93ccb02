"""TaskController: bad cycle input named in one line, any Solver and Objective accepted."""

import numpy as np
import pytest

from mobitasc.errors import TaskSpecError
from mobitasc.solver import Solver, WeightedPseudoInverse
from mobitasc.task import ForceConstraint, TaskController, VelocityConstraint
from mobitasc.task.presets import shelf_corner_task
from tests.conftest import ARM_HOME, BASE_NOMINAL


def test_step_rejects_bad_input_naming_the_argument(arm_fixed):
    controller = TaskController(shelf_corner_task(arm_fixed))
    good = dict(q=ARM_HOME, chi_u=BASE_NOMINAL, chi_u_dot=np.zeros(3), force=np.zeros(6))
    bad = [
        ("q", ARM_HOME[:6], r"q: expected 7 controlled joint positions, got shape \(6,\)"),
        ("q", np.r_[np.nan, ARM_HOME[1:]], "q: expected 7 finite controlled joint positions"),
        ("chi_u", np.zeros(2), r"chi_u: expected 3 uncertainty coordinates, got shape \(2,\)"),
        ("chi_u", np.r_[np.inf, 0.0, 0.0], "chi_u: expected 3 finite"),
        ("chi_u", None, "chi_u: expected 3 uncertainty coordinates .*got None"),
        ("chi_u_dot", np.r_[0.0, np.nan, 0.0], "chi_u_dot: expected 3 finite"),
        ("force", np.zeros(5), r"force: expected 6 forces along the outputs, got shape \(5,\)"),
        ("force", np.r_[np.zeros(5), np.inf], "force: expected 6 finite"),
    ]
    for name, value, message in bad:
        with pytest.raises(TaskSpecError, match=message):
            controller.step(**{**good, name: value})
    controller.constraints.set("z", ForceConstraint(force_reference=5.0, M=1.0, D=100.0))
    with pytest.raises(TaskSpecError, match="force: .*got None while a ForceConstraint is on"):
        controller.step(ARM_HOME, BASE_NOMINAL, np.zeros(3), None)
    assert np.all(np.isfinite(controller.step(**good).qdot))


def test_any_solver_object_runs_and_the_string_builds_the_same(arm_fixed):
    spec = shelf_corner_task(arm_fixed)
    calls = []

    class Recording(WeightedPseudoInverse):
        def solve(self, A, b, q, qdot_0=None, limits=None):
            calls.append((q.copy(), limits))
            return super().solve(A, b, q, qdot_0, limits)

    custom, named = (
        TaskController(spec, solver=Recording(spec.joint_weights, spec.output_weights)),
        TaskController(spec),
    )
    assert isinstance(custom.solver, Solver) and isinstance(named.solver, Solver)
    q = ARM_HOME + 0.1
    np.testing.assert_array_equal(custom.step(q, BASE_NOMINAL).qdot, named.step(q, BASE_NOMINAL).qdot)
    assert np.array_equal(calls[0][0], q) and calls[0][1] is custom.limits
    with pytest.raises(TaskSpecError, match="solver: unknown solver 'newton'; allowed: pseudoinverse, qp or a Solver"):
        TaskController(spec, solver="newton")


def test_qp_controller_keeps_the_robot_limits(arm_fixed):
    controller = TaskController(shelf_corner_task(arm_fixed), solver="qp")
    controlled = controller.chain.controlled
    q = ARM_HOME.copy()
    controller.constraints.set("x", VelocityConstraint(5.0))
    qdot = controller.step(q, BASE_NOMINAL).qdot  # 5 m/s asked: the velocity limits bind
    assert np.all(np.abs(qdot) <= arm_fixed.velocity_limit[controlled] + 1e-9) and controller.solver.softened


def test_add_objective_needs_the_protocol(arm_fixed):
    controller = TaskController(shelf_corner_task(arm_fixed))
    with pytest.raises(TaskSpecError, match="objective: .* is not an Objective"):
        controller.add_objective(object())
