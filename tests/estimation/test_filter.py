"""BaseEstimator: replay against the in-order filter, the in-order filter against a textbook EKF,
Al1 against replay, and input handling (rejections, gating, wrapping, out-of-order arrival)."""

import dataclasses
import math

import numpy as np
import pytest

from mobitasc.estimation import OOSM_METHODS, BaseEstimator, EstimatorConfig
from mobitasc.estimation.model import (
    CAMERA,
    N_STATES,
    PSI,
    SENSOR_CODES,
    Discretization,
    PlanarBaseModel,
    initial_covariance,
    measure,
    measurement_noise,
)
from mobitasc.estimation.oosm import Al1, History
from mobitasc.estimation.synthetic import simulate
from mobitasc.interface import Measurement
from mobitasc.spatial import wrap_angle

CONFIG = EstimatorConfig()


class FrozenYawModel(PlanarBaseModel):
    """Linear measurements: the body-frame rotation is taken at a fixed yaw instead of the state's."""

    YAW = 0.3

    def _body_frame(self, x, first, z, jacobian_t):
        c, s = math.cos(self.YAW), math.sin(self.YAW)
        jacobian_t[first, 0], jacobian_t[first + 1, 0] = c, s
        jacobian_t[first, 1], jacobian_t[first + 1, 1] = -s, c
        ux, uy = x[first], x[first + 1]
        return z[0] - (c * ux + s * uy), z[1] - (c * uy - s * ux)


def lag_steps(t_newest, t_capture, step=0.01):
    """l = k - s: grid steps from the node before the capture time to the newest node."""
    return round(t_newest / step) - math.floor(t_capture / step + 1e-9)


def run(measurements, method="replay", model=None, config=CONFIG):
    estimator = BaseEstimator(config, method, model=model)
    for m in measurements:
        estimator.push(m)
    return estimator


def deviation(a, b):
    """(max |x_a - x_b| / sigma_b, max |P_a - P_b| / max |P_b|) of two estimates."""
    dx = a.state - b.state
    dx[PSI] = wrap_angle(dx[PSI])
    sigma = np.sqrt(np.diag(b.covariance))
    return np.max(np.abs(dx) / sigma), np.max(np.abs(a.covariance - b.covariance)) / np.max(np.abs(b.covariance))


def in_order_reference(measurements, until, model=None):
    """The filter fed, in capture order, exactly what had arrived by ``until``."""
    arrived = [m for m in measurements if m.t_arrival <= until]
    return run(sorted(arrived, key=lambda m: m.t_capture), model=model, config=UNGATED)


# The frozen-yaw model does not match data from a turning truth: switch its gate off.
UNGATED = EstimatorConfig(gate_probability=1.0)


@pytest.mark.parametrize("model", [FrozenYawModel(), PlanarBaseModel()], ids=["linear", "paper"])
def test_replay_equals_in_order_filter_with_frames_in_flight(model):
    # 0.7 s delay at a 0.333 s period: two or three frames in flight; captures off the 10 ms grid.
    log = simulate(CONFIG, 3.0, np.random.default_rng(11), camera_delay_steps=700, camera_offset_steps=4)
    estimator = BaseEstimator(UNGATED, "replay", model=model)
    checked = 0
    for m in log.measurements:
        assert estimator.push(m)
        if m.sensor == "camera":
            reference = in_order_reference(log.measurements, m.t_arrival, model)
            dx, dp = deviation(estimator.estimate(estimator.time), reference.estimate(estimator.time))
            assert dx < 1e-9 and dp < 1e-9
            checked += 1
    assert checked >= 6 and estimator.stats.out_of_sequence == checked


