"""Preferred posture: pull every controlled joint towards a posture, qdot_0 = gain (posture - q)."""

from __future__ import annotations

import math

import numpy as np

from mobitasc.errors import TaskSpecError
from mobitasc.jit import choose, compiled
from mobitasc.task.chain import FeatureChain


def posture_velocity(posture, q_full, controlled, gain, qdot_0):
    """qdot_0 = gain (posture - q), q the controlled joints' entries of q_full."""
    qdot_0[:] = (posture - q_full[controlled]) * gain


def _posture_loops(posture, q_full, controlled, gain, qdot_0):
    for i in range(qdot_0.size):
        qdot_0[i] = (posture[i] - q_full[controlled[i]]) * gain


posture_kernel = compiled(_posture_loops)
_posture_velocity = choose(posture_kernel, posture_velocity)


class PreferredPosture:
    """Pull every controlled joint towards a preferred posture: qdot_0 = gain (posture - q).

    In the null space this only uses the redundancy, so the arm keeps a familiar shape instead of
    drifting towards its joint limits over long tasks.
    """

    def __init__(self, chain: FeatureChain, posture, gain: float = 0.5):
        self.chain = chain
        self.set_posture(posture)
        if not (math.isfinite(gain) and gain >= 0):
            raise TaskSpecError(f"gain: {gain!r} must be finite and >= 0 (1/s)")
        self.gain = gain
        self.qdot_0 = np.zeros(len(chain.controlled))

    def set_posture(self, posture) -> None:
        """Pull towards ``posture`` from now on (one finite value per controlled joint)."""
        posture = np.array(posture, dtype=float)
        if posture.shape != (len(self.chain.controlled),) or not np.all(np.isfinite(posture)):
            raise TaskSpecError(f"posture: expected {len(self.chain.controlled)} finite joint values, got {posture!r}")
        self.posture = posture

    def velocity(self) -> np.ndarray:
        _posture_velocity(self.posture, self.chain.q_full, self.chain.controlled, self.gain, self.qdot_0)
        return self.qdot_0
