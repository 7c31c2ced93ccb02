"""The sensor log's one writer and one reader agree: what is written reads back bit for bit."""

from decimal import Decimal

import numpy as np

from mobitasc.interface import Measurement
from mobitasc.io.logs.sensor_log import LOG_COLUMNS, read_log, write_sensor_log


def _measurements(rng, count):
    """Random measurements in arrival order, F/T readings among them, some values non-finite."""
    sensors = ("imu", "wheel", "camera", "ft")
    arrival = np.cumsum(rng.uniform(0.0, 0.01, count))
    out = []
    for t_arrival in arrival:
        sensor = sensors[rng.integers(len(sensors))]
        values = rng.normal(size=6 if sensor == "ft" else 3) * 10.0 ** rng.integers(-12, 12)
        if rng.random() < 0.05:
            values[rng.integers(3)] = rng.choice([np.nan, np.inf, -np.inf])
        out.append(Measurement(sensor, float(t_arrival - rng.uniform(0.0, 0.05)), float(t_arrival), values))
    return out


def test_written_measurements_read_back_bit_for_bit(tmp_path):
    measurements = _measurements(np.random.default_rng(3), 500)
    path = tmp_path / "LOG.csv"
    rows = write_sensor_log(path, measurements)
    logged = [m for m in measurements if m.sensor != "ft"]  # F/T is not the estimator's
    assert rows == len(logged) < len(measurements)
    assert path.read_text().splitlines()[0] == ",".join(LOG_COLUMNS)
    back = read_log(path)
    assert [(m.sensor, m.t_capture, m.t_arrival) for m in back] == [
        (m.sensor, m.t_capture, m.t_arrival) for m in logged
    ]
    for read, written in zip(back, logged, strict=True):
        assert read.values.tobytes() == np.asarray(written.values, dtype=np.float64).tobytes()


def test_epoch_stamps_keep_their_digits_and_small_ones_stay_floats(tmp_path):
    """A float has 0.125 s steps at 1e15 s: from a stamp of 2^22 s on, the times are the file's digits."""
    path = tmp_path / "log.csv"
    path.write_text(
        f"{','.join(LOG_COLUMNS)}\nimu,0.25,0.26,0,0,0\n"
        "imu,1000000000000000.01,1000000000000000.012,0,0,0\nwheel,1000000000000000.05,1000000000000000.06,0,0,0\n"
    )
    small, first, second = read_log(path)
    assert type(small.t_capture) is float and small.t_capture == 0.25
    assert second.t_capture - first.t_capture == Decimal("0.04")
    assert first.t_arrival - first.t_capture == Decimal("0.002")
