"""A base already driving and turning when the estimator starts (issue 14), with the default
configuration: the measured start, the methods' accuracy against the zero-delay oracle, recovery
(wheels re-locking), and logs with long silences, duplicated rows and epoch stamps."""

import dataclasses
import logging
import math
from decimal import Decimal

import numpy as np
import pytest

from mobitasc.estimation import BaseEstimator, EstimatorConfig, EstimatorStats, estimate_log
from mobitasc.estimation.model import PSI, SENSOR_CODES
from mobitasc.estimation.motion import driving_log
from mobitasc.estimation.start import camera_start
from mobitasc.estimation.tracker import EstimatorTracker
from mobitasc.interface import Feedback
from mobitasc.spatial import wrap_angle

CONFIG = EstimatorConfig()
DT = 0.004  # s, the tracker's control cycle
METHODS = ("oracle", "replay", "al1", "apply_as_current", "ignore_camera")


def position_rms(log, rows, after=5.0):
    """RMS position error (m) of EST rows against the truth, for rows after ``after`` s."""
    rows = np.asarray(rows)
    rows = rows[rows[:, 0] > after]
    truth = np.array([log.truth_at(t) for t in rows[:, 0]])
    return math.sqrt(np.mean(np.sum((rows[:, 1:3] - truth[:, 0:2]) ** 2, axis=1)))


@pytest.mark.parametrize("speed", [0.5, 1.0, 1.5])
def test_started_in_motion_every_method_ranks_as_it_should(speed):
    log = driving_log(40.0, np.random.default_rng(round(10 * speed)), speed=speed, yaw_rate=1.0)
    yaws = log.truth[:, PSI]
    assert np.sum(np.abs(np.diff(yaws)) > math.pi) >= 3  # the yaw crosses +-pi, several times
    stats = {method: EstimatorStats() for method in METHODS}
    rms = {
        method: position_rms(log, estimate_log(log.measurements, method, CONFIG, stats=stats[method]))
        for method in METHODS
    }
    assert rms["replay"] <= 1.5 * rms["oracle"]
    assert rms["al1"] <= 1.15 * rms["replay"]
    assert rms["apply_as_current"] >= 1.5 * rms["replay"]
    assert rms["ignore_camera"] >= 2.0 * rms["replay"]
    assert rms["replay"] < 0.02  # m: the camera's 3 mm noise and 2 mm offset, plus 0.2-0.35 s of dead reckoning
    assert stats["replay"].rejected["gated"] == 0 and stats["replay"].accepted["camera"] > 110


def _tracked(log, tracker, duration):
    """Run the tracker over the log cycle by cycle; (time, position error m, yaw error rad) per started cycle."""
    errors, k, measurements = [], 0, log.measurements
    for n in range(1, round(duration / DT) + 1):
        t, arrived = n * DT, []
        while k < len(measurements) and measurements[k].t_arrival <= t:
            arrived.append(measurements[k])
            k += 1
        tracker.update(Feedback(t, np.zeros(7), arrived))
        if tracker.started:
            truth = log.truth_at(round(t, 3))
            errors.append(
                (t, math.dist(tracker.estimate[:2], truth[:2]), abs(wrap_angle(tracker.estimate[2] - truth[PSI])))
            )
    return np.array(errors)


@pytest.mark.parametrize("seed", [0, 1])
def test_started_at_1p5_m_per_s_and_1_rad_per_s_the_tracker_converges_within_2_s_of_the_first_frame(seed):
    log = driving_log(8.0, np.random.default_rng(seed), speed=1.5, yaw_rate=1.0)
    first = next(m for m in log.measurements if m.sensor == "camera")
    errors = _tracked(log, EstimatorTracker(CONFIG, "replay", DT, 0.0, period=0.0), 8.0)
    converged = errors[errors[:, 0] >= first.t_capture + 2.0]
    assert converged[:, 1].max() < 0.025 and converged[:, 2].max() < 0.015
    # The start it replaces (at rest from the frame's pose) is metres off there, its readings gated.
    at_rest = BaseEstimator(CONFIG, "replay", tuple(first.values), first.t_capture)
    t = first.t_capture + 2.0
    for m in log.measurements:
        if first.t_arrival < m.t_arrival <= t:
            at_rest.push(m)
    assert math.dist(at_rest.estimate(t).position, log.truth_at(round(t, 3))[:2]) > 0.2
    assert at_rest.stats.rejected["gated"] > 50


def test_the_measured_start_reads_the_motion_from_the_sensors():
    log = driving_log(1.0, np.random.default_rng(4), speed=1.5, yaw_rate=1.0)
    frame = next(m for m in log.measurements if m.sensor == "camera")
    readings = [(m.t_capture, SENSOR_CODES[m.sensor], list(m.values)) for m in log.measurements if m.sensor != "camera"]
    x, P = camera_start(CONFIG, frame.t_capture, list(frame.values), readings)
    truth = log.truth_at(frame.t_capture)
    assert math.dist(x[0:2], truth[0:2]) < 0.015 and abs(wrap_angle(x[PSI] - truth[PSI])) < 0.015
    assert math.dist(x[2:4], truth[2:4]) < 0.03  # 1.5 m/s, from the wheel reading nearest the frame
    assert abs(x[9] - truth[9]) < 0.02  # yaw rate from the gyro, its bias unknown
    assert math.dist(x[4:6], truth[4:6]) < 0.15  # acceleration from the accelerometer, likewise
    assert np.all(np.linalg.eigvalsh(P) > 0)
    assert P[9, 10] < 0  # rate and gyro bias anti-correlated: the gyro measured their sum


