"""The estimation experiment (paper Fig. 6) through the command line: metrics, log, figure, errors."""

import csv
import json
import math

import numpy as np
import pytest

from mobitasc.cli import main
from mobitasc.experiments.estimation import COLUMNS, METHODS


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
    """All four methods over the first two cruises (7 s)."""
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
