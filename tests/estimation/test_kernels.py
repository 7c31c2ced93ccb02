"""Each estimator kernel against its numpy definition on random inputs, the compiled predict against
the textbook products written out with np.dot, bit for bit (what the compiled path computed before
the definitions existed), and the update's Joseph form against P - K S K' and through huge gains."""

import math

import numpy as np
import pytest

from mobitasc.estimation import EstimatorConfig
from mobitasc.estimation.ekf import EkfCore, ekf_predict, ekf_predict_kernel, ekf_update, ekf_update_kernel
from mobitasc.estimation.model import (
    N_STATES,
    PSI,
    Discretization,
    PlanarBaseModel,
    measure,
    noise_kernel,
    noise_matrix,
    transition_kernel,
    transition_matrix,
)

DISC = Discretization(EstimatorConfig())
N = N_STATES


def _state(rng):
    x = rng.normal(size=N)
    x[PSI] = rng.uniform(-4.0, 4.0)  # beyond pi at times: the wrap is exercised
    L = rng.normal(size=(N, N))
    return x, L @ L.T


def _predict(step, dt, x0, P0):
    F, Q, scratch = np.empty((N, N)), np.empty((N, N)), np.empty((N, N))
    x1, P1 = np.empty(N), np.empty((N, N))
    step(dt, DISC.transition_stack, DISC.noise_stack, PSI, x0, P0, F, Q, scratch, x1, P1)
    return F, Q, x1, P1


def _update(step, code, x, P, z, gate):
    x, P = x.copy(), P.copy()
    (r0, r1, r2), jacobian_t = PlanarBaseModel().residual(code, x, z)
    n0, n1, n2 = EkfCore(EstimatorConfig(), PlanarBaseModel()).noise_variances[code]
    pht, s, gain = np.empty((N, 3)), np.empty((3, 3)), np.empty((N, 3))
    scratch = np.empty((N, N)), np.empty((N, N))
    d2, applied = step(r0, r1, r2, jacobian_t.copy(), n0, n1, n2, gate, x, P, pht, s, gain, *scratch)
    return d2, applied, x, P, pht, s


def test_transition_and_noise_kernels_equal_their_definitions():
    """Every entry of F and Q has one nonzero term at most, so definition and kernel agree exactly."""
    assert (np.count_nonzero(DISC.transition_stack, axis=0) <= 1).all()
    assert (np.count_nonzero(DISC.noise_stack, axis=0) <= 1).all()
    rng = np.random.default_rng(11)
    for dt in [0.0, *rng.uniform(-0.5, 0.5, 50), 3.7]:
        defined, compiled = np.empty((N, N)), np.empty((N, N))
        transition_matrix(dt, DISC.transition_stack, defined)
        transition_kernel(dt, DISC.transition_stack, compiled)
        assert np.array_equal(defined, compiled)
        noise_matrix(abs(dt), DISC.noise_stack, defined)
        noise_kernel(abs(dt), DISC.noise_stack, compiled)
        assert np.array_equal(defined, compiled)


def test_ekf_predict_kernel_equals_its_definition():
    rng = np.random.default_rng(12)
    for _ in range(200):
        dt = rng.uniform(0.0, 0.05)
        x0, P0 = _state(rng)
        F, Q, x1, P1 = _predict(ekf_predict, dt, x0, P0)
        F_k, Q_k, x1_k, P1_k = _predict(ekf_predict_kernel, dt, x0, P0)
        assert np.array_equal(F, F_k) and np.array_equal(Q, Q_k)
        assert -math.pi <= x1_k[PSI] <= math.pi
        np.testing.assert_allclose(x1_k, x1, rtol=0, atol=1e-12)
        np.testing.assert_allclose(P1_k, P1, rtol=1e-12, atol=1e-12 * np.abs(P1).max())


@pytest.mark.parametrize("gate", [math.inf, 7.8])
def test_ekf_update_kernel_equals_its_definition(gate):
    rng = np.random.default_rng(13)
    applied_count = 0
    for _ in range(300):
        x, P = _state(rng)
        code, z = int(rng.integers(3)), rng.normal(size=3) * rng.uniform(0.1, 5.0)
        d2, applied, x_new, P_new, pht, s = _update(ekf_update, code, x, P, z, gate)
        d2_k, applied_k, x_k, P_k, pht_k, s_k = _update(ekf_update_kernel, code, x, P, z, gate)
        assert applied_k == applied and d2_k == pytest.approx(d2, rel=1e-12)
        assert np.array_equal(pht_k, pht) and np.array_equal(s_k, s)
        np.testing.assert_allclose(x_k, x_new, rtol=0, atol=1e-12 * (1 + np.abs(x).max()))
        np.testing.assert_allclose(P_k, P_new, rtol=0, atol=1e-12 * np.abs(P).max())
        applied_count += applied
    assert 0 < applied_count < 300 if math.isfinite(gate) else applied_count == 300