def test_in_order_filter_matches_textbook_ekf():
    """An independent dense EKF: np.linalg.inv gain, Joseph form, finite-difference Jacobians."""
    log = simulate(CONFIG, 1.5, np.random.default_rng(3), camera_delay_steps=0, camera_offset_steps=4)
    ordered = sorted(log.measurements, key=lambda m: m.t_capture)
    disc = Discretization(CONFIG)
    noise = measurement_noise(CONFIG)
    x, P, t = np.zeros(N_STATES), initial_covariance(CONFIG), 0.0
    for m in ordered:
        dt = m.t_capture - t
        F = disc.transition(dt, np.empty((N_STATES, N_STATES)))
        x, P, t = F @ x, F @ P @ F.T + disc.noise(dt, np.empty((N_STATES, N_STATES))), m.t_capture
        code = SENSOR_CODES[m.sensor]
        H = np.empty((3, N_STATES))
        for i in range(N_STATES):
            step = np.zeros(N_STATES)
            step[i] = 1e-7
            H[:, i] = (measure(code, x + step) - measure(code, x - step)) / 2e-7
        r = m.values - measure(code, x)
        r[2] = wrap_angle(r[2]) if code == CAMERA else r[2]
        K = P @ H.T @ np.linalg.inv(H @ P @ H.T + np.diag(noise[code]))
        x = x + K @ r
        I_KH = np.eye(N_STATES) - K @ H
        P = I_KH @ P @ I_KH.T + K @ np.diag(noise[code]) @ K.T
    estimate = run(ordered).estimate(t)
    dx = estimate.state - x
    assert np.max(np.abs(dx) / np.sqrt(np.diag(P))) < 1e-6
    np.testing.assert_allclose(estimate.covariance, P, rtol=1e-6, atol=1e-12)


def test_al1_equals_replay_at_one_step_lag():
    # Captured 0.4 step after grid point k-1, arriving just after the IMU update at k.
    log = simulate(CONFIG, 3.0, np.random.default_rng(5), camera_delay_steps=10, camera_offset_steps=4)
    model = FrozenYawModel()
    replayed, retrodicted = BaseEstimator(UNGATED, "replay", model=model), BaseEstimator(UNGATED, "al1", model=model)
    for m in log.measurements:
        assert replayed.push(m) and retrodicted.push(m)
        if m.sensor == "camera":
            t = replayed.time
            assert lag_steps(t, m.t_capture) == 1
            dx, dp = deviation(retrodicted.estimate(t), replayed.estimate(t))
            assert dx < 1e-9 and dp < 1e-9
    assert retrodicted.stats.out_of_sequence == 9


def test_al1_is_the_notes_formulas():
    """Al1.update against a literal transcription of docs/method.md section 3 (explicit inverses, P_vv, P_xv,
    F(tau, k) = F(k, tau)^-1), on real history nodes 30 steps apart (tau inside an interval or on a node)."""
    log = simulate(CONFIG, 2.0, np.random.default_rng(7), camera_delay_steps=300)
    estimator = BaseEstimator(CONFIG, "replay")
    disc, n = Discretization(CONFIG), N_STATES
    H = np.zeros((3, n))
    H[0, 0] = H[1, 1] = H[2, PSI] = 1.0
    R = np.diag(measurement_noise(CONFIG)[CAMERA])
    checked = 0
    for m in log.measurements:
        if m.sensor == "camera":
            history, tau, z = estimator._history, m.t_capture, m.values
            s, k = history.index_at_or_before(tau), history.n - 1
            (x_s, P_s, t_s), (x_k, P_k, t_k) = [(history.X[i], history.P[i], history.times[i]) for i in (s, k)]
            assert lag_steps(t_k, tau) == 30 and 0.0 <= tau - t_s < 0.01
            F = disc.transition(t_k - t_s, np.empty((n, n)))
            P_minus = F @ P_s @ F.T + disc.noise(t_k - t_s, np.empty((n, n)))
            d = x_k - F @ x_s
            d[PSI] = wrap_angle(d[PSI])
            P_minus_inv = np.linalg.inv(P_minus)
            s_inv_nu, s_inv = P_minus_inv @ d, P_minus_inv @ (P_minus - P_k) @ P_minus_inv
            Q = disc.noise(t_k - tau, np.empty((n, n)))
            v, P_vv, P_xv = Q @ s_inv_nu, Q - Q @ s_inv @ Q, Q - P_minus @ s_inv @ Q
            F_back = np.linalg.inv(disc.transition(t_k - tau, np.empty((n, n))))
            x_tau = F_back @ (x_k - v)
            P_tau = F_back @ (P_k + P_vv - P_xv - P_xv.T) @ F_back.T
            P_xz = (P_k - P_xv) @ F_back.T @ H.T
            S = H @ P_tau @ H.T + R
            W = P_xz @ np.linalg.inv(S)
            r = z - H @ x_tau
            r[2] = wrap_angle(r[2])
            x_expected, P_expected = x_k + W @ r, P_k - W @ S @ W.T
            x, P = x_k.copy(), P_k.copy()
            assert Al1(estimator._core).update(CAMERA, z.tolist(), tau, x_s, P_s, t_s, x, P, t_k, gate=False)
            assert np.max(np.abs(x - x_expected) / np.sqrt(np.diag(P_k))) < 1e-10
            assert np.max(np.abs(P - P_expected)) < 1e-10 * np.max(np.abs(P_k))
            checked += 1
        estimator.push(m)
    assert checked == 6


