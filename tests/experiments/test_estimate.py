"""LOG.csv / EST.csv files and the ``mobitasc estimate`` command."""

import csv

import numpy as np
import pytest

from mobitasc.cli import main as mobitasc
from mobitasc.estimation import EST_COLUMNS, EstimatorConfig, EstimatorStats, estimate_log
from mobitasc.estimation.synthetic import simulate
from mobitasc.io.logs.sensor_log import LogFormatError, read_log, write_sensor_log

HEADER = "sensor,t_capture,t_arrival,a,b,c\n"


@pytest.fixture(scope="module")
def log():
    return simulate(EstimatorConfig(), 2.0, np.random.default_rng(21))


def test_log_round_trip(tmp_path, log):
    path = tmp_path / "log.csv"
    write_sensor_log(path, log.measurements)
    back = read_log(path)
    assert [(m.sensor, m.t_capture, m.t_arrival) for m in back] == [
        (m.sensor, m.t_capture, m.t_arrival) for m in log.measurements
    ]
    np.testing.assert_array_equal(np.array([m.values for m in back]), np.array([m.values for m in log.measurements]))


@pytest.mark.parametrize(
    "body, message",
    [
        ("imu,0.01,0.01,0,0\n", r"bad.csv:3: expected 6 fields"),
        ("gps,0.01,0.01,0,0,0\n", r"bad.csv:3: sensor must be one of imu, wheel, camera, got 'gps'"),
        ("imu,0.01,0.01,0,x,0\n", r"bad.csv:3: b must be a number, got 'x'"),
        ("imu,nan,0.01,0,0,0\n", r"bad.csv:3: t_capture must be a finite time"),
        ("camera,0.02,0.01,0,0,0\n", r"bad.csv:3: t_arrival 0.01 must be >= t_capture 0.02"),
        ("imu,0.005,0.005,0,0,0\n", r"bad.csv:3: rows must be in arrival order"),
    ],
)
def test_malformed_rows_name_their_line(tmp_path, body, message):
    path = tmp_path / "bad.csv"
    path.write_text(HEADER + "imu,0.01,0.01,0,0,0\n" + body)
    with pytest.raises(LogFormatError, match=message):
        read_log(path)