def test_singular_innovation_is_not_applied():
    x, P = np.zeros(N), np.zeros((N, N))
    for step in (ekf_update, ekf_update_kernel):
        (r0, r1, r2), jacobian_t = PlanarBaseModel().residual(0, x, [1.0, 0.0, 0.0])
        x_after, P_after = x.copy(), P.copy()
        arrays = np.empty((N, 3)), np.empty((3, 3)), np.empty((N, 3)), np.empty((N, N)), np.empty((N, N))
        assert step(r0, r1, r2, jacobian_t, 0.0, 0.0, 0.0, math.inf, x_after, P_after, *arrays) == (math.inf, False)
        assert not x_after.any() and not P_after.any()


def test_compiled_steps_are_the_textbook_products_bit_for_bit():
    """The predict kernel as it ran before: F x and (F P) F' + Q by np.dot, bit for bit; the update's
    x += K r likewise, and its Joseph-form P equal to P - K S K' (as Al1's apply computes it) to rounding."""
    core = EkfCore(EstimatorConfig(), PlanarBaseModel())
    rng = np.random.default_rng(5)
    for _ in range(300):
        dt = rng.uniform(0.0, 0.05)
        d2 = dt * dt
        F_ref = np.dot([1.0, dt, d2], DISC.transition_stack).reshape(N, N)
        Q_ref = np.dot([dt, d2, d2 * dt, d2 * d2, d2 * d2 * dt], DISC.noise_stack).reshape(N, N)
        x0, P0 = _state(rng)
        F, Q, x1, P1 = _predict(ekf_predict_kernel, dt, x0, P0)
        x_ref = F_ref @ x0
        if abs(x_ref[PSI]) > math.pi:
            x_ref[PSI] = (x_ref[PSI] + math.pi) % (2.0 * math.pi) - math.pi
        assert np.array_equal(F, F_ref) and np.array_equal(Q, Q_ref)
        assert np.array_equal(x1, x_ref) and np.array_equal(P1, np.dot(np.dot(F_ref, P0), F_ref.T) + Q_ref)
        code, z = int(rng.integers(3)), list(rng.normal(size=3))
        x_ref, P_ref = x1.copy(), P1.copy()
        r, _, s_inv = core.innovation(code, x_ref, P_ref, z)
        applied_ref = core.apply(r, s_inv, x_ref, P_ref, gate=True)
        d2_k, applied, x_k, P_k, _, _ = _update(ekf_update_kernel, code, x1, P1, z, core.gate)
        assert applied == applied_ref and d2_k == core.last_mahalanobis2
        assert np.array_equal(x_k, x_ref)
        np.testing.assert_allclose(P_k, P_ref, rtol=0, atol=1e-9 * np.abs(P1).max())


def _standard_form(r0, r1, r2, jacobian_t, n0, n1, n2, gate, x, P, pht, s, gain, scratch, joseph):
    """The update as it was: P -= K S K' (no Joseph form, no symmetrization)."""
    pht[:] = P @ jacobian_t
    S = jacobian_t.T @ pht + np.diag([n0, n1, n2])
    K = pht @ np.linalg.inv(S)
    x += K @ np.array([r0, r1, r2])
    P -= K @ S @ K.T


def _worst_after_huge_gains(step):
    """Chains of 30 updates (IMU, wheel, camera in turn) of a state whose prior has three directions of
    variance 1e4 to 1e12 (a first frame after a long silence) against the sensors' mm-level noise: the
    most negative eigenvalue relative to the prior's largest, and the largest asymmetry."""
    rng = np.random.default_rng(17)
    model, core = PlanarBaseModel(), EkfCore(EstimatorConfig(), PlanarBaseModel())
    worst, asymmetry = 0.0, 0.0
    for _ in range(200):
        truth, P = _state(rng)
        P *= 1e-2
        for _ in range(3):
            u = rng.normal(size=N)
            P += 10.0 ** rng.uniform(4, 12) * np.outer(u, u)
        scale = np.linalg.eigvalsh(P).max()
        x = truth + rng.normal(size=N)
        for k in range(30):
            code = k % 3
            z = measure(code, truth) + np.sqrt(core.noise_variances[code]) * rng.normal(size=3)
            (r0, r1, r2), jacobian_t = model.residual(code, x, z)
            arrays = np.empty((N, 3)), np.empty((3, 3)), np.empty((N, 3)), np.empty((N, N)), np.empty((N, N))
            step(r0, r1, r2, jacobian_t.copy(), *core.noise_variances[code], math.inf, x, P, *arrays)
            asymmetry = max(asymmetry, np.abs(P - P.T).max())
            worst = min(worst, np.linalg.eigvalsh(0.5 * (P + P.T)).min() / scale)
    return worst, asymmetry


@pytest.mark.parametrize("step", [ekf_update, ekf_update_kernel], ids=["definition", "kernel"])
def test_the_update_keeps_the_covariance_symmetric_positive_semi_definite_through_huge_gains(step):
    worst, asymmetry = _worst_after_huge_gains(step)
    assert asymmetry == 0.0 and worst > -1e-11  # rounding of the prior's scale, no more


def test_the_standard_form_fails_that_check():
    """What the check guards against: P - K S K' cancels to eigenvalues far below zero, asymmetric."""
    worst, asymmetry = _worst_after_huge_gains(_standard_form)
    assert worst < -1.0 and asymmetry > 1.0
