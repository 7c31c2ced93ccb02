"""What a limit is: inequalities on the joint velocities that the QP solver must keep.

A limit (pink's ``limits/limit.py``, mink's ``Constraint``) looks at the controlled joint positions
q and returns a box on qdot, :class:`VelocityBounds`; the solver intersects the boxes of all its
limits (the tightest bound of each joint wins), so limits compose.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np


class VelocityBounds(NamedTuple):
    """lower <= qdot <= upper over the controlled joints (rad/s or m/s). Arrays may be the limit's buffers."""

    lower: np.ndarray
    upper: np.ndarray


@runtime_checkable
class Limit(Protocol):
    """Velocity bounds at the controlled joint positions q (spec.controlled_joints order)."""

    def bounds(self, q: np.ndarray) -> VelocityBounds: ...
