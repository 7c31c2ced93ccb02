"""Constraint controllers: one per output, producing the modified desired output velocity yd_dot.

Every controller here is one row of a single law (paper eqs. 1 and 2), integrated once per cycle:

    M yd_ddot = G (F - F_ref) - D (yd_dot - r_dot) - K e - K_i E,   e = y - r,   E = integral(e)

discretized implicitly in the damping so that it is stable for any dt:

    yd_dot[k+1] = (M yd_dot[k] + dt (G (F - F_ref) + D r_dot - K e - K_i E)) / (M + dt D)

with K_i nonzero on PI rows only. The controller kinds are parameter sets of it:

- :class:`VelocityConstraint`: M = 0, D = 1, so yd_dot = v_ref (search motions);
- :class:`ImpedanceConstraint`: position with impedance M, D, K about a reference r(t) (G = 1);
- :class:`ForceConstraint`: the impedance law with a force reference (K usually 0);
- :class:`PIConstraint`: M = 0, D = 1: yd_dot = r_dot - Kp e - Ki E (rotations).

Forces F are the generalized force the environment applies to f2 along each output (N for
translations, N m for rotations), so an impedance yields to it. Angular errors are wrapped.
All rows update in one step (:meth:`ConstraintBank.update`; :func:`constraint_step` in numpy,
the compiled kernel beside it runs); switching a row's
controller resets that row's state: the integral restarts at zero and the velocity state starts
from the current command, so the switch is bumpless.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mobitasc.errors import TaskSpecError
from mobitasc.jit import choose, compiled
from mobitasc.task.spec import ROTATIONAL, TaskSpec


def _require(condition: bool, field: str, value, allowed: str):
    if not condition:
        raise TaskSpecError(f"{field}: {value!r} is not allowed; {allowed}")


def _finite(field: str, value: float):
    _require(math.isfinite(value), field, value, "must be finite")


@dataclasses.dataclass(frozen=True)
class VelocityConstraint:
    """yd_dot = velocity (m/s or rad/s)."""

    velocity: float = 0.0

    def __post_init__(self):
        _finite("velocity", self.velocity)

    def row(self, y: float) -> tuple:
        return (0.0, 1.0, 0.0, 0.0, 0.0, 0.0, y, self.velocity)


@dataclasses.dataclass(frozen=True)
class ImpedanceConstraint:
    """Position about ``reference`` with inertia M (> 0), damping D (>= 0) and stiffness K (>= 0).

    ``reference=None`` holds the output where it is when the constraint is switched on.
    """

    M: float
    D: float
    K: float
    reference: float | None = None
    reference_rate: float = 0.0

    def __post_init__(self):
        _require(math.isfinite(self.M) and self.M > 0, "M", self.M, "inertia must be > 0")
        _require(math.isfinite(self.D) and self.D >= 0, "D", self.D, "damping must be >= 0")
        _require(math.isfinite(self.K) and self.K >= 0, "K", self.K, "stiffness must be >= 0")
        if self.reference is not None:
            _finite("reference", self.reference)
        _finite("reference_rate", self.reference_rate)

    def row(self, y: float) -> tuple:
        reference = y if self.reference is None else self.reference
        return (self.M, self.D, self.K, 0.0, 1.0, 0.0, reference, self.reference_rate)


@dataclasses.dataclass(frozen=True)
class ForceConstraint:
    """Regulate the contact force to ``force_reference`` (N or N m, on f2 along the output).

    The impedance law with F - F_ref in place of F: in steady state the output moves at
    ``reference_rate`` exactly when the force equals its reference. K (default 0) adds a spring
    to the output's value when switched on.
    """

    force_reference: float
    M: float
    D: float
    K: float = 0.0
    reference_rate: float = 0.0

    def __post_init__(self):
        _finite("force_reference", self.force_reference)
        _require(math.isfinite(self.M) and self.M > 0, "M", self.M, "inertia must be > 0")
        _require(math.isfinite(self.D) and self.D > 0, "D", self.D, "damping must be > 0 for force control")
        _require(math.isfinite(self.K) and self.K >= 0, "K", self.K, "stiffness must be >= 0")
        _finite("reference_rate", self.reference_rate)

    def row(self, y: float) -> tuple:
        return (self.M, self.D, self.K, 0.0, 1.0, self.force_reference, y, self.reference_rate)


@dataclasses.dataclass(frozen=True)
class PIConstraint:
    """yd_dot = reference_rate - kp e - ki integral(e), e = y - reference (wrapped for angles)."""

    kp: float
    ki: float = 0.0
    reference: float | None = None
    reference_rate: float = 0.0

    def __post_init__(self):
        _require(math.isfinite(self.kp) and self.kp >= 0, "kp", self.kp, "gain must be >= 0")
        _require(math.isfinite(self.ki) and self.ki >= 0, "ki", self.ki, "gain must be >= 0")
        if self.reference is not None:
            _finite("reference", self.reference)
        _finite("reference_rate", self.reference_rate)

    def row(self, y: float) -> tuple:
        reference = y if self.reference is None else self.reference
        return (0.0, 1.0, self.kp, self.ki, 0.0, 0.0, reference, self.reference_rate)


Constraint = VelocityConstraint | ImpedanceConstraint | ForceConstraint | PIConstraint

# Columns of the parameter table, one row per output.
_M, _D, _K, _KI, _G, _FREF, _REF, _RATE = range(8)


def constraint_step(params, y, force, dt, rotational, yd_dot, integral):
    """One implicit step of the constraint law for every output, in place; references advance by their rate.

    e = y - r (wrapped on rotational rows),  E += e dt,
    yd_dot = (M yd_dot + dt (G (F - F_ref) + D r_dot - K e - K_i E)) / (M + dt D)
    """
    M, D, K, K_i, G, F_ref, r, r_dot = params.T
    e = y - r
    e[rotational] = (e[rotational] + math.pi) % (2.0 * math.pi) - math.pi
    integral += e * dt
    yd_dot[:] = (M * yd_dot + dt * (G * (force - F_ref) + D * r_dot - K * e - K_i * integral)) / (M + dt * D)
    params[:, _REF] = r + r_dot * dt


def track_references(params, positional, reference, rate):
    """Reference and rate of the positional rows from ``reference``, ``rate``.

    Returns False, writing nothing, unless both hold one finite value per row.
    """
    if (
        reference.size != positional.size
        or rate.size != positional.size
        or not (np.all(np.isfinite(reference)) and np.all(np.isfinite(rate)))
    ):
        return False
    params[positional, _REF] = reference[positional]
    params[positional, _RATE] = rate[positional]
    return True


def _constraint_loops(params, y, force, dt, rotational, yd_dot, integral):
    """constraint_step in scalar loops, one compiled call."""
    for i in range(y.size):
        m, d, k, ki, g, fref, ref, rate = (
            params[i, _M],
            params[i, _D],
            params[i, _K],
            params[i, _KI],
            params[i, _G],
            params[i, _FREF],
            params[i, _REF],
            params[i, _RATE],
        )
        e = y[i] - ref
        if rotational[i]:
            e = (e + math.pi) % (2.0 * math.pi) - math.pi
        integral[i] += e * dt
        num = m * yd_dot[i] + dt * (g * (force[i] - fref) + d * rate - k * e - ki * integral[i])
        yd_dot[i] = num / (m + dt * d)
        params[i, _REF] = ref + rate * dt


def _track_loops(params, positional, reference, rate):
    """track_references in scalar loops."""
    m = positional.size
    if reference.size != m or rate.size != m:
        return False
    for i in range(m):
        if not (math.isfinite(reference[i]) and math.isfinite(rate[i])):
            return False
    for i in range(m):
        if positional[i]:
            params[i, _REF] = reference[i]
            params[i, _RATE] = rate[i]
    return True


constraint_kernel = compiled(_constraint_loops)
track_kernel = compiled(_track_loops)
_constraint_step = choose(constraint_kernel, constraint_step)
_track = choose(track_kernel, track_references)


class ConstraintBank:
    """The constraint controllers of every output of a task, switchable at run time."""

    def __init__(self, spec: TaskSpec, constraints: dict[str | int, Constraint] | None = None):
        self.spec = spec
        m = len(spec.outputs)
        self.params = np.zeros((m, 8))
        self.params[:, _D] = 1.0  # every output starts as a zero-velocity constraint
        self.kinds: list[Constraint] = [VelocityConstraint()] * m
        self.needs_force = False  # a ForceConstraint is on some output: update needs the force
        self.yd_dot = np.zeros(m)
        self.integral = np.zeros(m)
        self.rotational = np.array([name in ROTATIONAL for name in spec.outputs])
        self._no_force = np.zeros(m)
        self._positional = np.zeros(m, dtype=bool)  # rows holding a position reference (impedance, PI)
        self._y = np.zeros(m)  # last output values seen, for bumpless switching
        for output, constraint in (constraints or {}).items():
            self.set(output, constraint)

    def set(self, output: str | int, constraint: Constraint, y: float | None = None) -> None:
        """Switch one output's controller; its state restarts (bumpless in velocity).

        ``y`` is the output's current value, used where the constraint holds "here" (a
        reference of None); it defaults to the last value the bank saw.
        """
        if not isinstance(constraint, (VelocityConstraint, ImpedanceConstraint, ForceConstraint, PIConstraint)):
            raise TaskSpecError(f"constraint: {constraint!r} is not a constraint controller")
        index = self.spec.output_index(output)
        value = self._y[index] if y is None else float(y)
        self.params[index] = constraint.row(value)
        self.kinds[index] = constraint
        self.needs_force = any(
            isinstance(kind, ForceConstraint) for kind in self.kinds
        )  # read every cycle: kept, not searched
        self._positional[index] = isinstance(constraint, (ImpedanceConstraint, PIConstraint))
        self.integral[index] = 0.0
        if isinstance(constraint, VelocityConstraint):
            self.yd_dot[index] = constraint.velocity

    def set_reference(self, output: str | int, reference: float, rate: float = 0.0) -> None:
        """Move a position reference (and its rate) without resetting the controller."""
        index = self.spec.output_index(output)
        if not (math.isfinite(reference) and math.isfinite(rate)):
            raise TaskSpecError(f"reference: {reference!r}, rate {rate!r} for output {output!r} must be finite")
        self.params[index, _REF] = reference
        self.params[index, _RATE] = rate

    def track(self, reference: np.ndarray, rate: np.ndarray) -> None:
        """Move the references of every position-type output (impedance, PI) along a trajectory.

        ``reference`` and ``rate`` hold one value per output; outputs under velocity or force
        control keep theirs. Nothing is reset.
        """
        if not _track(self.params, self._positional, reference, rate):
            raise TaskSpecError(
                f"reference: {reference!r}, rate {rate!r} must be {self._positional.size} finite values each"
            )

    def reset(self) -> None:
        """Zero every output's velocity state and integral."""
        self.yd_dot[:] = 0.0
        self.integral[:] = 0.0

    def update(self, y: np.ndarray, force: np.ndarray | None, dt: float) -> np.ndarray:
        """One controller step for all outputs; returns yd_dot (a view of the bank's state).

        References with a rate advance with it, so a moving reference needs no per-cycle call.
        """
        self._y[:] = y
        _constraint_step(
            self.params, y, self._no_force if force is None else force, dt, self.rotational, self.yd_dot, self.integral
        )
        return self.yd_dot