class ZeroYawModel(FrozenYawModel):
    """Linear and block diagonal: each axis (p, v, a, b_a) is the one-axis linear analogue of docs/method.md section 3 (accelerometer
    a + b_a at 100 Hz, wheel v at 20 Hz, camera p at 3 Hz) and (psi, omega, b_omega) a separate block."""

    YAW = 0.0


TRANSLATION, YAW_BLOCK = [0, 1, 2, 3, 4, 5, 6, 7], [PSI, PSI + 1, PSI + 2]


def linear_log(config, duration, seed):
    """A log whose readings follow ZeroYawModel (body frame = world frame) on the model's own truth."""
    rng = np.random.default_rng(seed)
    log = simulate(config, duration, rng, camera_delay_steps=300)
    sigmas = np.sqrt(measurement_noise(config))
    out = []
    for m in log.measurements:
        x, code = log.truth_at(m.t_capture), SENSOR_CODES[m.sensor]
        h = [x[4] + x[6], x[5] + x[7], x[9] + x[10]], [x[2], x[3], x[9]], [x[0], x[1], x[PSI]]
        out.append(dataclasses.replace(m, values=np.array(h[code]) + sigmas[code] * rng.standard_normal(3)))
    return out


def al1_deviations(measurements, config, model_factory):
    """Per camera frame (at its arrival, 30 steps after capture): capture time, |x_al1 - x_replay| / sigma
    per state and the relative deviation of diag(P), replay being the exact (in-order) reference."""
    replayed, retrodicted = (
        BaseEstimator(config, "replay", model=model_factory()),
        BaseEstimator(config, "al1", model=model_factory()),
    )
    times, dx, dp = [], [], []
    for m in measurements:
        replayed.push(m)
        retrodicted.push(m)
        if m.sensor == "camera":
            assert lag_steps(replayed.time, m.t_capture) == 30
            a, b = retrodicted.estimate(replayed.time), replayed.estimate(replayed.time)
            d = a.state - b.state
            d[PSI] = wrap_angle(d[PSI])
            variance = np.diag(b.covariance)
            times.append(m.t_capture)
            dx.append(np.abs(d) / np.sqrt(variance))
            dp.append(np.abs(np.diag(a.covariance) - variance) / variance)
    return np.array(times), np.array(dx), np.array(dp)


def al1_study(config, model_factory, linear, seeds=range(10), duration=8.0):
    """al1_deviations over several runs, stacked (24 frames a run)."""
    runs = []
    for seed in seeds:
        log = (
            linear_log(config, duration, seed)
            if linear
            else simulate(config, duration, np.random.default_rng(seed)).measurements
        )
        runs.append(al1_deviations(log, config, model_factory))
    return tuple(np.concatenate(parts) for parts in zip(*runs))


START_UP = 1.5  # s: the first four frames, while the prior's large initial sigmas are being resolved


def test_al1_on_the_one_axis_toy_stays_within_0p2_sigma_at_thirty_steps():
    """The issue's bound, on the model it was measured on (docs/method.md section 3: 0.2 sigma, 7e-2 in P).

    Our Al1 run on ZeroYawModel is that toy, twice over (x and y), block for block. After the start-up
    95% of frames lie within 0.2 sigma of replay (median 0.07, max 0.30); during the start-up frames
    reach 0.8 sigma: the intermediate measurements are then far more informative than the prior, which is
    where the equivalent measurement's neglect of their correlation with v(k, tau) costs most.
    """
    times, dx, dp = al1_study(UNGATED, ZeroYawModel, linear=True)
    worst = dx[:, TRANSLATION].max(axis=1)
    steady = times > START_UP
    assert len(worst) == 240
    assert np.median(worst[steady]) < 0.1
    assert np.percentile(worst[steady], 95) < 0.2
    assert np.max(worst[steady]) < 0.35
    assert np.max(worst) < 1.0
    assert np.max(dp[steady][:, TRANSLATION]) < 0.07
    # The blocks stay uncoupled, so each axis is the toy exactly (x: 0, 2, 4, 6; y: 1, 3, 5, 7).
    estimator = BaseEstimator(UNGATED, "al1", model=ZeroYawModel())
    for m in linear_log(UNGATED, 2.0, 0):
        estimator.push(m)
    P = estimator.estimate(estimator.time).covariance
    x_axis, y_axis = [0, 2, 4, 6], [1, 3, 5, 7]
    assert not P[np.ix_(x_axis, y_axis + YAW_BLOCK)].any() and not P[np.ix_(y_axis, YAW_BLOCK)].any()