def test_bad_header(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("sensor,t,a,b,c\n")
    with pytest.raises(LogFormatError, match="bad.csv:1: header must be sensor,t_capture,t_arrival,a,b,c"):
        read_log(path)


def test_estimate_command_writes_one_row_per_imu_sample(tmp_path, log, capsys):
    log_path, est_path = tmp_path / "log.csv", tmp_path / "est.csv"
    write_sensor_log(log_path, log.measurements)
    config_path = tmp_path / "noise.yaml"
    config_path.write_text("sigma_camera_p: 0.006\n")
    code = mobitasc(
        [
            "estimate",
            str(log_path),
            "--method",
            "apply_as_current",
            "--out",
            str(est_path),
            "--config",
            str(config_path),
        ]
    )
    assert code == 0
    with est_path.open() as handle:
        rows = list(csv.reader(handle))
    assert tuple(rows[0]) == EST_COLUMNS
    stats = EstimatorStats()
    expected = estimate_log(read_log(log_path), "apply_as_current", EstimatorConfig(sigma_camera_p=0.006), stats=stats)
    # Uncompensated 300 ms old frames of a moving base fail the gate; the summary says how many.
    assert stats.rejected["gated"] > 0
    assert f"rejected {{'gated': {stats.rejected['gated']}}}" in capsys.readouterr().err
    assert len(rows) - 1 == len(expected) == sum(m.sensor == "imu" for m in log.measurements)
    np.testing.assert_array_equal(np.array(rows[1:], dtype=float), np.array(expected))
    arrivals = [m.t_arrival for m in log.measurements if m.sensor == "imu"]
    np.testing.assert_array_equal(np.array(rows[1:], dtype=float)[:, 0], arrivals)


def test_estimate_command_reports_bad_input(tmp_path, capsys):
    bad_log = tmp_path / "log.csv"
    bad_log.write_text(HEADER + "imu,0.01,0.01,0,0,0\nimu,0.02,0.02,0,0\n")
    assert mobitasc(["estimate", str(bad_log), "--out", str(tmp_path / "est.csv")]) == 2
    assert "log.csv:3: expected 6 fields" in capsys.readouterr().err
    bad_config = tmp_path / "noise.yaml"
    bad_config.write_text("q_jerk: 1\n")
    good_log = tmp_path / "good.csv"
    good_log.write_text(HEADER + "imu,0.01,0.01,0,0,0\n")
    assert mobitasc(["estimate", str(good_log), "--out", str(tmp_path / "est.csv"), "--config", str(bad_config)]) == 2
    assert "unknown estimator config key 'q_jerk'" in capsys.readouterr().err
    allowed = "allowed: replay, al1, apply_as_current, ignore_camera, oracle"
    for wrong in ("kalman", "apply-as-current"):  # one spelling per method: the underscore one
        assert mobitasc(["estimate", str(good_log), "--method", wrong, "--out", str(tmp_path / "est.csv")]) == 2
        error = capsys.readouterr().err
        assert error == f"mobitasc estimate: --method {wrong!r}: not a method; {allowed}\n"
    assert not (tmp_path / "est.csv").exists()


def test_non_finite_values_in_a_log_are_counted_not_fatal(tmp_path, log, capsys):
    path = tmp_path / "log.csv"
    write_sensor_log(path, log.measurements)
    lines = path.read_text().splitlines()
    camera_line = next(i for i, line in enumerate(lines) if line.startswith("camera"))
    fields = lines[camera_line].split(",")
    fields[3] = "nan"
    lines[camera_line] = ",".join(fields)
    path.write_text("\n".join(lines) + "\n")
    stats = EstimatorStats()
    rows = estimate_log(read_log(path), "replay", EstimatorConfig(), stats=stats)
    assert stats.rejected["non_finite"] == 1 and stats.accepted["camera"] == 5
    assert np.all(np.isfinite(np.array(rows)))
    assert mobitasc(["estimate", str(path), "--out", str(tmp_path / "est.csv")]) == 0
    assert "'non_finite': 1" in capsys.readouterr().err


def test_oracle_sees_frames_at_capture_time(log):
    """The oracle's rows equal replay's rows once every measurement arrives at its capture time."""
    undelayed = [type(m)(m.sensor, m.t_capture, m.t_capture, m.values) for m in log.measurements]
    undelayed.sort(key=lambda m: m.t_capture)
    oracle = estimate_log(log.measurements, "oracle", initial_pose=(0, 0, 0), initial_time=0.0)
    replay = estimate_log(undelayed, "replay", initial_pose=(0, 0, 0), initial_time=0.0)
    np.testing.assert_array_equal(np.array(oracle), np.array(replay))


def _estimate_fails(argv, capsys) -> str:
    """Run `mobitasc estimate ARGV`, expect exit code 2 and one line on stderr; that line."""
    assert mobitasc(["estimate", *argv]) == 2
    error = capsys.readouterr().err
    assert error.count("\n") == 1 and error.startswith("mobitasc estimate: ")
    return error


def test_a_log_that_is_not_utf8_names_its_line(tmp_path, capsys):
    path = tmp_path / "log.csv"
    path.write_bytes((HEADER + "imu,0.01,0.01,0,0,0\n").encode() + b"imu,0.02,0.02,0,0,\xff\n")
    error = _estimate_fails([str(path), "--out", str(tmp_path / "est.csv")], capsys)
    assert f"{path}:3: not UTF-8 text (invalid start byte at column 19)" in error


def test_a_10_mb_field_names_its_line_without_reading_it_whole(tmp_path, capsys):
    path = tmp_path / "log.csv"
    path.write_text(HEADER + "imu,0.01,0.01,0,0,0\nimu,0.02,0.02,0,0," + "1" * 10_000_000 + "\n")
    error = _estimate_fails([str(path), "--out", str(tmp_path / "est.csv")], capsys)
    assert f"{path}:3: line longer than 4096 bytes" in error


def test_out_naming_a_directory_is_refused(tmp_path, capsys):
    path = tmp_path / "log.csv"
    path.write_text(HEADER + "imu,0.01,0.01,0,0,0\n")
    error = _estimate_fails([str(path), "--out", str(tmp_path)], capsys)
    assert f"--out '{tmp_path}': is a directory" in error
    assert {p.name for p in tmp_path.iterdir()} == {"log.csv"}


def test_a_non_finite_initial_pose_is_refused(tmp_path, capsys):
    path = tmp_path / "log.csv"
    path.write_text(HEADER + "imu,0.01,0.01,0,0,0\n")
    error = _estimate_fails([str(path), "--out", str(tmp_path / "est.csv"), "--initial-pose", "nan", "0", "0"], capsys)
    assert "--initial-pose: must be three finite numbers (x m, y m, psi rad), got nan 0.0 0.0" in error
    assert not (tmp_path / "est.csv").exists()


def test_absurd_camera_values_are_rejected_and_counted_not_nan_rows(tmp_path, log, capsys):
    """1e100 frames (the first one too) would start the filter there or, re-anchored on, swamp its covariance."""
    path = tmp_path / "log.csv"
    frames = [i for i, m in enumerate(log.measurements) if m.sensor == "camera"]
    absurd = [
        type(m)(m.sensor, m.t_capture, m.t_arrival, np.full(3, 1e100)) if i in frames[::2] else m
        for i, m in enumerate(log.measurements)
    ]
    write_sensor_log(path, absurd)
    assert mobitasc(["estimate", str(path), "--out", str(tmp_path / "est.csv")]) == 0
    assert f"'out_of_range': {len(frames[::2])}" in capsys.readouterr().err
    rows = np.genfromtxt(tmp_path / "est.csv", delimiter=",", skip_header=1)
    assert np.all(np.isfinite(rows))
    # the same as a log without those frames (from the same start time): they changed nothing
    kept = [m for i, m in enumerate(log.measurements) if i not in frames[::2]]
    start = min(m.t_capture for m in log.measurements)
    np.testing.assert_array_equal(rows, np.array(estimate_log(kept, initial_time=start)))
