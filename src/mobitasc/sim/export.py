"""The world's sensor stream in the ``mobitasc estimate`` log format, with the truth beside it.

LOG.csv: header ``sensor,t_capture,t_arrival,a,b,c``, rows in arrival order::

    imu,tc,ta,ax,ay,wz        body-frame acceleration m/s^2, gyro yaw rate rad/s
    wheel,tc,ta,vx,vy,wz      body-frame velocity m/s, yaw rate rad/s
    camera,tc,ta,x,y,psi      world position m, yaw rad

(F/T readings are not part of the estimator's log and are left out.)
TRUTH.csv: header ``t,x,y,psi,vx,vy,wz,ax,ay,alpha``: the base's true pose, velocity and
acceleration in the world frame, at the world's ``truth_rate``. Numbers are written with ``repr``
so they read back bit for bit.
"""

from __future__ import annotations

import csv
import pathlib

from mobitasc.errors import SimConfigError
from mobitasc.interface import Measurement

LOG_COLUMNS = ("sensor", "t_capture", "t_arrival", "a", "b", "c")
LOG_SENSORS = ("imu", "wheel", "camera")
TRUTH_COLUMNS = ("t", "x", "y", "psi", "vx", "vy", "wz", "ax", "ay", "alpha")


def write_sensor_log(path: str | pathlib.Path, measurements: list[Measurement]) -> int:
    """Write the base sensors' measurements (given in arrival order); returns the rows written."""
    rows = 0
    with pathlib.Path(path).open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(LOG_COLUMNS)
        for m in measurements:
            if m.sensor in LOG_SENSORS:
                writer.writerow(
                    [m.sensor, repr(float(m.t_capture)), repr(float(m.t_arrival))]
                    + [repr(float(v)) for v in m.values]
                )
                rows += 1
    return rows


def write_truth(path: str | pathlib.Path, rows) -> int:
    """Write truth rows ``(t, x, y, psi, vx, vy, wz, ax, ay, alpha)``; returns the rows written."""
    count = 0
    with pathlib.Path(path).open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(TRUTH_COLUMNS)
        for row in rows:
            writer.writerow([repr(float(v)) for v in row])
            count += 1
    return count


def export_episode(
    world, directory: str | pathlib.Path
) -> tuple[pathlib.Path, pathlib.Path]:
    """Write a recording world's LOG.csv and TRUTH.csv into ``directory``; returns both paths."""
    if not world.config.record:
        raise SimConfigError(
            "record: the world was created with record=False and kept no log to export"
        )
    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    log, truth = directory / "LOG.csv", directory / "TRUTH.csv"
    write_sensor_log(log, world.log)
    write_truth(truth, world.truth_log)
    return log, truth
