"""Monte Carlo on trajectories drawn from the model: consistency (ANEES against chi-square bounds),
the RMSE order of the OOSM methods, and convergence of the sensor biases."""

import math

import numpy as np
import pytest
from scipy import stats

from mobitasc.estimation import OOSM_METHODS, BaseEstimator, EstimatorConfig, estimate_log
from mobitasc.estimation.model import N_STATES, PSI
from mobitasc.estimation.synthetic import nees, simulate

CONFIG = EstimatorConfig()
RUNS, DURATION, WARM_UP = 50, 4.0, 1.0  # s; camera 300 ms late, 30 IMU steps


@pytest.fixture(scope="module")
def monte_carlo():
    """Final-time NEES of the replay filter per run, and per method the squared position errors of
    the estimate available at each IMU arrival (after the warm-up), over the same runs."""
    final_nees, squared_errors = [], {method: [] for method in OOSM_METHODS}
    for run in range(RUNS):
        log = simulate(CONFIG, DURATION, np.random.default_rng(1000 + run))
        estimator = BaseEstimator(CONFIG, "replay")
        for m in log.measurements:
            estimator.push(m)
        final = estimator.estimate(estimator.time)
        final_nees.append(nees(final.state, final.covariance, log.truth_at(final.t)))
        for method in OOSM_METHODS:
            rows = np.array(estimate_log(log.measurements, method, CONFIG, initial_pose=(0, 0, 0), initial_time=0.0))
            rows = rows[rows[:, 0] > WARM_UP]
            truth = np.array([log.truth_at(t) for t in rows[:, 0]])
            squared_errors[method].append(np.sum((rows[:, 1:3] - truth[:, 0:2]) ** 2, axis=1))
    rmse = {method: math.sqrt(np.mean(np.concatenate(e))) for method, e in squared_errors.items()}
    return np.array(final_nees), rmse


def test_anees_inside_its_95_percent_chi_square_bounds(monte_carlo):
    final_nees, _ = monte_carlo
    low, high = stats.chi2.ppf([0.025, 0.975], RUNS * N_STATES) / RUNS
    assert low < final_nees.mean() < high


def test_rmse_order_of_the_methods(monte_carlo):
    _, rmse = monte_carlo
    assert rmse["oracle"] <= rmse["replay"] <= rmse["al1"] < rmse["apply_as_current"]
    # Dead reckoning drifts: worse than using the frames, even uncompensated.
    assert rmse["apply_as_current"] < rmse["ignore_camera"]


def test_biases_converge():
    errors, sigmas = [], []
    for seed in range(3):
        truth0 = np.zeros(N_STATES)
        truth0[2], truth0[6:8], truth0[10] = 0.2, (0.15, -0.1), 0.015  # 1.5 prior sigmas of bias
        log = simulate(CONFIG, 5.0, np.random.default_rng(seed), initial_state=truth0)
        estimator = BaseEstimator(CONFIG, "replay")
        for m in log.measurements:
            estimator.push(m)
        # With the truth drawn from the model, the 0.9999 gate rejects about one sample in 10^4.
        assert estimator.stats.rejected["gated"] <= 2
        state = estimator.estimate(estimator.time)
        truth = log.truth_at(state.t)
        errors.append((state.state - truth)[[6, 7, 10]])
        sigmas.append(np.sqrt(np.diag(state.covariance))[[6, 7, 10]])
        assert abs(state.state[PSI] - truth[PSI]) < 0.05
    errors, sigmas = np.abs(errors), np.array(sigmas)
    initial = np.array([CONFIG.init_sigma_ba, CONFIG.init_sigma_ba, CONFIG.init_sigma_bomega])
    assert np.all(sigmas < 0.1 * initial)
    assert np.all(errors < 3 * sigmas)
    assert np.all(errors < 0.1 * np.array([0.15, 0.1, 0.015]))
