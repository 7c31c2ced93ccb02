"""Preferred joint value: steer one controlled joint towards a value, qdot_0[j] = gain (value - q_j)."""

from __future__ import annotations

import math

import numpy as np

from mobitasc.errors import TaskSpecError
from mobitasc.task.chain import FeatureChain


class PreferredJointValue:
    """Steer one controlled joint towards a preferred value: qdot_0[j] = gain (value - q_j)."""

    def __init__(self, chain: FeatureChain, joint: str, value: float, gain: float = 1.0):
        names = chain.spec.controlled_joints
        if joint not in names:
            raise TaskSpecError(f"joint: {joint!r} is not a controlled joint; controlled: {', '.join(names)}")
        if not (math.isfinite(gain) and gain >= 0):
            raise TaskSpecError(f"gain: {gain!r} must be finite and >= 0 (1/s)")
        self.chain = chain
        self.column = names.index(joint)
        self.q_index = int(chain.controlled[self.column])
        self.value = float(value)
        self.gain = gain
        self.qdot_0 = np.zeros(len(names))

    def velocity(self) -> np.ndarray:
        self.qdot_0[self.column] = self.gain * (self.value - self.chain.q_full[self.q_index])
        return self.qdot_0
