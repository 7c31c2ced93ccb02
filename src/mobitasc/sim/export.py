"""The world's sensor stream as a sensor log (LOG.csv, :mod:`mobitasc.io.logs.sensor_log`), with the truth beside it.

TRUTH.csv: header ``t,x,y,psi,vx,vy,wz,ax,ay,alpha``: the base's true pose, velocity and
acceleration in the world frame, at the world's ``truth_rate``. Numbers are written with ``repr``
so they read back bit for bit.
"""

from __future__ import annotations

import csv
import pathlib

from mobitasc.errors import SimConfigError
from mobitasc.io.logs.sensor_log import write_sensor_log

TRUTH_COLUMNS = ("t", "x", "y", "psi", "vx", "vy", "wz", "ax", "ay", "alpha")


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


def export_episode(world, directory: str | pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    """Write a recording world's LOG.csv and TRUTH.csv into ``directory``; returns both paths."""
    if not world.config.record:
        raise SimConfigError("record: the world was created with record=False and kept no log to export")
    directory = pathlib.Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    log, truth = directory / "LOG.csv", directory / "TRUTH.csv"
    write_sensor_log(log, world.log)
    write_truth(truth, world.truth_log)
    return log, truth
