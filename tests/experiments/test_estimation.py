"""The estimation experiment (paper Fig. 6) through the command line: metrics, log, figure, errors."""

import csv
import json
import math

import numpy as np
import pytest

from mobitasc.cli import main
from mobitasc.estimation import EstimatorConfig
from mobitasc.experiments.estimation import COLUMNS, METHODS, SCENARIO_DEFAULTS, calibration_error
from mobitasc.experiments.scenario import load_scenario, to_dict
from mobitasc.sim import SimRobot


def read_log(path):
    with open(path, newline="") as handle:
        rows = list(csv.reader(handle))
    assert tuple(rows[0]) == ("method", *COLUMNS)
    by_method = {}
    for row in rows[1:]:
        by_method.setdefault(row[0], []).append([float(v) for v in row[1:]])
    return {method: np.array(values) for method, values in by_method.items()}


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """All five methods (the oracle among them) over the first two cruises (7 s)."""
    out = tmp_path_factory.mktemp("estimation")
    code = main(["experiment", "estimation", "--duration", "7", "--out", str(out)])
    assert code == 0
    return out


def test_short_run_writes_metrics_log_and_figure(short_run, capsys):
    metrics = json.loads((short_run / "metrics.json").read_text())
    assert set(metrics["rms_error_mm"]) == set(METHODS)
    assert all(math.isfinite(v) and v > 0 for v in metrics["rms_error_mm"].values())
    assert metrics["camera_delay_s"] == 0.2 and metrics["camera_rate_hz"] == 3.0
    assert metrics["path"]["kind"] == "shuttle" and metrics["seed"] == 0
    assert len(metrics["cruises_s"]) == 2 and metrics["cruise_samples"] > 100
    assert (short_run / "estimation.png").stat().st_size > 10_000
    assert "replay" in (short_run / "scenario.yaml").read_text()
    rms = metrics["rms_error_mm"]
    assert rms["replay"] <= 5.0
    assert rms["replay"] < rms["apply_as_current"] and rms["replay"] < rms["ignore_camera"]
    # The late frames: replay and Al1 fuse every one out of sequence, ignore_camera none.
    stats = {m: metrics["methods"][m]["estimator"] for m in METHODS}
    assert stats["replay"]["out_of_sequence"] == stats["replay"]["accepted"]["camera"] > 10
    assert stats["ignore_camera"]["accepted"]["camera"] == 0
    assert stats["ignore_camera"]["rejected"]["camera_ignored"] == stats["replay"]["accepted"]["camera"]


def test_methods_share_the_base_path_and_the_sensor_draws(short_run):
    log = read_log(short_run / "log.csv")
    assert set(log) == set(METHODS)
    truth = [COLUMNS.index(c) for c in ("t", "cruising", "true_x", "true_y", "true_yaw", "true_vx", "true_vy")]
    for method in METHODS[1:]:
        assert np.array_equal(log[method][:, truth], log["replay"][:, truth])
    metrics = json.loads((short_run / "metrics.json").read_text())
    for sensor in ("imu", "wheel"):
        counts = {metrics["methods"][m]["estimator"]["accepted"][sensor] for m in METHODS}
        assert len(counts) == 1
    # The metric is the log's: the rms of the x-y error over the cruise rows.
    rows = log["replay"][log["replay"][:, COLUMNS.index("cruising")] > 0.5]
    error = np.hypot(rows[:, COLUMNS.index("err_x")], rows[:, COLUMNS.index("err_y")])
    assert 1000 * math.sqrt(np.mean(error**2)) == pytest.approx(metrics["rms_error_mm"]["replay"], rel=1e-5)


def test_issue_claim_replay_within_5_mm_and_apply_as_current_twice_worse(tmp_path):
    """The default experiment (24 s, 200 ms camera delay at 3 Hz), the two methods of the claim."""
    code = main(["experiment", "estimation", "--methods", "replay", "apply_as_current", "--out", str(tmp_path)])
    assert code == 0
    rms = json.loads((tmp_path / "metrics.json").read_text())["rms_error_mm"]
    assert set(rms) == {"replay", "apply_as_current"}
    assert rms["replay"] <= 5.0
    assert rms["apply_as_current"] >= 2.0 * rms["replay"]


def test_bad_settings_are_reported_with_the_key(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["experiment", "estimation", "--set", "camera.dleay=0.3", "--out", str(out)]) == 2
    assert "dleay" in capsys.readouterr().err
    assert main(["experiment", "estimation", "--set", "estimator.sigma_camera_p=-1", "--out", str(out)]) == 2
    assert "sigma_camera_p" in capsys.readouterr().err
    assert main(["experiment", "estimation", "--set", "path=figure_eight", "--out", str(out)]) == 2
    assert "path" in capsys.readouterr().err
    assert main(["experiment", "estimation", "--duration", "2", "--out", str(out)]) == 2
    assert "duration" in capsys.readouterr().err
    assert main(["experiment", "shelf"]) == 2
    assert "estimation" in capsys.readouterr().err
    assert not out.exists()