def test_al1_at_thirty_steps_on_the_planar_model():
    """The honest bound on the 11-state model: median 0.25 sigma, max 1.05 (0.72 after the start-up).

    The excess over the toy is the yaw block. The camera measures psi and the 100 Hz gyro (with the
    20 Hz wheel rate) measures its derivative, so the intermediate updates pin psi_k - psi(tau) far below
    the process noise Q_psipsi(k, tau) = q_omega (30 T)^3 / 3, which is 0.9 times the camera's yaw
    variance: Al1 cannot see that (its equivalent measurement informs x_k only), weights the frame's yaw
    about half as much as replay, and its P_psi is nearly twice replay's. Yaw errors reach the position
    through the yaw-dependent wheel and accelerometer models. With that ratio cut to 0.1 (a 0.03 rad
    camera) the yaw and the translation both fall back to the toy's level.
    """
    config = UNGATED
    times, dx, _ = al1_study(config, PlanarBaseModel, linear=False)
    worst, steady = dx.max(axis=1), times > START_UP
    assert np.median(worst) < 0.3 and np.max(worst) < 1.2
    assert np.max(worst[steady]) < 0.85
    # Where it comes from: on the linear model the covariance excess is data-independent. After 8 s it
    # is 0.96 in P_psi (0.37 with the 0.03 rad camera) and 0.04 in the translation, as on the toy.
    _, _, dp_linear = al1_deviations(linear_log(config, 8.0, 0), config, ZeroYawModel)
    assert 0.8 < dp_linear[-1, PSI] < 1.1
    assert np.max(dp_linear[-1, TRANSLATION]) < 0.05
    wide_yaw = dataclasses.replace(config, sigma_camera_psi=0.03)  # q_omega (30 T)^3 / 3 = 0.1 sigma_psi^2
    _, _, dp_wide = al1_deviations(linear_log(wide_yaw, 8.0, 0), wide_yaw, ZeroYawModel)
    assert dp_wide[-1, PSI] < 0.45
    times, dx, _ = al1_study(wide_yaw, PlanarBaseModel, linear=False)
    worst, steady = dx.max(axis=1), times > START_UP
    assert np.median(worst[steady]) < 0.15 and np.percentile(worst[steady], 95) < 0.3


def test_al1_wraps_yaw_across_pi():
    """Shifting every yaw by nearly pi (the state then crosses +-pi) changes nothing but the yaw's value."""
    log = linear_log(UNGATED, 4.0, 3)
    shift = math.pi - 0.05
    a = BaseEstimator(UNGATED, "al1", model=ZeroYawModel())
    b = BaseEstimator(UNGATED, "al1", initial_pose=(0.0, 0.0, shift), model=ZeroYawModel())
    signs = set()
    for m in log:
        shifted = m
        if m.sensor == "camera":
            shifted = dataclasses.replace(
                m, values=np.array([m.values[0], m.values[1], wrap_angle(m.values[2] + shift)])
            )
        assert a.push(m) and b.push(shifted)
        if m.sensor == "camera":
            x, y = a.estimate(a.time), b.estimate(b.time)
            signs.add(math.copysign(1.0, y.yaw))
            d = y.state - x.state
            d[PSI] = wrap_angle(d[PSI] - shift)
            assert np.max(np.abs(d) / np.sqrt(np.diag(x.covariance))) < 1e-9
            np.testing.assert_allclose(y.covariance, x.covariance, rtol=1e-9, atol=1e-15)
    assert signs == {-1.0, 1.0}  # the shifted yaw was estimated on both sides of +-pi


