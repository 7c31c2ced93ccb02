"""The run's log table: what the controller decided each cycle beside the simulator's truth then.

``log.csv`` holds LOG_COLUMNS: the controller's columns (CONTROL_COLUMNS, one row per cycle from
the loop's records) joined with the truth's (TRUTH_COLUMNS, from the simulated robot) of the same
control period. :class:`ControlLog` is the loop's log that builds the rows (and writes the bag and
the streamed csv); :func:`log_table` joins the two when the truth comes back at the end.
"""

from __future__ import annotations

import typing

import numpy as np

from mobitasc.estimation.model import PSI
from mobitasc.interface import Feedback
from mobitasc.io.logs.output_dir import CsvRowLog
from mobitasc.io.logs.run_log import RunLog
from mobitasc.jit import choose, compiled
from mobitasc.loop import CycleRecord
from mobitasc.robots import ARM_JOINTS

if typing.TYPE_CHECKING:
    from mobitasc.experiments.sim_truth import SimTruth

# The arm's joint positions as fed back (rad, ARM_JOINTS order), and the estimator's latest base pose
# (x m, y m, yaw rad) with its 1-sigma (from the covariance of the latest refresh, held between).
ARM_COLUMNS = tuple(f"q_{name}" for name in ARM_JOINTS)
ESTIMATE_COLUMNS = ("est_x", "est_y", "est_yaw", "est_sigma_x", "est_sigma_y", "est_sigma_yaw")
LOG_COLUMNS = (
    "t",
    "paper_state",
    "phase",
    "can",
    "fx",
    "fy",
    "fz",
    "true_fx",
    "true_fy",
    "true_fz",
    "yd_x",
    "yd_y",
    "yd_z",
    "base_x",
    "base_y",
    "base_yaw",
    "base_vx",
    "base_vy",
    "est_vx",
    "est_vy",
    "tcp_x",
    "tcp_y",
    "tcp_z",
    *ARM_COLUMNS,
    *ESTIMATE_COLUMNS,
)
# What the controller decided each cycle, and what the simulator's truth was then (LOG_COLUMNS
# holds both, joined by the control cycle).
CONTROL_COLUMNS = (
    "t",
    "paper_state",
    "phase",
    "can",
    "fx",
    "fy",
    "fz",
    "yd_x",
    "yd_y",
    "yd_z",
    "est_vx",
    "est_vy",
    *ARM_COLUMNS,
    *ESTIMATE_COLUMNS,
)
TRUTH_COLUMNS = (
    "t",
    "true_fx",
    "true_fy",
    "true_fz",
    "base_x",
    "base_y",
    "base_yaw",
    "base_vx",
    "base_vy",
    "tcp_x",
    "tcp_y",
    "tcp_z",
)
_CONTROL_AT = [LOG_COLUMNS.index(c) for c in CONTROL_COLUMNS]  # where each source's columns go in a log row
_TRUTH_AT = [LOG_COLUMNS.index(c) for c in TRUTH_COLUMNS[1:]]


def control_row(row, t, paper_state, phase, can, contact_force, yd_dot, chi_u_dot, q, estimate, sigma):
    """One CONTROL_COLUMNS row: time, states, can, the contact force, yd_dot (x, y, z), the base's
    (vx, vy), the arm's joints q (7), the base estimate (x, y, yaw) and its sigma (x, y, yaw)."""
    row[:4] = t, paper_state, phase, can
    row[4:7] = contact_force
    row[7:10] = yd_dot[:3]
    row[10:12] = chi_u_dot[:2]
    row[12:19] = q
    row[19:22] = estimate
    row[22:25] = sigma


def _control_row_loops(row, t, paper_state, phase, can, contact_force, yd_dot, chi_u_dot, q, estimate, sigma):
    row[0], row[1], row[2], row[3] = t, paper_state, phase, can
    for i in range(3):
        row[4 + i] = contact_force[i]
        row[7 + i] = yd_dot[i]
        row[19 + i] = estimate[i]
        row[22 + i] = sigma[i]
    row[10], row[11] = chi_u_dot[0], chi_u_dot[1]
    for i in range(7):
        row[12 + i] = q[i]


