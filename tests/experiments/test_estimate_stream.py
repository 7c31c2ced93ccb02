"""``mobitasc estimate`` streams: the same estimates as the batch filter, flat memory, and no output on bad input."""

import os
import pathlib
import subprocess
import sys
from decimal import Decimal

import numpy as np
import pytest

import mobitasc
from mobitasc.cli import main as mobitasc_main
from mobitasc.estimation import OOSM_METHODS, EstimatorConfig, EstimatorStats, estimate_log
from mobitasc.estimation.filter import BaseState
from mobitasc.estimation.model import N_STATES
from mobitasc.estimation.motion import driving_log
from mobitasc.estimation.offline import estimate_row, estimate_states
from mobitasc.estimation.synthetic import simulate
from mobitasc.experiments import estimate
from mobitasc.interface import Measurement
from mobitasc.io.logs.sensor_log import read_log, write_sensor_log

SOURCES = pathlib.Path(mobitasc.__file__).parents[1]


@pytest.fixture(scope="module")
def log():
    return simulate(EstimatorConfig(), 3.0, np.random.default_rng(5))


@pytest.mark.parametrize("method", OOSM_METHODS)
def test_streamed_estimates_equal_the_batch_filter(tmp_path, log, method):
    path, out = tmp_path / "log.csv", tmp_path / "est.csv"
    write_sensor_log(path, log.measurements)
    assert mobitasc_main(["estimate", str(path), "--method", method, "--out", str(out), "-q"]) == 0
    expected = estimate_log(read_log(path), method)
    np.testing.assert_array_equal(np.genfromtxt(out, delimiter=",", skip_header=1), np.array(expected))


def test_stream_states_takes_one_reading_at_a_time(log):
    """Fed by a generator that records how far it was read: the first estimate comes before the log is read whole."""
    taken = []

    def readings():
        for m in log.measurements:
            taken.append(m)
            yield m

    stats = EstimatorStats()
    states = estimate.stream_states(readings(), "replay", stats=stats)
    first = next(states)
    first_camera = next(i for i, m in enumerate(log.measurements) if m.sensor == "camera")
    assert len(taken) == first_camera + 1 < len(log.measurements) // 5
    rest = list(states)
    expected_stats = EstimatorStats()
    expected = estimate_states(log.measurements, "replay", stats=expected_stats)
    for got, want in zip([first, *rest], expected, strict=True):
        np.testing.assert_array_equal(got.state, want.state)
        np.testing.assert_array_equal(got.covariance, want.covariance)
    assert stats == expected_stats


def test_a_bad_row_further_down_leaves_no_output(tmp_path, log, capsys):
    path = tmp_path / "log.csv"
    write_sensor_log(path, log.measurements)
    lines = path.read_text().splitlines()
    lines[250] = "imu,1.0,1.0,0,0"
    path.write_text("\n".join(lines) + "\n")
    for out in (tmp_path / "est.csv", tmp_path / "odom"):
        assert mobitasc_main(["estimate", str(path), "--out", str(out)]) == 2
        assert (
            capsys.readouterr().err
            == f"mobitasc estimate: {path}:251: expected 6 fields (sensor,t_capture,t_arrival,a,b,c), got 5\n"
        )
        assert not out.exists()


def test_a_negative_variance_stops_the_output_with_exit_code_1(tmp_path, monkeypatch, capsys):
    """A filter fault is said in one line, and the estimates before it are kept."""

    def state(t, variance):
        covariance = np.eye(N_STATES) * variance
        return BaseState(t, np.zeros(2), 0.0, np.zeros(2), 0.0, np.zeros(2), covariance, np.zeros(N_STATES))

    states = [state(0.01, 1e-4), state(0.02, -1e-9)]
    monkeypatch.setattr(estimate, "stream_rows", lambda *args: iter([estimate_row(s) for s in states]))
    path, out = tmp_path / "log.csv", tmp_path / "est.csv"
    path.write_text("sensor,t_capture,t_arrival,a,b,c\nimu,0.01,0.01,0,0,0\n")
    assert mobitasc_main(["estimate", str(path), "--out", str(out)]) == 1
    assert capsys.readouterr().err == (
        "mobitasc estimate: the filter's covariance has a negative variance at t=0.020000 s; "
        f"1 estimates before it written to {str(out)!r}\n"
    )
    rows = out.read_text().splitlines()
    assert len(rows) == 2 and rows[1].startswith("0.01,0.0,0.0,0.0,")