def test_out_of_order_arrival_within_a_sensor_equals_in_order():
    log = simulate(CONFIG, 2.0, np.random.default_rng(8), camera_delay_steps=300)
    shuffled = list(log.measurements)
    # Swap neighbouring IMU samples and let every wheel sample arrive three IMU samples late.
    for i in range(0, len(shuffled) - 1, 7):
        shuffled[i], shuffled[i + 1] = shuffled[i + 1], shuffled[i]
    wheels = [i for i, m in enumerate(shuffled) if m.sensor == "wheel"]
    for i in reversed(wheels):
        shuffled.insert(min(i + 4, len(shuffled)), shuffled.pop(i))
    estimator = run(shuffled)
    assert estimator.stats.total_rejected() == 0 and estimator.stats.out_of_sequence > 40
    reference = run(sorted(log.measurements, key=lambda m: m.t_capture))
    t = reference.time
    dx, dp = deviation(estimator.estimate(t), reference.estimate(t))
    assert dx < 1e-9 and dp < 1e-9
    # Al1 retrodicts the late IMU and wheel samples too: close, not exact.
    dx, _ = deviation(run(shuffled, "al1").estimate(t), reference.estimate(t))
    assert dx < 0.5


def imu(t, values=(0.0, 0.0, 0.0)):
    return Measurement("imu", t, t, np.array(values, dtype=float))


def test_rejections_are_counted_with_reasons_and_leave_the_state_unchanged():
    estimator = BaseEstimator(EstimatorConfig(history_s=0.5), "replay", initial_pose=(1.0, 2.0, 0.5))
    for k in range(1, 301):
        assert estimator.push(imu(0.01 * k))
    before = estimator.estimate(estimator.time)
    cases = [
        (Measurement("lidar", 3.0, 3.0, np.zeros(3)), "unknown_sensor"),
        (Measurement("imu", 3.0, 3.0, np.zeros(2)), "bad_shape"),
        (Measurement("wheel", 3.0, 3.0, np.array(["a", "b", "c"], dtype=object)), "bad_shape"),
        (Measurement("camera", 2.9, 3.0, np.array([1.0, np.nan, 0.5])), "non_finite"),
        (Measurement("imu", math.inf, 3.0, np.zeros(3)), "non_finite"),
        (Measurement("camera", 2.9, 3.0, np.array([1e100, 2.0, 0.5])), "out_of_range"),
        (imu(0.01 * 300), "duplicate"),
        (Measurement("camera", 2.45, 3.0, np.array([1.0, 2.0, 0.5])), "too_old"),
        (Measurement("camera", 2.9, 3.0, np.array([11.0, 2.0, 0.5])), "gated"),
    ]
    for measurement, reason in cases:
        assert not estimator.push(measurement)
        assert estimator.stats.last_rejection.startswith(reason)
    after = estimator.estimate(estimator.time)
    np.testing.assert_array_equal(after.state, before.state)
    np.testing.assert_array_equal(after.covariance, before.covariance)
    stats = estimator.stats
    assert stats.rejected == {
        "unknown_sensor": 1, "bad_shape": 2, "non_finite": 2, "out_of_range": 1, "duplicate": 1, "too_old": 1,
        "gated": 1, "camera_ignored": 0, "numerical": 0,
    }  # fmt: skip
    assert stats.rejected_by_sensor == {"lidar": 1, "imu": 3, "wheel": 1, "camera": 4}
    # Inside the 0.5 s window a frame is fused; the history was pruned many times on the way.
    assert estimator.push(Measurement("camera", 2.55, 3.0, np.array([1.0, 2.0, 0.5])))
    assert estimator.oldest_time() == pytest.approx(2.5)


def test_too_old_message_names_the_window():
    estimator = BaseEstimator(EstimatorConfig(history_s=0.5))
    for k in range(1, 101):
        estimator.push(imu(0.01 * k))
    assert not estimator.push(Measurement("camera", 0.2, 1.0, np.zeros(3)))
    assert estimator.stats.last_rejection == "too_old: camera captured at t=0.200000 s, before the oldest 0.500000 s"
    assert not estimator.push(Measurement("wheel", -0.1, 1.0, np.zeros(3)))
    assert estimator.stats.rejected["too_old"] == 2


