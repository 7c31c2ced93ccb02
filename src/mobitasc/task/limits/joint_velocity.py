"""Joint velocity limits: -v_max <= qdot <= v_max."""

from __future__ import annotations

import numpy as np

from mobitasc.errors import TaskSpecError
from mobitasc.task.limits.limit import VelocityBounds


class JointVelocityLimit:
    """The same box at every q: |qdot_i| <= velocity_limit[i]."""

    def __init__(self, velocity_limit):
        self.velocity_limit = np.asarray(velocity_limit, dtype=float)
        if self.velocity_limit.ndim != 1 or np.any(~(self.velocity_limit > 0)):
            raise TaskSpecError(f"velocity_limit: expected one limit > 0 per controlled joint, got {velocity_limit!r}")
        self._bounds = VelocityBounds(-self.velocity_limit, self.velocity_limit.copy())

    def bounds(self, q: np.ndarray) -> VelocityBounds:
        return self._bounds
