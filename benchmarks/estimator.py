"""Timings of the base-pose estimator; the last line printed is one JSON object.

    python benchmarks/estimator.py

Median microseconds per call, measured on a synthetic 100 Hz IMU / 20 Hz wheel stream of a base
driving at up to 1 m/s and turning (:func:`mobitasc.estimation.motion.driving_log`: readings that
agree with each other, so that none is gated and the timings are of the fusion itself):

* ``imu_step_us``: one in-sequence IMU push (predict over the step + accelerometer/gyro update).
* ``replay_us_lagL`` / ``al1_us_lagL``: one camera push captured L IMU steps (plus 0.4 step) before
  the newest node, fused by rewind/replay or by Al1.
* ``filterpy_imu_step_us``: the same model and IMU step written against FilterPy's
  ``ExtendedKalmanFilter`` (predict + update), in the same run.

And ``mobitasc estimate`` end to end, in a process of its own, on a 1e6-line LOG.csv written into a
temporary directory (a base standing still, 100 Hz IMU, 20 Hz wheels, 3 Hz camera 200 ms late):
``stream_1e6_s``, its wall-clock seconds (start-up included), and ``stream_1e6_mb``, its peak
resident memory in MB (``VmHWM``; Linux only).
"""

from __future__ import annotations

import json
import math
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from mobitasc.estimation import BaseEstimator, EstimatorConfig
from mobitasc.estimation.model import IMU, N_STATES, PSI, WHEEL, Discretization, initial_covariance, measurement_noise
from mobitasc.estimation.motion import driving_log
from mobitasc.estimation.start import camera_start
from mobitasc.interface import Measurement
from mobitasc.io.logs.sensor_log import write_sensor_log

T = 0.01
LAGS = (10, 30, 100)


