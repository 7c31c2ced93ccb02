"""The strategy's safety monitor: what ends a pick-and-place in a safe hold, checked every cycle.

A force above the safety limit, the can lost while it must be held, a lost F/T sensor, a base
estimate too uncertain while placing (the place task acts on it), or a state that outlasts its
timeout. The first that holds is the reason; the state machine then holds safely.
"""

from __future__ import annotations

import numpy as np

from mobitasc.strategy.config import StrategyConfig


class SafetyMonitor:
    def __init__(self, strategy: StrategyConfig):
        self.strategy = strategy

    def violation(
        self,
        phase_name: str,
        elapsed: float,
        contact_force: np.ndarray,
        must_hold: bool,
        holding: bool,
        ft_missing: int,
        needs_estimate: bool,
        pose_sigma: float,
    ) -> str | None:
        """Why the strategy must stop now (None: it may go on). ``phase_name`` and ``elapsed`` (s) of the current state."""
        s = self.strategy
        fx, fy, fz = contact_force.tolist()
        peak = max(abs(fx), abs(fy), abs(fz))
        if peak > s.safety_force:
            return f"force {peak:.1f} N above the safety limit {s.safety_force} N"
        if must_hold and not holding:
            return f"the can was lost in {phase_name}"
        if ft_missing >= s.ft_loss_cycles:
            return f"F/T reading lost for {ft_missing} cycles"
        if needs_estimate and pose_sigma > s.pose_sigma_limit:
            return f"base estimate lost: position sigma {1000 * pose_sigma:.0f} mm above {1000 * s.pose_sigma_limit:.0f} mm"
        if elapsed > s.state_timeout:
            return f"timeout in {phase_name} after {elapsed:.1f} s"
        return None
