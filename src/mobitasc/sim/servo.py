"""The arm's inner joint servo: velocity references every control period, as ABB's external control.

Each control period the servo takes a joint velocity reference, delays it by ``delay_cycles``
periods (the external-control link), limits its change (acceleration limit) and its size
(velocity limit), and integrates it into a position setpoint that stays inside the joint limits
(less a margin). The MuJoCo position actuators (kp, kv) track that setpoint; since their kv damps
the absolute joint velocity, the velocity is fed forward: ctrl = setpoint + (kv / kp) qdot, which
removes the kv/kp * qdot lag of a plain position servo (docs/method.md, section 4).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mobitasc.errors import SimConfigError
from mobitasc.fields import bounded, check_fields
from mobitasc.jit import choose
from mobitasc.sim._kernels import servo_kernel


def servo_period(ref, queue, head, limits, fractions, dv, period, ff, velocity, setpoint, rows):
    """One period of the servo on the reference ``ref`` (overwritten); returns (non-finite count, head).

    Non-finite entries become 0; the ring buffer ``queue`` hands out the reference sent
    len(queue) periods ago (at ``head``). The delayed reference, clipped to the velocity limit,
    moves the velocity by at most ``dv``; the setpoint integrates it and stays inside the limits
    (rows lower, upper, velocity limit of ``limits``), and at a limit the velocity is what fits.
    Each substep's control is the setpoint at its fraction of the period plus the feed-forward
    ff * velocity.
    """
    finite = np.isfinite(ref)
    bad = int(np.count_nonzero(~finite))
    ref[~finite] = 0.0
    if len(queue):
        delayed = queue[head].copy()
        queue[head] = ref
        ref[:] = delayed
        head = (head + 1) % len(queue)
    lower, upper, vmax = limits
    target = np.minimum(np.maximum(ref, -vmax), vmax)
    v = np.minimum(np.maximum(target, velocity - dv), velocity + dv)
    start = setpoint.copy()
    end = np.minimum(np.maximum(start + v * period, lower), upper)
    velocity[:] = (end - start) / period
    setpoint[:] = end
    rows[:] = fractions[:, None] * (velocity * period) + (start + ff * velocity)
    return bad, head


_servo_period = choose(servo_kernel, servo_period)


@dataclasses.dataclass(frozen=True)
class ServoConfig:
    """Joint servo behaviour; the stiffness and damping are the scene's ``arm_kp`` / ``arm_kv``."""

    accel_limit: float = bounded(20.0, 0.0, 1000.0, "rad/s^2", "per joint, on the velocity reference", low_open=True)
    velocity_scale: float = bounded(
        1.0, 0.0, 1.0, "", "fraction of the description's joint velocity limits", low_open=True
    )
    delay_cycles: int = bounded(1, 0, 25, "periods", "control periods between a reference and its use", integer=True)
    limit_margin: float = bounded(0.005, 0.0, 0.2, "rad", "setpoints stay this far inside the joint limits")

    def __post_init__(self):
        check_fields(self, "servo", SimConfigError)


class JointServo:
    """Turns per-period velocity references into per-physics-step position actuator controls."""

    def __init__(
        self,
        config: ServoConfig,
        lower: np.ndarray,
        upper: np.ndarray,
        velocity_limit: np.ndarray,
        kp: float,
        kv: float,
        control_period: float,
        substeps: int,
    ):
        self.config = config
        # Rows lower, upper, velocity limit: one array for the kernel, the attributes view it.
        self._limits = np.array(
            [
                np.asarray(lower, float) + config.limit_margin,
                np.asarray(upper, float) - config.limit_margin,
                np.asarray(velocity_limit, float) * config.velocity_scale,
            ]
        )
        self.lower, self.upper, self.vmax = self._limits
        self.n = len(self.lower)
        self.period = control_period
        self.substeps = substeps
        self._ff = kv / kp
        self._dv = config.accel_limit * control_period
        # Fraction of the period elapsed at the end of each physics substep.
        self._fractions = np.arange(1, substeps + 1, dtype=float) / substeps
        self.setpoint = np.zeros(self.n)
        self.velocity = np.zeros(self.n)  # the reference in use, after delay and limits
        self.rows = np.zeros((substeps, self.n))  # ctrl for each physics substep of the period
        self._queue = np.zeros((config.delay_cycles, self.n))
        self._head = 0

    def reset(self, q: np.ndarray) -> None:
        self.setpoint[:] = np.clip(q, self.lower, self.upper)
        self.velocity[:] = 0.0
        self._queue[:] = 0.0
        self._head = 0
        self.rows[:] = self.setpoint

    def set_reference(self, qdot_ref: np.ndarray) -> int:
        """Take the reference for the coming period; returns how many entries were not finite (used as 0)."""
        ref = np.array(qdot_ref, dtype=float)
        if ref.shape != (self.n,):
            raise SimConfigError(f"qdot: expected {self.n} joint velocities, got shape {ref.shape}")
        # One kernel call: numpy's dispatch on 7-vectors cost several times the arithmetic.
        bad, self._head = _servo_period(
            ref,
            self._queue,
            self._head,
            self._limits,
            self._fractions,
            self._dv,
            self.period,
            self._ff,
            self.velocity,
            self.setpoint,
            self.rows,
        )
        return bad