class Stream:
    """The IMU samples and wheel readings of a drive, captured (and here arriving) every T and 5 T."""

    def __init__(self, seconds: float):
        log = driving_log(seconds, np.random.default_rng(0), speed=1.0, yaw_rate=0.5)
        self.imu = [m for m in log.measurements if m.sensor == "imu"]
        self.wheel = [m for m in log.measurements if m.sensor == "wheel"]

    def imu_at(self, k: int) -> Measurement:
        m = self.imu[k - 1]
        return Measurement("imu", m.t_capture, m.t_capture, m.values)

    def wheel_at(self, k: int) -> Measurement:
        m = self.wheel[k // 5 - 1]
        return Measurement("wheel", m.t_capture, m.t_capture, m.values)


STREAM = Stream(250.0)


def feed(estimator: BaseEstimator, k: int) -> float:
    """Push step k's IMU sample (and the wheel sample every 5th step); return the IMU push time in s."""
    m = STREAM.imu_at(k)
    start = time.perf_counter()
    estimator.push(m)
    elapsed = time.perf_counter() - start
    if k % 5 == 0:
        estimator.push(STREAM.wheel_at(k))
    return elapsed


def _estimator(config: EstimatorConfig, method: str) -> BaseEstimator:
    """Started at t = 0 by the measured start on the drive's true initial pose."""
    readings = [(m.t_capture, code, list(m.values)) for code, m in ((IMU, STREAM.imu[0]), (WHEEL, STREAM.wheel[0]))]
    return BaseEstimator(config, method, None, 0.0, initial_state=camera_start(config, 0.0, (0.0, 0.0, 2.5), readings))


def imu_step_us(config: EstimatorConfig, steps: int = 20000) -> float:
    estimator = _estimator(config, "replay")
    times = [feed(estimator, k) for k in range(1, steps + 1)]
    return 1e6 * statistics.median(times[1000:])


def camera_us(config: EstimatorConfig, method: str, lag: int, frames: int = 200) -> float:
    """Median push time of a camera frame captured lag + 0.6 steps before the newest IMU node."""
    rng = np.random.default_rng(1)
    estimator = _estimator(config, method)
    gap = max(LAGS) + 20  # steps between frames, so each frame finds a clean history
    k, times = 0, []
    for _ in range(frames):
        for _ in range(gap):
            k += 1
            feed(estimator, k)
        state = estimator.estimate((k - lag - 0.6) * T)
        values = np.array([state.position[0], state.position[1], state.yaw]) + 0.002 * rng.standard_normal(3)
        frame = Measurement("camera", (k - lag - 0.6) * T, k * T, values)
        start = time.perf_counter()
        accepted = estimator.push(frame)
        times.append(time.perf_counter() - start)
        if not accepted:
            raise RuntimeError(f"benchmark frame rejected: {estimator.stats.last_rejection}")
    return 1e6 * statistics.median(times)


def filterpy_imu_step_us(config: EstimatorConfig, steps: int = 20000) -> float:
    """The same 11-state model and IMU update through FilterPy's ExtendedKalmanFilter."""
    discretization = Discretization(config)
    ekf = ExtendedKalmanFilter(dim_x=N_STATES, dim_z=3)
    ekf.F = discretization.transition(T, np.empty((N_STATES, N_STATES)))
    ekf.Q = discretization.noise(T, np.empty((N_STATES, N_STATES)))
    ekf.P = initial_covariance(config)
    ekf.R = np.diag(measurement_noise(config)[0])

    def hx(x):
        c, s = math.cos(x[PSI, 0]), math.sin(x[PSI, 0])
        ax, ay = x[4, 0], x[5, 0]
        return np.array([[c * ax + s * ay + x[6, 0]], [-s * ax + c * ay + x[7, 0]], [x[9, 0] + x[10, 0]]])

    def jacobian(x):
        c, s = math.cos(x[PSI, 0]), math.sin(x[PSI, 0])
        ax, ay = x[4, 0], x[5, 0]
        H = np.zeros((3, N_STATES))
        H[0, 4], H[0, 5], H[0, 6], H[0, PSI] = c, s, 1.0, -s * ax + c * ay
        H[1, 4], H[1, 5], H[1, 7], H[1, PSI] = -s, c, 1.0, -c * ax - s * ay
        H[2, 9] = H[2, 10] = 1.0
        return H

    times = []
    for k in range(1, steps + 1):
        z = STREAM.imu_at(k).values.reshape(3, 1)
        start = time.perf_counter()
        ekf.predict()
        ekf.update(z, jacobian, hx)
        times.append(time.perf_counter() - start)
    return 1e6 * statistics.median(times[1000:])


def stream_1e6(lines: int = 1_000_000) -> tuple[float, float]:
    """(seconds, peak MB) of ``mobitasc estimate LOG.csv --out EST.csv`` over a ``lines``-line log."""

    def standing_base(rng):
        # A base at rest, so that the filter's covariance stays sound over the log's 8000 s; the
        # filter does the same work per reading whatever the motion.
        pending, k = [], 0
        while True:
            k += 1  # 10 ms ticks: times from integers, so that the arrival order is exact
            yield Measurement("imu", k * 0.01, k * 0.01, rng.normal(0.0, (0.05, 0.05, 0.005)))
            if k % 5 == 0:
                yield Measurement("wheel", k * 0.01, k * 0.01, rng.normal(0.0, 0.01, 3))
            if k % 33 == 4:
                pending.append(Measurement("camera", k * 0.01, (k + 20) * 0.01, rng.normal((1.0, 0.5, 0.3), 0.003)))
            while pending and pending[0].t_arrival <= k * 0.01:
                yield pending.pop(0)

    # The peak of the command's own address space: VmHWM. ru_maxrss would not do: Linux carries it
    # over exec, and subprocess starts the child by vfork, so it reported this benchmark's own peak.
    report_peak = (
        "import sys; from mobitasc.cli import main; code = main(sys.argv[1:]); "
        "print(next(line.split()[1] for line in open('/proc/self/status') if line.startswith('VmHWM:'))); "
        "sys.exit(code)"
    )
    sources = pathlib.Path(__file__).resolve().parents[1] / "src"  # this checkout's, as the benchmark's imports
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(sources), os.environ.get("PYTHONPATH", "")])}
    with tempfile.TemporaryDirectory() as folder:
        log, out = pathlib.Path(folder) / "log.csv", pathlib.Path(folder) / "est.csv"
        readings = standing_base(np.random.default_rng(0))
        write_sensor_log(log, (next(readings) for _ in range(lines)))
        command = [sys.executable, "-c", report_peak, "estimate", str(log), "--out", str(out), "-q"]
        start = time.perf_counter()
        result = subprocess.run(command, capture_output=True, text=True, env=env)
        seconds = time.perf_counter() - start
    if result.returncode != 0:
        raise RuntimeError(f"mobitasc estimate failed ({result.returncode}): {result.stderr.strip()}")
    return seconds, int(result.stdout.split()[-1]) / 1024  # VmHWM is in kB


def main() -> None:
    config = EstimatorConfig()
    result = {"imu_step_us": imu_step_us(config)}
    for method in ("replay", "al1"):
        for lag in LAGS:
            result[f"{method}_us_lag{lag}"] = camera_us(config, method, lag)
    result["filterpy_imu_step_us"] = filterpy_imu_step_us(config)
    result["stream_1e6_s"], result["stream_1e6_mb"] = stream_1e6()
    result = {key: round(value, 2) for key, value in result.items()}
    for key, value in result.items():
        unit = "s" if key.endswith("_s") else "MB" if key.endswith("_mb") else "us"
        print(f"{key:>22}: {value:9.2f} {unit}")
    print(json.dumps(result))


if __name__ == "__main__":
    main()
