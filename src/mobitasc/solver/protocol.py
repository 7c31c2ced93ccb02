"""The one interface every velocity solver offers the control cycle (Blender iTaSC's Solver).

A solver finds the controlled joint velocities qdot with A qdot = b, using the redundancy for a
secondary joint velocity qdot_0 (projected so that it changes no output), within the velocity
bounds of the given limits (objects with ``bounds(q) -> (lower, upper)``, such as
:mod:`mobitasc.task.limits`). A solver that has no use for q or the limits ignores them, so the
controller calls every solver the same way.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np


@runtime_checkable
class Solver(Protocol):
    """Joint velocities for A qdot = b; ``softened`` is true when the last solution relaxed the outputs."""

    softened: bool

    def solve(
        self,
        A: np.ndarray,
        b: np.ndarray,
        q: np.ndarray,
        qdot_0: np.ndarray | None = None,
        limits: Sequence | None = None,
    ) -> np.ndarray:
        """qdot (the solver's buffer: copy to keep) for outputs A (m x n), b (m), at joint positions q (n)."""
        ...
