"""The fused kernels (a new node in one call, Al1 in one call, their residual and Cholesky solve)
against their numpy definitions on random inputs, gated or not, and the filter against the
definitions end to end."""

import math

import numpy as np
import pytest

from mobitasc.estimation import BaseEstimator, EstimatorConfig
from mobitasc.estimation.ekf import EkfCore, ekf_node, ekf_node_kernel
from mobitasc.estimation.model import CAMERA, IMU, N_STATES, PSI, WHEEL, PlanarBaseModel, measure, residual_kernel
from mobitasc.estimation.motion import driving_log
from mobitasc.estimation.oosm import (
    REANCHOR,
    Al1,
    History,
    cholesky_solve_kernel,
    replay_compiled,
    replay_definition,
)

N = N_STATES
CONFIG = EstimatorConfig()


def _state(rng, scale=1.0):
    x = rng.normal(size=N)
    x[PSI] = rng.uniform(-4.0, 4.0)
    L = rng.normal(size=(N, N)) * scale
    return x, L @ L.T + 1e-6 * np.eye(N)


@pytest.mark.parametrize("code", [IMU, WHEEL, CAMERA])
def test_residual_kernel_equals_the_models_residual(code):
    rng = np.random.default_rng(20 + code)
    model = PlanarBaseModel()
    for _ in range(100):
        x, z = rng.normal(size=N) * 3.0, rng.normal(size=3) * 3.0
        r, jacobian_t = model.residual(code, x, z)
        compiled = PlanarBaseModel().jacobians[code].copy()  # a fresh H': its constant entries only
        assert residual_kernel(code, x, *z, compiled) == tuple(r)
        assert np.array_equal(compiled, jacobian_t)


def _node(step, core, x0, P0, dt, code, z, gate, converged):
    X, P = np.zeros((2, N)), np.zeros((2, N, N))
    X[0], P[0] = x0, P0
    disc = core.discretization
    work, work3 = np.empty((4, N, N)), np.empty((4, N, 3))
    jacobians = PlanarBaseModel().jacobians
    d2, applied, converged = step(
        X, P, 1, dt, code, *z, gate, core.limits, converged, core.noise, disc.transition_stack, disc.noise_stack,
        jacobians, work, work3,
    )  # fmt: skip
    return d2, applied, converged, X[1], P[1]


@pytest.mark.parametrize("converged", [False, True])
def test_ekf_node_kernel_equals_its_definition(converged):
    """Gated and applied nodes alike; small covariances latch the convergence, large ones do not."""
    rng = np.random.default_rng(30 + converged)
    core = EkfCore(CONFIG, PlanarBaseModel())
    outcomes = set()
    for _ in range(300):
        x0, P0 = _state(rng, scale=10.0 ** rng.uniform(-4, 0))
        code, dt = int(rng.integers(3)), rng.uniform(0.0, 0.05)
        z = measure(code, x0) + rng.normal(size=3) * 10.0 ** rng.uniform(-4, 0)  # near and far
        d2, applied, latched, x1, P1 = _node(ekf_node, core, x0, P0, dt, code, z, core.gate, converged)
        d2_k, applied_k, latched_k, x1_k, P1_k = _node(ekf_node_kernel, core, x0, P0, dt, code, z, core.gate, converged)
        assert (applied_k, latched_k) == (applied, latched) and d2_k == pytest.approx(d2, rel=1e-9)
        np.testing.assert_allclose(x1_k, x1, rtol=0, atol=1e-10 * (1 + np.abs(x1).max()))
        np.testing.assert_allclose(P1_k, P1, rtol=0, atol=1e-10 * np.abs(P1).max())
        outcomes.add((applied, latched))
    assert {(True, True), (False, True)} <= outcomes and (converged or (True, False) in outcomes)


def test_cholesky_solve_kernel_solves_and_refuses_what_is_not_positive_definite():
    rng = np.random.default_rng(40)
    _, A = _state(rng)
    B, L = rng.normal(size=(N, N)), np.empty((N, N))
    X = B.copy()
    assert cholesky_solve_kernel(A, X, L)
    np.testing.assert_allclose(A @ X, B, atol=1e-9 * np.abs(B).max())
    A[3, 3] = -1.0
    assert not cholesky_solve_kernel(A, B.copy(), L)


def _al1_case(rng):
    """A node s, a newest node k 30 steps later that has seen IMU samples, and a frame between them."""
    core = EkfCore(CONFIG, PlanarBaseModel())
    x_s, P_s = _state(rng, scale=0.02)
    x_k, P_k = np.empty(N), np.empty((N, N))
    core.predict(x_s, P_s, 0.3, x_k, P_k)
    for _ in range(5):
        core.update(IMU, x_k, P_k, rng.normal(size=3) * 0.05, gate=False)
    return core, x_s, P_s, x_k, P_k