def test_methods_for_experiments():
    frame = Measurement("camera", 0.3, 0.6, np.array([0.02, -0.01, 0.01]))
    results = {}
    for method in OOSM_METHODS:
        estimator = BaseEstimator(CONFIG, method.replace("_", "-"))
        assert estimator.method == method
        for k in range(1, 61):
            estimator.push(imu(0.01 * k))
        results[method] = (estimator.push(frame), estimator)
    accepted, ignoring = results["ignore_camera"]
    assert not accepted and ignoring.stats.rejected["camera_ignored"] == 1
    # apply_as_current: the same as an in-sequence frame captured at the newest node.
    current = BaseEstimator(CONFIG)
    for k in range(1, 61):
        current.push(imu(0.01 * k))
    current.push(dataclasses.replace(frame, t_capture=0.6))
    np.testing.assert_allclose(
        results["apply_as_current"][1].estimate(0.6).state, current.estimate(0.6).state, atol=1e-15
    )
    # oracle and replay both fuse at the capture time.
    np.testing.assert_array_equal(results["oracle"][1].estimate(0.6).state, results["replay"][1].estimate(0.6).state)
    with pytest.raises(ValueError, match="unknown OOSM method 'kalman'; allowed: replay, al1"):
        BaseEstimator(CONFIG, "kalman")
    with pytest.raises(ValueError, match="initial_pose must be three finite numbers"):
        BaseEstimator(CONFIG, initial_pose=(0.0, math.nan, 0.0))


def test_estimate_predicts_without_changing_the_filter():
    log = simulate(CONFIG, 1.0, np.random.default_rng(2))
    estimator = run(log.measurements)
    t = estimator.time
    now = estimator.estimate(t)
    ahead = estimator.estimate(t + 0.25)
    F = Discretization(CONFIG).transition(0.25, np.empty((N_STATES, N_STATES)))
    expected = F @ now.state
    expected[PSI] = wrap_angle(expected[PSI])
    np.testing.assert_allclose(ahead.state, expected, atol=1e-12)
    assert np.all(np.diag(ahead.covariance) > np.diag(now.covariance))
    np.testing.assert_array_equal(estimator.estimate(t).state, now.state)
    assert ahead.yaw == pytest.approx(wrap_angle(ahead.state[PSI]))
    np.testing.assert_array_equal(ahead.velocity, ahead.state[2:4])
    past = estimator.estimate(t - 0.5)  # inside the history: predicted from the node before it
    assert past.t == t - 0.5
    with pytest.raises(ValueError, match="before the history"):
        estimator.estimate(-1.0)


def test_yaw_wraps_across_pi():
    truth0 = np.zeros(N_STATES)
    truth0[PSI], truth0[9], truth0[2] = math.pi - 0.2, 0.4, 0.3  # turning through +pi at 0.4 rad/s
    config = EstimatorConfig(init_sigma_v=0.5, init_sigma_omega=0.5)
    log = simulate(config, 3.0, np.random.default_rng(4), initial_state=truth0)
    assert min(m.values[2] for m in log.measurements if m.sensor == "camera") < -2.5  # frames wrapped
    estimator = BaseEstimator(config, "replay", initial_pose=(0.0, 0.0, math.pi - 0.2))
    for m in log.measurements:
        assert estimator.push(m)
    state = estimator.estimate(estimator.time)
    truth = log.truth_at(estimator.time)
    assert -math.pi < state.yaw <= math.pi
    assert abs(wrap_angle(state.yaw - truth[PSI])) < 3 * math.sqrt(state.covariance[PSI, PSI])


def test_history_prunes_in_bulk_and_grows_when_the_window_is_full():
    history = History(8)
    history.reset(0.0, np.zeros(N_STATES), np.eye(N_STATES))
    for k in range(1, 8):
        history.make_room(k - 3.5)
        history.times[k], history.X[k] = k, k
        history.measurements.append([])
        history.n += 1
    history.make_room(7 - 3.5)  # full: drop the nodes before the one at or before 3.5
    assert history.n == 5 and list(history.times[:5]) == [3, 4, 5, 6, 7] and history.X[0, 0] == 3
    for k in range(8, 11):
        history.make_room(0.0)
        history.times[history.n] = k
        history.measurements.append([])
        history.n += 1
    history.make_room(0.0)  # full again, and every node is inside the window: grow
    assert history.capacity == 16 and list(history.times[:8]) == [3, 4, 5, 6, 7, 8, 9, 10]
    history.insert(2, 4.5)
    assert list(history.times[:9]) == [3, 4, 4.5, 5, 6, 7, 8, 9, 10] and history.X[3, 0] == 5
