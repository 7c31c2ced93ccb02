"""Joint position limits as velocity bounds: k (q_min - q) <= qdot <= k (q_max - q).

A joint then approaches its position limit no faster than exponentially, with rate k (1/s).
Outside a limit the bounds cross; the solver swaps them, allowing only motion back inside.
"""

from __future__ import annotations

import math

import numpy as np

from mobitasc.errors import TaskSpecError
from mobitasc.jit import choose, compiled
from mobitasc.task.limits.limit import VelocityBounds


def position_bounds(q, position_lower, position_upper, gain, lower, upper):
    """lower = k (q_min - q), upper = k (q_max - q)."""
    np.multiply(gain, position_lower - q, out=lower)
    np.multiply(gain, position_upper - q, out=upper)


def _position_bounds_loops(q, position_lower, position_upper, gain, lower, upper):
    for i in range(q.size):
        lower[i] = gain * (position_lower[i] - q[i])
        upper[i] = gain * (position_upper[i] - q[i])


position_bounds_kernel = compiled(_position_bounds_loops)
_position_bounds = choose(position_bounds_kernel, position_bounds)


class JointPositionLimit:
    """Keep each controlled joint within [position_lower, position_upper] (rad or m), at rate ``gain``."""

    def __init__(self, position_lower, position_upper, gain: float = 10.0):
        self.position_lower = np.asarray(position_lower, dtype=float)
        self.position_upper = np.asarray(position_upper, dtype=float)
        n = self.position_lower.size
        if self.position_lower.shape != (n,) or self.position_upper.shape != (n,):
            raise TaskSpecError(
                f"position_upper: expected {n} values like position_lower, got shape {self.position_upper.shape}"
            )
        if np.any(~(self.position_lower < self.position_upper)):
            raise TaskSpecError("position_lower: every lower limit must be below its upper limit")
        if not (math.isfinite(gain) and gain > 0):
            raise TaskSpecError(f"gain: {gain!r} must be finite and > 0 (1/s)")
        self.gain = float(gain)
        self._bounds = VelocityBounds(np.zeros(n), np.zeros(n))

    def bounds(self, q: np.ndarray) -> VelocityBounds:
        """The bounds at q (the limit's buffers, overwritten by the next call); q must hold one value per joint."""
        _position_bounds(q, self.position_lower, self.position_upper, self.gain, self._bounds.lower, self._bounds.upper)
        return self._bounds