def test_wheels_re_lock_after_a_persistent_disagreement():
    """The issue's start (at rest, driving at 1.5 m/s): wheels, IMU and camera all disagree with the
    filter and are gated; with re-locking the wheels are taken back after relock_s (the camera too)
    and the velocity is right within 5 s; with relock_s 60 it is still tenths of m/s off at 20 s."""
    log = driving_log(20.0, np.random.default_rng(6), speed=1.5, yaw_rate=0.5)
    pose = tuple(log.truth[0][[0, 1, PSI]])

    def velocity_errors(config):
        """|v - v_true| (m/s) every second from 5 s on, and the run's counters."""
        estimator, errors = BaseEstimator(config, "replay", initial_pose=pose, initial_time=0.0), []
        for m in log.measurements:
            estimator.push(m)
            if m.sensor == "imu" and m.t_capture >= 5.0 and round(m.t_capture, 3) % 1.0 == 0.0:
                state = estimator.estimate(estimator.time)
                errors.append(math.dist(state.velocity, log.truth_at(round(state.t, 3))[2:4]))
        return np.array(errors), estimator.stats

    errors, stats = velocity_errors(CONFIG)
    assert stats.reanchored.get("wheel", 0) >= 1 and len(errors) == 15 and errors.max() < 0.01
    stuck, stuck_stats = velocity_errors(dataclasses.replace(CONFIG, relock_s=60.0))
    assert not stuck_stats.reanchored and stuck[-1] > 0.1


def test_a_1500_s_silence_resets_the_filter_with_a_logged_warning_and_no_error(caplog):
    log = driving_log(12.0, np.random.default_rng(7), speed=1.0)
    gap = 1500.0

    def shifted(m):
        return dataclasses.replace(m, t_capture=m.t_capture + gap, t_arrival=m.t_arrival + gap)

    silent = [shifted(m) if m.t_arrival >= 4.0 else m for m in log.measurements]
    stats = EstimatorStats()
    with caplog.at_level(logging.WARNING, logger="mobitasc.estimation.filter"):
        rows = np.array(estimate_log(silent, "replay", CONFIG, stats=stats))
    assert np.isfinite(rows).all()
    assert stats.resets == 1 and stats.starts == 1  # restarted on the first frame after the silence
    assert "more than max_gap_s 2 s: restarting on the next camera frame" in stats.last_reset
    assert any("base estimator reset" in record.getMessage() for record in caplog.records)
    # After the restart it tracks the base as before.
    late = rows[rows[:, 0] > gap + 6.0]
    truth = np.array([log.truth_at(round(t - gap, 3)) for t in late[:, 0]])
    assert len(late) > 500 and np.abs(late[:, 1:3] - truth[:, 0:2]).max() < 0.02


def test_duplicated_rows_are_counted_once_and_change_nothing():
    log = driving_log(6.0, np.random.default_rng(8), speed=1.0)
    once, twice = EstimatorStats(), EstimatorStats()
    rows = np.array(estimate_log(log.measurements, "replay", CONFIG, stats=once))
    doubled = [m for m in log.measurements for _ in range(2)]
    rows_doubled = np.array(estimate_log(doubled, "replay", CONFIG, stats=twice))
    assert twice.rejected["duplicate"] == len(log.measurements) and once.rejected["duplicate"] == 0
    assert twice.accepted == once.accepted
    np.testing.assert_array_equal(rows_doubled[0::2], rows)  # the estimate after each copy is the original's
    np.testing.assert_array_equal(rows_doubled[1::2], rows)


def test_stamps_offset_by_1e15_s_give_the_same_estimate():
    """Epoch stamps given exactly (Decimal: a float has 0.125 s resolution at 1e15) are taken relative
    to the first one, so the offset changes nothing but the time column."""
    log = driving_log(6.0, np.random.default_rng(9), speed=1.5)
    epoch = Decimal(10**15)
    offset = [
        dataclasses.replace(
            m, t_capture=epoch + Decimal(repr(m.t_capture)), t_arrival=epoch + Decimal(repr(m.t_arrival))
        )
        for m in log.measurements
    ]
    for method in ("replay", "al1", "oracle"):
        rows = np.array(estimate_log(log.measurements, method, CONFIG))
        rows_offset = np.array(estimate_log(offset, method, CONFIG))
        assert len(np.unique(rows_offset[:, 0])) < len(rows)  # the float time column cannot tell them apart
        np.testing.assert_allclose(rows_offset[:, 1:3], rows[:, 1:3], rtol=0, atol=1e-6)
        np.testing.assert_allclose(rows_offset[:, 3:], rows[:, 3:], rtol=0, atol=1e-6)
