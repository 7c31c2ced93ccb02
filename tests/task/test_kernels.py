"""Each task kernel against the numpy definition beside it, on random inputs (whatever MOBITASC_NO_JIT says)."""

import numpy as np
import pinocchio as pin
import pytest

from mobitasc.task.chain import FeatureChain, feature_kernel, relative_features
from mobitasc.task.constraints import constraint_kernel, constraint_step, track_kernel, track_references
from mobitasc.task.limits.joint_position import position_bounds, position_bounds_kernel
from mobitasc.task.objectives.manipulability import Manipulability, log_manipulability, manipulability_kernel
from mobitasc.task.objectives.plane_clearance import plane_distance, plane_distance_kernel
from mobitasc.task.objectives.posture import posture_kernel, posture_velocity
from mobitasc.task.presets import shelf_corner_task
from tests.conftest import ARM_HOME, BASE_NOMINAL


def test_feature_kernel_equals_its_numpy_definition(arm_on_base):
    for control_base in (False, True):
        chain = FeatureChain(shelf_corner_task(arm_on_base, control_base=control_base))
        rng = np.random.default_rng(0)
        for _ in range(20):
            chain.update(np.r_[BASE_NOMINAL + rng.normal(scale=0.3, size=3), ARM_HOME + rng.normal(scale=0.5, size=7)])
            args = (
                chain._jacobian,
                chain._support_sign,
                pin.updateFramePlacement(chain.model, chain.data, chain.f1).homogeneous,
                pin.updateFramePlacement(chain.model, chain.data, chain.f2).homogeneous,
                chain._indices,
                chain.y.size,
                chain.A.shape[1],
            )
            out, expected = np.full_like(chain._out, np.nan), np.full_like(chain._out, np.nan)
            assert feature_kernel(*args, out) and relative_features(*args, expected)
            np.testing.assert_allclose(out, expected, rtol=1e-12, atol=1e-12)


def test_constraint_kernel_equals_its_numpy_definition():
    rng = np.random.default_rng(1)
    m = 6
    for _ in range(100):
        params = np.c_[
            rng.uniform(0, 2, (m, 2)), rng.uniform(0, 50, (m, 2)), rng.uniform(0, 1, m), rng.normal(size=(m, 3))
        ]
        params[rng.random(m) < 0.3, 0] = 0.0  # M = 0 rows (velocity, PI)
        y, force, rotational = rng.normal(scale=4.0, size=m), rng.normal(size=m), rng.random(m) < 0.5
        state = (rng.normal(size=m), rng.normal(size=m))  # yd_dot, integral
        got, expected = [params.copy(), *map(np.copy, state)], [params.copy(), *map(np.copy, state)]
        constraint_kernel(got[0], y, force, 0.004, rotational, got[1], got[2])
        constraint_step(expected[0], y, force, 0.004, rotational, expected[1], expected[2])
        for a, b in zip(got, expected):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_track_kernel_equals_its_numpy_definition():
    rng = np.random.default_rng(2)
    for size, bad in ((6, False), (6, True), (5, False)):
        params, positional = rng.normal(size=(6, 8)), rng.random(6) < 0.5
        reference, rate = rng.normal(size=size), rng.normal(size=size)
        if bad:
            rate[2] = np.nan
        got, expected = params.copy(), params.copy()
        assert (
            track_kernel(got, positional, reference, rate)
            == track_references(expected, positional, reference, rate)
            == (size == 6 and not bad)
        )
        assert np.array_equal(got, expected)


def test_position_bounds_kernel_equals_its_numpy_definition():
    rng = np.random.default_rng(3)
    q, q_min, q_max = rng.normal(size=7), rng.uniform(-3, -0.5, 7), rng.uniform(0.5, 3, 7)
    got, expected = (np.empty(7), np.empty(7)), (np.empty(7), np.empty(7))
    position_bounds_kernel(q, q_min, q_max, 10.0, *got)
    position_bounds(q, q_min, q_max, 10.0, *expected)
    np.testing.assert_allclose(got, expected, rtol=1e-15, atol=0)


def test_objective_kernels_equal_their_numpy_definitions(arm_fixed):
    rng = np.random.default_rng(4)
    q_full, posture, controlled = rng.normal(size=10), rng.normal(size=7), np.array([3, 4, 5, 6, 7, 8, 9])
    got, expected = np.empty(7), np.empty(7)
    posture_kernel(posture, q_full, controlled, 0.5, got)
    posture_velocity(posture, q_full, controlled, 0.5, expected)
    np.testing.assert_allclose(got, expected, rtol=1e-15, atol=0)
    for _ in range(50):
        plane = pin.SE3.Random()
        local_normal, point, plane_point = rng.normal(size=3), rng.normal(size=3), rng.normal(size=3)
        distance = plane_distance_kernel(plane.rotation, local_normal, point, plane_point, got[:3])
        assert distance == pytest.approx(
            plane_distance(plane.rotation, local_normal, point, plane_point, expected[:3]), rel=1e-12, abs=1e-15
        )
        np.testing.assert_allclose(got[:3], expected[:3], rtol=1e-12, atol=1e-15)
    chain = FeatureChain(shelf_corner_task(arm_fixed))
    objective = Manipulability(chain, "tcp_l")
    for _ in range(20):
        chain.update(chain.full_configuration(ARM_HOME + rng.normal(scale=0.5, size=7), BASE_NOMINAL))
        point = pin.updateFramePlacement(chain.model, chain.data, objective.frame).translation
        args = (chain.data.J, objective._columns, objective._ancestor, point, 0.3)
        log_det = manipulability_kernel(*args, got)
        assert log_det == pytest.approx(log_manipulability(*args, expected), rel=1e-12, abs=1e-12)
        np.testing.assert_allclose(got, expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())