# One call a cycle (as numpy slice assignments it cost ~2 us a cycle).
control_row_kernel = compiled(_control_row_loops)
_control_row = choose(control_row_kernel, control_row)


class ControlLog:
    """The loop's records as CONTROL_COLUMNS rows (stamped with the end of the cycle, as the truth
    is), and the run's bag when it has one: a :class:`~mobitasc.loop.CycleLog`.

    With a ``csv`` log, each cycle is also written there as it ends (LOG_COLUMNS), with the truth
    of the same control period when ``truth`` (a :meth:`TruthRecorder.latest`) has it at hand: in
    this process; over the EGM link the truth comes back when the session ends, and the table the
    run writes at its end fills it in."""

    def __init__(self, capacity: int, bag: RunLog | None, period: float, states: tuple[str, ...]):
        self.rows = np.empty((capacity, len(CONTROL_COLUMNS)))  # one per cycle, written in place
        self.count = 0
        self.bag = bag
        self.period = period
        self.csv: CsvRowLog | None = None
        self.truth: typing.Callable[[], np.ndarray | None] | None = None
        self._row = np.full(len(LOG_COLUMNS), np.nan)  # the csv row, rebuilt each cycle
        self.states = states  # the log's phase column: the state's index in this order (the skill file's)
        self._phase, self._phase_index = None, 0
        self._sigma = np.full(3, np.nan)  # of the latest refreshed estimate; NaN before the first
        self.time = 0.0  # s, of the latest feedback (where a lost link left the controller)

    def feedback(self, feedback: Feedback) -> None:
        self.time = feedback.time
        if self.bag is not None:
            self.bag.feedback(feedback)

    def cycle(self, record: CycleRecord, feedback: Feedback) -> None:
        if self.count == len(self.rows):  # past the time limit (settling): room for as much again
            self.rows = np.concatenate([self.rows, np.empty_like(self.rows)])
        if record.phase is not self._phase:  # looked up once per state
            self._phase, self._phase_index = record.phase, self.states.index(record.phase)
        if record.estimate_state is not None:
            covariance = record.estimate_state.covariance
            self._sigma[:] = np.sqrt(np.diag(covariance)[[0, 1, PSI]])
        _control_row(
            self.rows[self.count],
            feedback.time,
            record.paper_state,
            self._phase_index,
            record.can,
            record.contact_force,
            record.yd_dot,
            record.chi_u_dot,
            feedback.q,
            record.estimate,
            self._sigma,
        )
        if self.csv is not None:
            self._write_row(self.rows[self.count])
        self.count += 1
        # After the row: a bag message stamped at the cycle's end may close a bag file, and a run
        # killed then must have the row of every cycle that file holds.
        if self.bag is not None:
            self.bag.cycle(record, feedback)

    def _write_row(self, control: np.ndarray) -> None:
        row = self._row
        row[_CONTROL_AT] = control
        truth = None if self.truth is None else self.truth()
        if truth is not None and round(truth[0] / self.period) == round(control[0] / self.period):
            row[_TRUTH_AT] = truth[1:]
        else:
            row[_TRUTH_AT] = np.nan
        self.csv.write(row)


def log_table(rows: np.ndarray, truth: SimTruth | None, period: float) -> np.ndarray:
    """LOG_COLUMNS rows: the controller's rows (CONTROL_COLUMNS) joined with the truth of the same control cycle (NaN where none)."""
    table = np.full((len(rows), len(LOG_COLUMNS)), np.nan)
    table[:, [LOG_COLUMNS.index(c) for c in CONTROL_COLUMNS]] = rows
    if truth is not None and len(truth.rows) and len(rows):
        truth_cycles = np.rint(truth.rows[:, 0] / period).astype(np.int64)
        cycles = np.rint(rows[:, 0] / period).astype(np.int64)
        at = np.minimum(np.searchsorted(truth_cycles, cycles), len(truth_cycles) - 1)
        found = np.flatnonzero(truth_cycles[at] == cycles)
        columns = [LOG_COLUMNS.index(c) for c in TRUTH_COLUMNS[1:]]
        table[np.ix_(found, columns)] = truth.rows[at[found], 1:]
    return table
