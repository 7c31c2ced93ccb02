"""What a secondary objective is: a joint velocity for the redundancy.

An objective returns qdot_0 over the controlled joints each cycle, which the solver projects into
the null space of the outputs so that it changes no output. It reads the kinematics that its
``chain`` (the controller's :class:`FeatureChain`) computed this cycle.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from mobitasc.task.chain import FeatureChain


@runtime_checkable
class Objective(Protocol):
    """qdot_0 (controlled joints, rad/s or m/s) from the chain's state at this cycle."""

    chain: FeatureChain

    def velocity(self) -> np.ndarray: ...
