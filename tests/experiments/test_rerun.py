"""A run re-estimated: `mobitasc run` -> its bag and estimator.yaml -> `mobitasc estimate RUN_DIR` gives the run's /odom."""

from __future__ import annotations

import ast
import dataclasses

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from mobitasc.cli import main as mobitasc
from mobitasc.errors import MobitascError
from mobitasc.estimation import EstimatorConfig
from mobitasc.estimation.rerun import SETTINGS_FILE, RunEstimator
from mobitasc.experiments.episode import BAG, run_episode
from mobitasc.experiments.scenario import load_scenario

# 6 s, the frames captured from 1 s to 3 s up to 3 s late and out of order (some beyond the 1.5 s history).
LATE_FRAMES = [
    "cans.count=1",
    "time_limit=6",
    "faults.camera_late.enabled=true",
    "faults.camera_late.start=1.0",
    "faults.camera_late.duration=2.0",
]


def _odometry(bag) -> np.ndarray:
    """(t, x, y, yaw, pose covariance (36)) of each /odom message."""
    rows = []
    with AnyReader([bag]) as reader:
        for connection, _, raw in reader.messages([c for c in reader.connections if c.topic == "/odom"]):
            msg = reader.deserialize(raw, connection.msgtype)
            stamp, pose = msg.header.stamp, msg.pose.pose
            yaw = 2 * np.arctan2(pose.orientation.z, pose.orientation.w)
            rows.append([stamp.sec + 1e-9 * stamp.nanosec, pose.position.x, pose.position.y, yaw, *msg.pose.covariance])
    return np.array(rows)


@pytest.fixture(scope="module")
def late_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    metrics = run_episode(load_scenario(overrides=LATE_FRAMES), out)
    return out, metrics


@pytest.mark.episode
def test_a_run_re_estimated_gives_its_estimate_at_every_refresh(late_run, tmp_path, capsys):
    run, metrics = late_run
    assert metrics["injected_faults"]["camera_late"] > 0
    assert mobitasc(["estimate", str(run), "--out", str(tmp_path / "est.csv")]) == 0
    assert mobitasc(["estimate", str(run), "--out", str(tmp_path / "odom")]) == 0
    summary = capsys.readouterr().err
    in_run = _odometry(run / BAG)
    assert len(in_run) > 400
    rows = np.genfromtxt(tmp_path / "est.csv", delimiter=",", skip_header=1)
    assert rows.shape == (len(in_run), 10)
    np.testing.assert_allclose(rows[:, 0], in_run[:, 0], rtol=0, atol=1e-9)  # the same refresh times
    assert np.max(np.hypot(rows[:, 1] - in_run[:, 1], rows[:, 2] - in_run[:, 2])) < 1e-6  # m
    assert np.max(np.abs(np.angle(np.exp(1j * (rows[:, 3] - in_run[:, 3]))))) < 1e-6  # rad
    # the /odom bag out carries the same estimates with their covariances
    again = _odometry(tmp_path / "odom")
    np.testing.assert_allclose(again, in_run, rtol=1e-6, atol=1e-9)
    # the run's rejections (late frames beyond the history) were the estimate's too
    rejected = ast.literal_eval(summary.splitlines()[0].split("rejected ")[1])
    assert rejected["too_old"] > 0 and sum(rejected.values()) == metrics["estimator_rejections"]


@pytest.mark.episode
def test_a_run_re_estimated_another_way_differs(late_run, tmp_path, capsys):
    """--method overrides the run's: al1 is not replay, so the flag reaches the estimator."""
    run, _ = late_run
    assert mobitasc(["estimate", str(run), "--method", "al1", "--out", str(tmp_path / "al1.csv")]) == 0
    rows = np.genfromtxt(tmp_path / "al1.csv", delimiter=",", skip_header=1)
    in_run = _odometry(run / BAG)
    assert rows.shape[0] == len(in_run)
    assert np.max(np.hypot(rows[:, 1] - in_run[:, 1], rows[:, 2] - in_run[:, 2])) > 1e-6
    error_code = mobitasc(["estimate", str(run), "--initial-pose", "0", "0", "0", "--out", str(tmp_path / "x.csv")])
    assert error_code == 2 and "--initial-pose: not with a run directory" in capsys.readouterr().err


def test_estimator_settings_read_back_bit_for_bit(tmp_path):
    settings = RunEstimator("al1", 0.01, True, EstimatorConfig(q_a=0.1 / 3, sigma_camera_p=1e-3 * 7))
    path = tmp_path / SETTINGS_FILE
    path.write_text(settings.to_yaml())
    assert RunEstimator.load(path) == settings
    assert dataclasses.astuple(RunEstimator.load(path).config) == dataclasses.astuple(settings.config)


@pytest.mark.parametrize(
    "text, message",
    [
        ("method: kalman\n", r"method 'kalman' is not one of replay, al1"),
        ("period: 0\n", r"period 0 must be a positive finite number of seconds"),
        ("catch_up: 1\n", r"catch_up 1 must be true or false"),
        ("smoothing: 1\n", r"unknown key 'smoothing'; allowed keys: method, period, catch_up, estimator"),
        ("estimator: {q_jerk: 1}\n", r"estimator: unknown estimator config key 'q_jerk'"),
    ],
)
def test_bad_estimator_settings_name_the_file_and_key(tmp_path, text, message):
    path = tmp_path / SETTINGS_FILE
    path.write_text(text)
    with pytest.raises(MobitascError, match=f"estimator settings '{path}': {message}"):
        RunEstimator.load(path)
