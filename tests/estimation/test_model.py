"""The 11-state model: exact discretization against Van Loan's matrix exponential, Jacobians
against finite differences, measurement functions against the rotation, and the configuration."""

import math

import numpy as np
import pytest
import scipy.linalg

from mobitasc.estimation import ConfigError, EstimatorConfig
from mobitasc.estimation.model import (
    CAMERA,
    IMU,
    N_STATES,
    PSI,
    WHEEL,
    Discretization,
    PlanarBaseModel,
    continuous_model,
    measure,
)
from mobitasc.spatial import planar_rotation, wrap_angle

CONFIG = EstimatorConfig(q_a=0.3, q_ba=2e-4, q_omega=0.07, q_bomega=5e-5)


def van_loan(dt):
    """(F, Q) of dx = A x dt + G dw by the matrix exponential of the block matrix (Van Loan 1978)."""
    a, intensity = continuous_model(CONFIG)
    n = N_STATES
    block = np.zeros((2 * n, 2 * n))
    block[:n, :n] = -a
    block[:n, n:] = intensity
    block[n:, n:] = a.T
    e = scipy.linalg.expm(block * dt)
    f = e[n:, n:].T
    return f, f @ e[:n, n:]


@pytest.mark.parametrize("dt", [0.0004, 0.01, 0.0137, 0.3, 1.7])
def test_discretization_matches_van_loan(dt):
    disc = Discretization(CONFIG)
    f_ref, q_ref = van_loan(dt)
    f = disc.transition(dt, np.empty((N_STATES, N_STATES)))
    q = disc.noise(dt, np.empty((N_STATES, N_STATES)))
    np.testing.assert_allclose(f, f_ref, rtol=0, atol=1e-12)
    # Entries span dt^5 ... dt: compare each relative to its own scale.
    scale = np.sqrt(np.outer(np.diag(q_ref), np.diag(q_ref)))
    np.testing.assert_array_less(np.abs(q - q_ref), 1e-9 * scale + 1e-300)
    assert np.all(np.linalg.eigvalsh(q) > 0)


def test_noise_splits_over_subintervals_and_transition_inverts():
    disc = Discretization(CONFIG)
    n = N_STATES
    t1, t2 = 0.0063, 0.0237
    f2 = disc.transition(t2, np.empty((n, n)))
    q1 = disc.noise(t1, np.empty((n, n)))
    q2 = disc.noise(t2, np.empty((n, n)))
    q12 = disc.noise(t1 + t2, np.empty((n, n)))
    np.testing.assert_allclose(f2 @ q1 @ f2.T + q2, q12, rtol=1e-12, atol=1e-20)
    back = disc.transition(-t2, np.empty((n, n)))
    np.testing.assert_allclose(back @ f2, np.eye(n), atol=1e-15)


def random_state(rng):
    x = rng.standard_normal(N_STATES)
    x[PSI] = rng.uniform(-math.pi, math.pi)
    return x


@pytest.mark.parametrize("code", [IMU, WHEEL, CAMERA])
def test_jacobians_match_finite_differences(code):
    rng = np.random.default_rng(code)
    model = PlanarBaseModel()
    for _ in range(5):
        x = random_state(rng)
        x[PSI] = float(np.clip(x[PSI], -3.0, 3.0))  # keep the camera's wrapped yaw away from its cut
        z = measure(code, x) + 0.01 * rng.standard_normal(3)
        residual, jacobian_t = model.residual(code, x, z)
        np.testing.assert_allclose(residual, z - measure(code, x), atol=1e-12)
        numeric = np.empty((N_STATES, 3))
        for i in range(N_STATES):
            step = np.zeros(N_STATES)
            step[i] = 1e-6
            numeric[i] = (measure(code, x + step) - measure(code, x - step)) / 2e-6
        np.testing.assert_allclose(jacobian_t, numeric, atol=1e-8)


def test_measurements_are_the_papers_model():
    rng = np.random.default_rng(7)
    x = random_state(rng)
    rotation = planar_rotation(x[PSI])
    np.testing.assert_allclose(measure(IMU, x)[:2], rotation.T @ x[4:6] + x[6:8], atol=1e-14)
    assert measure(IMU, x)[2] == pytest.approx(x[9] + x[10])
    np.testing.assert_allclose(measure(WHEEL, x)[:2], rotation.T @ x[2:4], atol=1e-14)
    assert measure(WHEEL, x)[2] == pytest.approx(x[9])
    np.testing.assert_allclose(measure(CAMERA, x), [x[0], x[1], wrap_angle(x[PSI])], atol=1e-14)


def test_camera_yaw_residual_is_wrapped():
    model = PlanarBaseModel()
    x = np.zeros(N_STATES)
    x[PSI] = math.pi - 0.01
    residual, _ = model.residual(CAMERA, x, [0.0, 0.0, -math.pi + 0.02])
    assert residual[2] == pytest.approx(0.03)


def test_config_defaults_and_errors(tmp_path):
    assert EstimatorConfig().history_s == 1.5
    with pytest.raises(ConfigError, match="unknown estimator config key 'q_jerk'"):
        EstimatorConfig.from_dict({"q_jerk": 1.0})
    with pytest.raises(
        ConfigError, match=r"^estimator.sigma_accel: -1.0 is not allowed; expected a number in \(0, inf\) m/s\^2$"
    ):
        EstimatorConfig(sigma_accel=-1.0)
    with pytest.raises(
        ConfigError, match=r"^estimator.gate_probability: 1.5 is not allowed; expected a number in \(0, 1\]$"
    ):
        EstimatorConfig(gate_probability=1.5)
    with pytest.raises(ConfigError, match=r"estimator.q_a: 'big' is not allowed; expected a number in \(0, inf\)"):
        EstimatorConfig.from_dict({"q_a": "big"})
    with pytest.raises(ConfigError, match=r"estimator.history_s: nan is not allowed; expected a number in \(0, 60\] s"):
        EstimatorConfig(history_s=math.nan)
    with pytest.raises(ConfigError, match=r"estimator.q_omega: inf is not allowed"):
        EstimatorConfig(q_omega=math.inf)
    edges = EstimatorConfig(history_s=60, relock_s=60, gate_probability=1, q_a=1e-300)  # closed ends, as before
    assert (edges.history_s, edges.gate_probability) == (60.0, 1.0) and type(edges.history_s) is float
    good = tmp_path / "est.yaml"
    good.write_text("q_a: 0.2\nsigma_camera_p: 0.01\n")
    loaded = EstimatorConfig.from_yaml(good)
    assert (loaded.q_a, loaded.sigma_camera_p, loaded.q_omega) == (0.2, 0.01, EstimatorConfig().q_omega)
    bad = tmp_path / "bad.yaml"
    bad.write_text("sigma_gyro: 0\n")
    with pytest.raises(
        ConfigError, match=r"bad.yaml: estimator.sigma_gyro: 0 is not allowed; expected a number in \(0, inf\)"
    ):
        EstimatorConfig.from_yaml(bad)
    listing = tmp_path / "list.yaml"
    listing.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="must be a mapping"):
        EstimatorConfig.from_yaml(listing)