@pytest.mark.parametrize("gate", [False, True])
def test_al1_kernel_equals_its_definition(gate):
    rng = np.random.default_rng(50 + gate)
    results = set()
    for _ in range(100):
        core, x_s, P_s, x_k, P_k = _al1_case(rng)
        tau, z = rng.uniform(0.0, 0.3), (x_s[[0, 1, PSI]] + rng.normal(size=3) * rng.uniform(0.001, 0.5)).tolist()
        al1 = Al1(core)
        defined_x, defined_P, compiled_x, compiled_P = x_k.copy(), P_k.copy(), x_k.copy(), P_k.copy()
        defined = al1.retrodict(CAMERA, z, tau, x_s, P_s, 0.0, defined_x, defined_P, 0.3, gate)
        d2 = core.last_mahalanobis2
        core.converged = False
        compiled = al1.compiled(CAMERA, z, tau, x_s, P_s, 0.0, compiled_x, compiled_P, 0.3, gate)
        assert compiled == defined and core.last_mahalanobis2 == pytest.approx(d2, rel=1e-9)
        np.testing.assert_allclose(compiled_x, defined_x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(compiled_P, defined_P, rtol=0, atol=1e-9 * np.abs(P_k).max())
        results.add(compiled)
    assert results == ({True, False} if gate else {True})


def test_al1_refuses_a_prior_that_is_not_positive_definite():
    core, x_s, P_s, x_k, P_k = _al1_case(np.random.default_rng(60))
    P_s[:] = -np.eye(N)
    al1 = Al1(core)
    for step in (al1.compiled, al1.retrodict):
        assert step(CAMERA, [0.0, 0.0, 0.0], 0.1, x_s, P_s, 0.0, x_k.copy(), P_k.copy(), 0.3, True) is None


@pytest.mark.parametrize("method", ["replay", "al1"])
def test_the_filter_with_kernels_equals_the_filter_with_definitions(method, monkeypatch):
    """A driving log through BaseEstimator, once with the fused kernels and once with a model whose
    type is not the paper's (so that every step runs the definitions): the same estimates."""

    class SameModel(PlanarBaseModel):
        pass

    log = driving_log(8.0, np.random.default_rng(70), speed=1.0, yaw_rate=0.5).measurements
    runs = []
    for model in (PlanarBaseModel(), SameModel()):
        estimator = BaseEstimator(CONFIG, method, (0.0, 0.0, 0.0), 0.0, model=model)
        assert estimator._core.fused == (type(model) is PlanarBaseModel)
        rows = []
        for m in log:
            estimator.push(m)
            if m.sensor == "imu":
                rows.append(estimator.estimate_row(m.t_arrival))
        runs.append(np.array(rows))
    assert runs[0].shape[0] > 700 and np.isfinite(runs[0]).all()
    np.testing.assert_allclose(runs[0], runs[1], rtol=0, atol=1e-9)
    assert not math.isnan(runs[0][:, 7:].sum())


def test_replay_kernel_equals_its_definition():
    """A history of IMU and wheel nodes replayed from 40 nodes back, perturbed at its start: both
    recompute the same posteriors; a re-anchoring among the nodes leaves the kernel out."""
    log = driving_log(3.0, np.random.default_rng(80), speed=1.0, yaw_rate=0.5).measurements
    estimator = BaseEstimator(CONFIG, "replay", (0.0, 0.0, 0.0), 0.0)
    for m in log:
        if m.sensor != "camera":
            estimator.push(m)
    core, history = estimator._core, estimator._history
    start = history.n - 40
    assert sum(len(history.measurements[i]) for i in range(start, history.n)) > 40  # wheels share nodes
    history.X[start - 1, 0] += 0.05  # a late frame's correction, to be carried forward
    before = history.X[start : history.n].copy()
    runs = []
    for step in (replay_compiled, replay_definition):
        copy = History(history.capacity)
        copy.times, copy.X, copy.P = history.times.copy(), history.X.copy(), history.P.copy()
        copy.measurements, copy.n = history.measurements, history.n
        step(core, copy, start)
        runs.append((copy.X[: copy.n], copy.P[: copy.n]))
    (x_k, P_k), (x_d, P_d) = runs
    assert np.abs(x_d[start:] - before).max() > 1e-3  # the replay did move the nodes
    np.testing.assert_allclose(x_k, x_d, rtol=0, atol=1e-12)
    np.testing.assert_allclose(P_k, P_d, rtol=0, atol=1e-12 * np.abs(P_d).max())
    history.measurements[start + 3].append((REANCHOR, ((0,), (1.0,))))
    assert not replay_compiled(core, history, start)
