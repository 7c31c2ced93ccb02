"""The estimator tracker against the estimator used directly, and its smoothing step against its definition."""

import math

import numpy as np
import pytest

from mobitasc.estimation import BaseEstimator, EstimatorConfig
from mobitasc.estimation.model import SENSOR_CODES
from mobitasc.estimation.start import camera_start
from mobitasc.estimation.synthetic import simulate
from mobitasc.estimation.tracker import EstimatorTracker, smooth_pose, smooth_pose_kernel
from mobitasc.interface import Feedback, Measurement
from mobitasc.spatial import wrap_angle

DT = 0.004


def _cycles(measurements, duration):
    """Feedback every DT s holding the readings that arrived during the cycle before it."""
    feedback, k = [], 0
    for n in range(1, round(duration / DT) + 1):
        arrived = []
        while k < len(measurements) and measurements[k].t_arrival <= n * DT:
            arrived.append(measurements[k])
            k += 1
        feedback.append(Feedback(time=n * DT, q=np.zeros(7), measurements=arrived))
    return feedback


@pytest.fixture(scope="module")
def log():
    return simulate(EstimatorConfig(), 3.0, np.random.default_rng(5), initial_pose=(0.4, 0.2, 3.1))


def _started_by_hand(config, frame, arrived):
    """The measured start on ``frame`` from the readings that arrived before it, then those captured after it."""
    readings = [(m.t_capture - frame.t_capture, SENSOR_CODES[m.sensor], list(m.values)) for m in arrived]
    start = camera_start(config, 0.0, list(frame.values), readings)
    estimator = BaseEstimator(config, "replay", None, frame.t_capture, initial_state=start)
    for m in arrived:
        if m.t_capture >= frame.t_capture:
            estimator.push(m)
    return estimator


def test_the_tracker_gives_what_the_estimator_gives_used_directly(log):
    config, period, smoothing = EstimatorConfig(), 0.01, 0.3
    tracker = EstimatorTracker(config, "replay", DT, smoothing, period=period)
    estimator, next_refresh, chi_u, chi_u_dot, estimate = None, 0.0, None, np.zeros(3), None
    gain = DT / smoothing
    refreshes, arrived = 0, []
    for feedback in _cycles(log.measurements, 3.0):
        tracker.update(feedback)
        # By hand: start on the first camera frame, push the rest, predict every period, smooth.
        for m in feedback.measurements:
            if estimator is not None:
                estimator.push(m)
            elif m.sensor == "camera":
                estimator = _started_by_hand(config, m, arrived)
            else:
                arrived.append(m)
        if estimator is None:
            assert not tracker.started and not tracker.refreshed
            continue
        if feedback.time >= next_refresh - 1e-9:
            state = estimator.estimate(feedback.time)
            estimate = np.r_[state.position, state.yaw]
            chi_u_dot = np.r_[state.velocity, state.yaw_rate]
            next_refresh = feedback.time + period
            refreshes += 1
            assert tracker.refreshed and tracker.state.t == feedback.time
            np.testing.assert_allclose(tracker.acceleration, state.acceleration, rtol=0, atol=1e-9)
            assert tracker.pose_sigma == pytest.approx(math.sqrt(max(state.covariance[0, 0], state.covariance[1, 1])))
        else:
            assert not tracker.refreshed
        if chi_u is None:
            chi_u = estimate.copy()  # the start cycle: chi_u is the first estimate
        else:
            error = estimate - chi_u
            error[2] = wrap_angle(float(error[2]))
            chi_u = chi_u + chi_u_dot * DT + gain * (error - chi_u_dot * DT)
        # Times relative to another first stamp round differently: equal to 1e-9, not bit for bit.
        np.testing.assert_allclose(tracker.estimate, estimate, rtol=0, atol=1e-9)
        np.testing.assert_allclose(tracker.chi_u_dot, chi_u_dot, rtol=0, atol=1e-9)
        np.testing.assert_allclose(tracker.chi_u, chi_u, rtol=0, atol=1e-9)
    assert tracker.started and refreshes > 100
    assert tracker.estimator.stats.accepted == estimator.stats.accepted


def test_without_smoothing_chi_u_is_the_estimate_and_late_readings_catch_up(log):
    tracker = EstimatorTracker(EstimatorConfig(), "replay", DT, pose_smoothing=0.0, period=0.0)
    cycles = _cycles(log.measurements, 3.0)
    first = next(m for f in cycles for m in f.measurements if m.sensor == "camera")
    # Readings captured after the first frame that arrived before it: the frame is 0.3 s late.
    arrived = [m for m in log.measurements if m.t_arrival < first.t_arrival]
    assert sum(m.t_capture >= first.t_capture for m in arrived) > 20
    for feedback in cycles:
        tracker.update(feedback)
        if tracker.started:
            assert tracker.refreshed
            np.testing.assert_array_equal(tracker.chi_u, tracker.estimate)
    direct = _started_by_hand(EstimatorConfig(), first, arrived)
    for m in log.measurements:
        if first.t_arrival < m.t_arrival <= 3.0:
            direct.push(m)
    assert tracker.estimator.stats.accepted == direct.stats.accepted
    np.testing.assert_allclose(tracker.estimate[:2], direct.estimate(cycles[-1].time).position, rtol=0, atol=1e-9)
    # Without catch-up the readings captured after the frame but arrived before it count as before the start.
    without = EstimatorTracker(EstimatorConfig(), "replay", DT, pose_smoothing=0.0, period=0.0, catch_up=False)
    for feedback in cycles:
        without.update(feedback)
    assert without.estimator.stats.before_start == len(arrived)


def test_the_smoothing_kernel_equals_its_definition_across_the_yaw_wrap():
    rng = np.random.default_rng(7)
    chi_u, chi_u_ref = np.array([0.5, -0.2, math.pi - 0.01]), np.array([0.5, -0.2, math.pi - 0.01])
    for _ in range(200):
        estimate = np.array([0.5, -0.2, -math.pi + 0.02]) + rng.normal(0.0, 0.01, 3)  # across pi: the short way round
        rate = rng.normal(0.0, 0.3, 3)
        smooth_pose_kernel(chi_u, estimate, rate, 0.08, DT)
        smooth_pose(chi_u_ref, estimate, rate, 0.08, DT)
        np.testing.assert_allclose(chi_u, chi_u_ref, rtol=0, atol=1e-12)
    # Pulled towards the estimate the short way: the yaw stays near +-pi, not near 0.
    assert abs(abs(chi_u[2]) - math.pi) < 0.2


def test_a_non_finite_first_frame_does_not_start_the_estimator():
    tracker = EstimatorTracker(EstimatorConfig(), "replay", DT, 0.3)
    bad = Measurement("camera", 0.0, 0.004, np.array([np.nan, 0.0, 0.0]))
    tracker.update(Feedback(time=0.004, q=np.zeros(7), measurements=[bad]))
    assert not tracker.started and math.isinf(tracker.pose_sigma)
