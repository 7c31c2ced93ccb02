"""The sensor log (LOG.csv), written by the simulator and read by ``mobitasc estimate``; estimates (EST.csv) out.

LOG.csv: header ``sensor,t_capture,t_arrival,a,b,c`` (``LOG_COLUMNS``); one row per measurement,
in arrival order::

    imu,t_capture,t_arrival,ax,ay,wz        body-frame acceleration m/s^2, gyro yaw rate rad/s
    wheel,t_capture,t_arrival,vx,vy,wz      body-frame velocity m/s, yaw rate rad/s
    camera,t_capture,t_arrival,x,y,psi      world position m, yaw rad

Times are in seconds on one clock; stamps of 2^22 s and more (epoch times) are read as Decimal, so
that the estimator's times, relative to the first stamp, keep the digits a float would drop. Only the estimator's sensors are logged (F/T readings are
left out). Numbers are written with ``repr`` so they read back bit for bit. A row that cannot be read
(not UTF-8, longer than ``MAX_LINE_BYTES``, malformed) raises :class:`LogFormatError` with its line
number. Non-finite *values* (nan, inf) are read as such: the estimator rejects and counts
them, as it would on the robot. EST.csv: header ``t,x,y,psi,vx,vy,wz,sx,sy,spsi``.
"""

from __future__ import annotations

import csv
import math
import pathlib
from collections.abc import Iterator
from decimal import Decimal

import numpy as np

from mobitasc.errors import LogFormatError
from mobitasc.estimation.model import SENSOR_NAMES
from mobitasc.estimation.offline import EST_COLUMNS
from mobitasc.interface import Measurement

LOG_COLUMNS = ("sensor", "t_capture", "t_arrival", "a", "b", "c")
MAX_LINE_BYTES = 4096  # six numbers at full precision take under 200
# Below 2^22 s (48 days) a float keeps a stamp to the nanosecond; from a larger first stamp on
# (epoch times), the times are Decimal, so that their offsets from the first stamp keep every digit.
EXACT_FROM_S = 2.0**22


def _lines(path: pathlib.Path):
    """(line number, text) of each line, read with a length limit: a huge field is a wrong file, not a row."""
    with path.open("rb") as handle:
        number = 0
        while line := handle.readline(MAX_LINE_BYTES + 1):
            number += 1
            if len(line) > MAX_LINE_BYTES and not line.endswith(b"\n"):
                raise LogFormatError(f"{path}:{number}: line longer than {MAX_LINE_BYTES} bytes; a row is six numbers")
            try:
                yield number, line.decode("utf-8")
            except UnicodeDecodeError as error:
                raise LogFormatError(
                    f"{path}:{number}: not UTF-8 text ({error.reason} at column {error.start + 1})"
                ) from None


def iter_log(path: str | pathlib.Path) -> Iterator[Measurement]:
    """The measurements of a LOG.csv, one at a time in file (arrival) order, each checked as it is read."""
    path = pathlib.Path(path)
    lines = _lines(path)
    _, first = next(lines, (1, ""))
    header = next(csv.reader([first]), [])
    if tuple(cell.strip() for cell in header) != LOG_COLUMNS:
        raise LogFormatError(f"{path}:1: header must be {','.join(LOG_COLUMNS)}, got {','.join(header)!r}")
    previous_arrival = -math.inf
    exact = False  # stamps as Decimal, from the first one too large for a float's nanoseconds on
    for line, text in lines:
        # A plain split is the csv module's answer on a line without quotes, and several times faster.
        row = text.split(",") if '"' not in text else next(csv.reader([text]), [])
        if len(row) != len(LOG_COLUMNS):
            if not row or (len(row) == 1 and not row[0].strip()):
                continue
            raise LogFormatError(
                f"{path}:{line}: expected {len(LOG_COLUMNS)} fields ({','.join(LOG_COLUMNS)}), got {len(row)}"
            )
        sensor = row[0].strip()
        if sensor not in SENSOR_NAMES:
            raise LogFormatError(f"{path}:{line}: sensor must be one of {', '.join(SENSOR_NAMES)}, got {sensor!r}")
        try:
            t_capture, t_arrival, a, b, c = map(float, row[1:])
        except ValueError:
            name, cell = next((n, cell) for n, cell in zip(LOG_COLUMNS[1:], row[1:]) if not _is_number(cell))
            raise LogFormatError(f"{path}:{line}: {name} must be a number, got {cell.strip()!r}") from None
        if not (math.isfinite(t_capture) and math.isfinite(t_arrival)):
            name, value = ("t_capture", t_capture) if not math.isfinite(t_capture) else ("t_arrival", t_arrival)
            raise LogFormatError(f"{path}:{line}: {name} must be a finite time in s, got {value!r}")
        exact = exact or abs(t_capture) >= EXACT_FROM_S
        if exact:
            t_capture, t_arrival = Decimal(row[1]), Decimal(row[2])
        if t_arrival < t_capture:
            raise LogFormatError(f"{path}:{line}: t_arrival {t_arrival!r} must be >= t_capture {t_capture!r}")
        if t_arrival < previous_arrival:
            raise LogFormatError(
                f"{path}:{line}: rows must be in arrival order; t_arrival {t_arrival!r} < previous {previous_arrival!r}"
            )
        previous_arrival = t_arrival
        yield Measurement(sensor, t_capture, t_arrival, np.array((a, b, c)))


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def read_log(path: str | pathlib.Path) -> list[Measurement]:
    """The measurements of a LOG.csv, in file (arrival) order (:func:`iter_log`, all at once)."""
    return list(iter_log(path))


def write_sensor_log(path: str | pathlib.Path, measurements) -> int:
    """Write the estimator's sensors' measurements (given in arrival order) as a LOG.csv; returns the rows written."""
    rows = 0
    with pathlib.Path(path).open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(LOG_COLUMNS)
        for m in measurements:
            if m.sensor in SENSOR_NAMES:
                writer.writerow(
                    [m.sensor, repr(float(m.t_capture)), repr(float(m.t_arrival))] + [repr(float(v)) for v in m.values]
                )
                rows += 1
    return rows


def write_estimates(path: str | pathlib.Path, rows) -> None:
    """Write estimator rows (``EST_COLUMNS``) as an EST.csv, at full float precision, as they come."""
    with pathlib.Path(path).open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(EST_COLUMNS)
        for row in rows:  # one at a time: ``rows`` may be a generator whose estimates are still to come
            # csv.writer's own line, joined here: a third faster, and the float reprs are most of the work
            handle.write(",".join(map(float.__repr__, map(float, row))) + "\r\n")
