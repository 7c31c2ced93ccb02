"""Each solver kernel against the numpy definition beside it, on random inputs (whatever MOBITASC_NO_JIT says)."""

import numpy as np
import pytest

from mobitasc.solver.qp import (
    active_bounds,
    active_bounds_kernel,
    joint_limit_qp_data,
    joint_limit_qp_kernel,
    work_layout,
)
from mobitasc.solver.wpinv import damped_pseudoinverse, pseudoinverse_kernel


def _problem(rng, m, n):
    A = rng.normal(size=(m, n))
    A[-1] = A[0] + rng.choice([1.0, 1e-2]) * A[-1]  # near-singular at times: damped
    return A, rng.normal(size=m), rng.uniform(0.1, 10.0, n), rng.normal(size=n), rng.uniform(0.5, 2.0, m)


def test_pseudoinverse_kernel_equals_its_numpy_definition():
    rng = np.random.default_rng(1)
    damped = 0
    for _ in range(200):
        m, n = rng.choice([(6, 7), (6, 10), (3, 7)])
        A, b, weights, qdot_0, damping_diag = _problem(rng, m, n)
        use_qdot_0, threshold = bool(rng.random() < 0.5), rng.choice([0.0, 0.05])
        results = []
        for function in (pseudoinverse_kernel, damped_pseudoinverse):
            qdot = np.zeros(n)
            scratch = (np.zeros((m, n)), np.zeros((m, m)), np.zeros((m, m)), np.zeros(m))
            sigma, damping_squared = function(
                A, b, 1.0 / weights, qdot_0, use_qdot_0, threshold, 0.05, damping_diag, *scratch, qdot
            )
            results.append((sigma, damping_squared, qdot))
        (sigma, damping_squared, qdot), (sigma_np, damping_np, qdot_np) = results
        rel = 1e-13 * np.linalg.cond(A @ np.diag(1.0 / weights) @ A.T)  # the two round differently
        assert sigma == pytest.approx(sigma_np, rel=rel) and damping_squared == pytest.approx(
            damping_np, rel=rel, abs=1e-15
        )
        np.testing.assert_allclose(qdot, qdot_np, rtol=0, atol=rel * np.abs(qdot_np).max())
        damped += damping_squared > 0.0
    assert 10 < damped < 190  # both the plain and the damped solve were compared


def test_joint_limit_qp_kernel_equals_its_numpy_definition():
    rng = np.random.default_rng(3)
    m, n = 6, 7
    saw = set()
    for _ in range(200):
        A, b, weights, qdot_0, damping_diag = _problem(rng, m, n)
        use_qdot_0 = bool(rng.random() < 0.5)
        bounds = rng.uniform(-2.0, 2.0, (2, n)) * rng.choice([1.0, 1e3])  # some crossed: swapped; wide: inside
        results = []
        for function in (joint_limit_qp_kernel, joint_limit_qp_data):
            lower, upper, f = np.r_[bounds[0], np.zeros(m)], np.r_[bounds[1], np.zeros(m)], np.full(n, np.nan)
            work = np.zeros(work_layout(m, n)[-1])
            sigma, damping_squared, inside = function(
                np.array([weights, 1.0 / weights]),
                A,
                b,
                qdot_0,
                use_qdot_0,
                0.05,
                0.05,
                damping_diag,
                work,
                lower,
                upper,
                f,
            )
            results.append((sigma, damping_squared, inside, lower, upper, f, work[work_layout(m, n)[3] :]))
        kernel, numpy = results
        rel = 1e-13 * np.linalg.cond(A @ np.diag(1.0 / weights) @ A.T)
        assert kernel[0] == pytest.approx(numpy[0], rel=rel) and kernel[1] == pytest.approx(
            numpy[1], rel=rel, abs=1e-15
        )
        assert kernel[2] == numpy[2]
        for got, expected in zip(kernel[3:6], numpy[3:6]):
            assert np.array_equal(got, expected)
        np.testing.assert_allclose(kernel[6], numpy[6], rtol=0, atol=rel * np.abs(numpy[6]).max())
        assert np.array_equal(kernel[3][:n], np.minimum(*bounds)) and np.array_equal(kernel[4][n:], b)
        saw.add(kernel[2])
    assert saw == {False, True}


def test_active_bounds_kernel_equals_its_numpy_definition():
    rng = np.random.default_rng(5)
    for _ in range(100):
        lower, upper = np.sort(rng.uniform(-2.0, 2.0, (2, 9)), axis=0)
        x = np.where(rng.random(9) < 0.3, upper, rng.uniform(lower, upper))
        x[0] = lower[0] + 1e-12
        active, expected = np.zeros(7, dtype=bool), np.zeros(7, dtype=bool)
        active_bounds_kernel(x, lower, upper, active)
        active_bounds(x, lower, upper, expected)
        assert np.array_equal(active, expected) and active[0]
