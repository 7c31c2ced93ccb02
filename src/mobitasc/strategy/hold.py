"""The simplest strategy: one task, its constraints set once, run every cycle the base is known.

The estimation experiment and the kinematic demo hold the TCP at a pose in the plate-corner
frame f1 while the base drives; until the base tracker has a pose (the first camera frame) the
arm keeps still.
"""

from __future__ import annotations

import numpy as np

from mobitasc.interface import Feedback
from mobitasc.loop import BaseTracker, Decision, Status
from mobitasc.task import CycleResult, TaskController


class HoldTask:
    """Run ``controller`` (its constraints as set) with the base as uncertainty coordinates."""

    def __init__(self, controller: TaskController):
        self.controller = controller
        self._still: np.ndarray | None = None
        self._status = Status("hold", 0, -1, np.zeros(3), None, False, "running")

    def start(self, feedback: Feedback) -> None:
        self._still = np.zeros_like(feedback.q)

    def decide(self, feedback: Feedback, base: BaseTracker) -> Decision:
        if not base.started:
            return Decision(None, qdot=self._still)  # nothing known of the base yet: keep the arm still
        return Decision(self.controller, uses_base=True)

    def conclude(self, feedback: Feedback, result: CycleResult | None) -> Status:
        return self._status