def test_set_overrides_reach_the_world(tmp_path):
    args = ["--duration", "3", "--methods", "replay", "--set", "camera.delay=0.3", "--set", "sim.shuttle.speed=0.08"]
    assert main(["experiment", "estimation", *args, "--out", str(tmp_path)]) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["camera_delay_s"] == 0.3
    assert metrics["path"]["speed"] == 0.08
    log = read_log(tmp_path / "log.csv")["replay"]
    cruise = log[log[:, COLUMNS.index("cruising")] > 0.5]
    speed = np.hypot(cruise[:, COLUMNS.index("true_vx")], cruise[:, COLUMNS.index("true_vy")])
    assert np.allclose(speed, 0.08)


def _column(rows, name):
    return rows[:, COLUMNS.index(name)]


def test_the_camera_offset_explains_the_mean_error_and_calibrated_rms_leaves_it_out(short_run):
    metrics = json.loads((short_run / "metrics.json").read_text())
    # The offset reported is the one the world drew for the seed (read here from a world of its own).
    world = SimRobot(load_scenario(None, SCENARIO_DEFAULTS, seed=0).sim, seed=0).world
    offset = metrics["camera_offset"]
    assert [offset["x_mm"], offset["y_mm"], offset["yaw_mrad"]] == pytest.approx(1000 * world.camera.bias)
    log = read_log(short_run / "log.csv")
    for method in ("replay", "al1", "oracle"):
        rows = log[method][_column(log[method], "cruising") > 0.5]
        share = np.array([_column(rows, "offset_x"), _column(rows, "offset_y")])
        error = np.array([_column(rows, "err_x"), _column(rows, "err_y")])
        # A delay-aware estimate sits on the true pose plus the offset: the mean error is its share.
        np.testing.assert_allclose(error.mean(axis=1), share.mean(axis=1), atol=0.0008)
        raw, calibrated = metrics["rms_error_mm"][method], metrics["rms_error_calibrated_mm"][method]
        offset_mm = 1000 * math.hypot(*share.mean(axis=1))
        assert offset_mm > 2.0 and calibrated < raw
        assert raw**2 - calibrated**2 == pytest.approx(offset_mm**2, rel=0.25)


def test_calibration_error_is_the_offset_seen_from_the_corner():
    """A base at yaw 0.5 with its corner 0.2 m ahead: in f1 the offset's position is turned by -0.5
    and its yaw swings the 0.2 m lever."""
    yaw, (bx, by, byaw) = 0.5, (0.003, -0.001, 0.01)
    c, s = math.cos(yaw), math.sin(yaw)
    corner = np.eye(4)
    corner[:2, :2] = ((c, -s), (s, c))
    corner[:2, 3] = (1.0 + 0.2 * c, 2.0 + 0.2 * s)
    expected = (
        c * bx + s * by + 0.2 * (math.cos(byaw) - 1.0),
        -s * bx + c * by + 0.2 * math.sin(byaw),
        0.0,
    )
    got = calibration_error(np.array((bx, by, byaw)), np.array((1.0, 2.0, yaw)), corner)
    np.testing.assert_allclose(got, expected, atol=1e-15)


def test_the_oracle_row_has_no_camera_delay_and_bounds_the_others(short_run):
    metrics = json.loads((short_run / "metrics.json").read_text())
    methods = metrics["methods"]
    assert methods["oracle"]["camera_delay_s"] == 0.0 and methods["replay"]["camera_delay_s"] == 0.2
    assert metrics["camera_delay_s"] == 0.2
    # Its frames come straight away: the estimator starts on the first one 200 ms earlier.
    assert methods["oracle"]["estimator_start_s"] <= methods["replay"]["estimator_start_s"] - 0.19
    rms = metrics["rms_error_calibrated_mm"]
    assert rms["oracle"] <= 1.05 * rms["replay"] and rms["oracle"] < rms["apply_as_current"] / 2


def test_the_experiment_keeps_the_estimator_defaults_of_every_command(short_run, tmp_path):
    """No settings of its own: the scenario's estimator block is EstimatorConfig's defaults, and --set changes it."""
    import yaml

    saved = yaml.safe_load((short_run / "scenario.yaml").read_text())
    assert saved["estimator"] == to_dict(EstimatorConfig())
    args = ["--duration", "3", "--methods", "replay", "--set", "estimator.sigma_camera_p=0.007"]
    assert main(["experiment", "estimation", *args, "--out", str(tmp_path)]) == 0
    assert yaml.safe_load((tmp_path / "scenario.yaml").read_text())["estimator"]["sigma_camera_p"] == 0.007


def test_a_method_is_spelled_one_way(tmp_path, capsys):
    out = tmp_path / "never"
    assert main(["experiment", "estimation", "--methods", "apply-as-current", "--out", str(out)]) == 2
    allowed = "replay, al1, apply_as_current, ignore_camera, oracle"
    assert capsys.readouterr().err == (
        f"mobitasc experiment estimation: methods: 'apply-as-current' is not one of {allowed}\n"
    )
    assert not out.exists()