def test_config_may_be_a_scenario_file(tmp_path, log):
    """The scenario's estimator block and method, as mobitasc run would use them; --method still wins."""
    path = tmp_path / "log.csv"
    write_sensor_log(path, log.measurements)
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text("estimator_method: apply_as_current\nestimator:\n  sigma_camera_p: 0.006\n")
    config = EstimatorConfig(sigma_camera_p=0.006)
    for extra, method in (([], "apply_as_current"), (["--method", "al1"], "al1")):
        out = tmp_path / f"{method}.csv"
        assert mobitasc_main(["estimate", str(path), "--config", str(scenario), "--out", str(out), *extra]) == 0
        expected = estimate_log(read_log(path), method, config)
        np.testing.assert_array_equal(np.genfromtxt(out, delimiter=",", skip_header=1), np.array(expected))
    scenario.write_text("estimator_method: ignore_camera\n")
    out = tmp_path / "ignore_camera.csv"
    assert mobitasc_main(["estimate", str(path), "--config", str(scenario), "--out", str(out)]) == 0
    expected = estimate_log(read_log(path), "ignore_camera")
    np.testing.assert_array_equal(np.genfromtxt(out, delimiter=",", skip_header=1), np.array(expected))


def _standing_base(lines: int):
    """A base at rest at (1, 0.5, 0.3): IMU 100 Hz, wheels 20 Hz, camera 3 Hz arriving 200 ms late."""
    rng = np.random.default_rng(0)
    pending, written, k = [], 0, 0
    while True:
        k += 1  # 10 ms ticks: times from integers, so that arrival order is exact
        due = [Measurement("imu", k * 0.01, k * 0.01, rng.normal(0.0, (0.05, 0.05, 0.005)))]
        if k % 5 == 0:
            due.append(Measurement("wheel", k * 0.01, k * 0.01, rng.normal(0.0, 0.01, 3)))
        if k % 33 == 4:
            pending.append(Measurement("camera", k * 0.01, (k + 20) * 0.01, rng.normal((1.0, 0.5, 0.3), 0.003)))
        while pending and pending[0].t_arrival <= k * 0.01:
            due.append(pending.pop(0))
        for m in due:
            yield m
            written += 1
            if written == lines:
                return


def _peak_rss_mb(log_path: pathlib.Path, out: pathlib.Path) -> float:
    """Peak resident memory (MB) of `mobitasc estimate LOG --out OUT` in a process of its own."""
    code = (
        "import resource, sys; from mobitasc.cli import main; code = main(sys.argv[1:]); "
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss); sys.exit(code)"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SOURCES), os.environ.get("PYTHONPATH", "")])}
    command = [sys.executable, "-c", code, "estimate", str(log_path), "--out", str(out), "-q"]
    result = subprocess.run(command, capture_output=True, text=True, env=env, check=True)
    return int(result.stdout.split()[-1]) / 1024  # ru_maxrss is in KiB on Linux


@pytest.mark.episode
@pytest.mark.skipif(sys.platform != "linux", reason="ru_maxrss in KiB is Linux's")
def test_memory_stays_flat_however_long_the_log(tmp_path):
    """2e5 lines peak where 2e3 do: far below what holding their estimates alone would take."""
    short, long = tmp_path / "short.csv", tmp_path / "long.csv"
    write_sensor_log(short, _standing_base(2_000))
    write_sensor_log(long, _standing_base(200_000))
    with long.open() as handle:
        imu_rows = sum(line.startswith("imu") for line in handle)
    floor = _peak_rss_mb(short, tmp_path / "short_est.csv")
    peak = _peak_rss_mb(long, tmp_path / "long_est.csv")
    held = imu_rows * N_STATES * N_STATES * 8 / 2**20  # MB: the covariances alone, were every estimate kept
    assert held > 150
    assert peak - floor < 20 < held / 5


def _log_text(measurements, shift: int) -> str:
    """A LOG.csv with every stamp moved by the integer ``shift`` s, added to the stamp's digits exactly."""
    lines = ["sensor,t_capture,t_arrival,a,b,c"]
    for m in measurements:
        stamps = (str(Decimal(repr(float(t))) + shift) for t in (m.t_capture, m.t_arrival))
        lines.append(",".join([m.sensor, *stamps, *map(repr, map(float, m.values))]))
    return "\n".join(lines) + "\n"


@pytest.mark.parametrize("method", ["replay", "al1"])
def test_epoch_stamps_of_1e15_s_give_the_estimates_of_unshifted_ones(tmp_path, method):
    """Read as floats, 1e15 s stamps would collapse to 0.125 s steps; the offsets keep their digits."""
    drive = driving_log(6.0, np.random.default_rng(2), speed=1.0, yaw_rate=0.5).measurements
    rows = {}
    for shift in (0, 10**15):
        path, out = tmp_path / f"log{shift}.csv", tmp_path / f"est{shift}.csv"
        path.write_text(_log_text(drive, shift))
        assert mobitasc_main(["estimate", str(path), "--out", str(out), "--method", method, "-q"]) == 0
        rows[shift] = np.loadtxt(out, delimiter=",", skiprows=1)
    plain, shifted = rows[0], rows[10**15]
    assert plain.shape == shifted.shape and len(plain) > 500
    np.testing.assert_allclose(shifted[:, 0] - 1e15, plain[:, 0], atol=0.2)  # the t column: a float's 1e15
    np.testing.assert_allclose(shifted[:, 1:3], plain[:, 1:3], rtol=0.0, atol=1e-6)  # x, y in m
    np.testing.assert_allclose(shifted[:, 3:], plain[:, 3:], rtol=0.0, atol=1e-6)
