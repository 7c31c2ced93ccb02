"""The strategy's moves: minimum-jerk paths between two vectors, on a clock that can slow down.

A move's clock runs at ``speed`` against real time. A Cartesian move the arm cannot follow (the
solver had to relax the outputs last cycle: a singularity or the joint limits ahead) slows down,
else the outputs drift off the path (:func:`paced`): its clock runs at half the speed per relaxed
cycle (never below MOVE_MIN_SPEED, so it still ends), and takes up real time again over
MOVE_RESUME_TIME.

A step of the clock longer than ``longest_step`` counts as ``longest_step``: feedback that stopped
coming (a lost link) left the robot standing, so the move goes on from where it was, instead of
jumping ahead by the gap and driving the arm there at once.
"""

from __future__ import annotations

import math

import numpy as np

MOVE_MIN_SPEED, MOVE_RESUME_TIME = 0.1, 0.1  # -, s: a slowed move's clock


class MinJerk:
    """A minimum-jerk move between two vectors over ``duration`` s, on its own clock (started at t0)."""

    def __init__(self, start, goal, t0: float, duration: float):
        self.start, self.goal = np.asarray(start, float), np.asarray(goal, float)
        self.duration = max(duration, 1e-6)
        self._delta = self.goal - self.start
        self._clock, self._last = 0.0, t0  # s of the move done; when the clock was last advanced

    def at(self, t: float, speed: float = 1.0, longest_step: float = math.inf) -> tuple[np.ndarray, np.ndarray]:
        """Advance the clock to time t at ``speed`` (1: real time, 0: held), by at most ``longest_step``
        of time (module docstring); the position and rate then."""
        self._clock = min(self._clock + speed * min(t - self._last, longest_step), self.duration)
        self._last = t
        s = self._clock / self.duration
        shape = s**3 * (10 - 15 * s + 6 * s * s)
        rate = speed * 30 * s * s * (1 - s) ** 2 / self.duration if 0.0 < s < 1.0 else 0.0
        return self.start + shape * self._delta, rate * self._delta

    def done(self) -> bool:
        return self._clock >= self.duration


def paced(speed: float, relaxed: bool, dt: float) -> float:
    """A move's clock speed for this cycle, from the last one's and whether the solver relaxed the outputs."""
    return max(MOVE_MIN_SPEED, 0.5 * speed) if relaxed else min(1.0, speed + dt / MOVE_RESUME_TIME)
