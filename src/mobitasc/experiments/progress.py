"""The live progress line of ``mobitasc run``: simulated time, the state, the can, the cans placed.

:class:`ProgressLine` observes the loop's records like a :class:`~mobitasc.loop.CycleLog` and
draws :meth:`~mobitasc.experiments.console.Console.status` at most ``rate`` times a second of
wall time. Its per-cycle cost is two comparisons: the wall clock is read once per ``check_every``
simulated seconds, the record looked into only when the state changes. A can counts as placed
when the controller enters the paper's state 6 (release) with it; the simulator's truth judges
it at the end.
"""

from __future__ import annotations

import time

from mobitasc.experiments.console import Console
from mobitasc.interface import Feedback
from mobitasc.loop import CycleLog, CycleRecord

RELEASE_STATE = 6  # the paper's state number (Fig. 5) of the release and after


class ProgressLine:
    """A CycleLog-like observer that keeps the console's status line up to date; see the module."""

    def __init__(self, console: Console, time_limit: float, cans: int, rate: float = 10.0, check_every: float = 0.1):
        self.console = console
        self.time_limit = time_limit
        self.cans = cans
        self.draw_every = 1.0 / rate  # s of wall time
        self.check_every = check_every  # s of simulated time between looks at the wall clock
        self.placed: set[int] = set()
        self._phase = object()  # no state yet
        self._state = "starting"
        self._can = -1
        self._next_check = -float("inf")
        self._next_draw = -float("inf")

    def feedback(self, feedback: Feedback) -> None:
        pass

    def cycle(self, record: CycleRecord, feedback: Feedback) -> None:
        if record.phase != self._phase:
            self._phase, self._can = record.phase, record.can
            self._state = str(getattr(record.phase, "value", record.phase))
            if record.paper_state == RELEASE_STATE and record.can >= 0:
                self.placed.add(record.can)
        if record.time >= self._next_check:
            self._next_check = record.time + self.check_every
            now = time.monotonic()
            if now >= self._next_draw:
                self._next_draw = now + self.draw_every
                self.console.status(self.text(record.time))

    def text(self, t: float) -> str:
        can = f"can {self._can}" if self._can >= 0 else "no can"  # numbered from 0, as in the log and the summary
        warnings = self.console.warnings
        return (
            f"{self.console.prog}: t {t:5.1f} of {self.time_limit:g} s  {self._state:<13} {can}  "
            f"placed {len(self.placed)}/{self.cans}" + (f"  warnings {warnings}" if warnings else "")
        )


class Observed:
    """A loop's log and an observer of the same cycles, as one CycleLog (the observer sees the cycles only)."""

    def __init__(self, log: CycleLog, observer: ProgressLine):
        self.feedback = log.feedback
        self._log_cycle, self._observe = log.cycle, observer.cycle

    def cycle(self, record: CycleRecord, feedback: Feedback) -> None:
        self._log_cycle(record, feedback)
        self._observe(record, feedback)
