"""The strategy's F/T front end: what the plate's force sensor says the can (or a collision) puts on it.

Each cycle's reading (fx, fy, fz of the plate wrench, plate axes) goes through four steps:
1. the median of the last three finite readings (drops single spikes; a reading that is missing,
   of the wrong length or not finite counts as none);
2. plus the plate's inertia, which the sensor also feels (it reads -m a): m times the base's
   acceleration, turned into plate axes by the base's yaw;
3. a first-order low pass with gain ``alpha`` per cycle;
4. minus the tare, which out of contact follows the filtered force slowly (``tare_gain`` per
   cycle, 0 in contact: a sudden push still shows). The first reading starts filter and tare.
The contact force is the tared force; the force the environment puts on f2 (the can, a generalized
force along the six task outputs) is minus it, with no torques.

:func:`plate_force` is the definition, :func:`plate_force_kernel` the compiled step that runs;
their state is one float buffer laid out by ``LAYOUT`` and read through named views
(:class:`ForceSensing`).
"""

from __future__ import annotations

import math

import numpy as np

from mobitasc.jit import choose, compiled

# The sensing state: (name, shape) in buffer order. The offsets below are counted from it.
LAYOUT = (("last", (3, 3)), ("force", (3,)), ("tare", (3,)), ("contact_force", (3,)), ("force_on_f2", (6,)))


def _offsets(layout) -> tuple[dict[str, int], int]:
    """Where each field starts in the buffer, and the buffer's size."""
    offsets, at = {}, 0
    for name, shape in layout:
        offsets[name] = at
        at += math.prod(shape)
    return offsets, at


OFFSETS, STATE_SIZE = _offsets(LAYOUT)
_LAST, _FORCE, _TARE, _CONTACT, _ON_F2 = (OFFSETS[name] for name, _ in LAYOUT)


def state_views(buffer: np.ndarray) -> dict[str, np.ndarray]:
    """The named views of a STATE_SIZE buffer, as LAYOUT lays it out."""
    return {name: buffer[OFFSETS[name] : OFFSETS[name] + math.prod(shape)].reshape(shape) for name, shape in LAYOUT}


def plate_force(wrench, state, count, plate_mass, yaw, ax, ay, alpha, tare_gain):
    """One F/T reading into the sensing ``state`` (the module's steps); the reading count, -1 when none came.

    ``count`` is how many finite readings came before; ``yaw``, ``ax``, ``ay`` the base's yaw and
    world-frame acceleration (the plate's inertia).
    """
    views = state_views(state)
    last, force, tare = views["last"], views["force"], views["tare"]
    finite = len(wrench) == 6 and bool(np.all(np.isfinite(wrench)))
    if finite:
        last[count % 3] = wrench[:3]
        if count == 0:
            last[1:] = wrench[:3]
        c, s = math.cos(yaw), math.sin(yaw)
        inertia = plate_mass * np.array(
            [c * ax + s * ay, -s * ax + c * ay, 0.0]
        )  # the base's acceleration in plate axes
        median = np.median(last, axis=0) + inertia
        if count == 0:
            force[:], tare[:] = median, median
        count += 1
        force += alpha * (median - force)
    if tare_gain > 0.0:
        tare += tare_gain * (force - tare)
    views["contact_force"][:] = force - tare
    views["force_on_f2"][:3] = -views["contact_force"]
    return count if finite else -1


def _plate_force_loops(wrench, state, count, plate_mass, yaw, ax, ay, alpha, tare_gain):
    c, s = math.cos(yaw), math.sin(yaw)
    inertia_x, inertia_y = plate_mass * (c * ax + s * ay), plate_mass * (-s * ax + c * ay)
    finite = wrench.shape[0] == 6
    for i in range(wrench.shape[0]):
        finite = finite and math.isfinite(wrench[i])
    if finite:
        first = count == 0
        row = count % 3
        for i in range(3):
            state[_LAST + 3 * row + i] = wrench[i]
            if first:
                state[_LAST + 3 + i] = wrench[i]
                state[_LAST + 6 + i] = wrench[i]
        count += 1
        for i in range(3):
            a, b, c3 = state[_LAST + i], state[_LAST + 3 + i], state[_LAST + 6 + i]
            median = max(min(a, b), min(max(a, b), c3))  # median of three
            if i == 0:
                median += inertia_x
            elif i == 1:
                median += inertia_y
            if first:  # the filter and the tare start from the plate's resting reading
                state[_FORCE + i] = median
                state[_TARE + i] = median
            state[_FORCE + i] += alpha * (median - state[_FORCE + i])
    for i in range(3):
        if tare_gain > 0.0:
            state[_TARE + i] += tare_gain * (state[_FORCE + i] - state[_TARE + i])
        state[_CONTACT + i] = state[_FORCE + i] - state[_TARE + i]
        state[_ON_F2 + i] = -state[_CONTACT + i]
    return count if finite else -1


plate_force_kernel = compiled(_plate_force_loops)
plate_force_step = choose(plate_force_kernel, plate_force)

TARE_TIME = 1.0  # s: out of contact the tare follows the plate reading this slowly, so a collision still shows


class ForceSensing:
    """The plate force the strategy acts on, from each cycle's F/T reading (the module's steps)."""

    def __init__(self, plate_mass: float, dt: float, force_filter: float):
        self.plate_mass = plate_mass
        self.alpha = 1.0 if force_filter <= 0 else min(1.0, dt / force_filter)
        self.tare_gain = min(1.0, dt / TARE_TIME)
        self.state = np.zeros(STATE_SIZE)
        views = state_views(self.state)
        self.last = views["last"]  # the last three finite forces
        self.last[:] = np.nan
        self.force = views["force"]  # low-pass plate force (plate frame), N, inertia-compensated
        self.tare = views["tare"]
        self.contact_force = views["contact_force"]  # tared plate force (plate frame), N
        self.force_on_f2 = views["force_on_f2"]  # what the environment puts on f2, along the task outputs
        self.readings = 0  # finite readings so far
        self.missing = 0  # consecutive cycles without a finite reading
        self._no_wrench = np.empty(0)

    def update(self, wrench: np.ndarray | None, yaw: float, acceleration: np.ndarray, in_contact: bool) -> None:
        """Take this cycle's reading (None: none came) with the base's yaw and acceleration; the tare holds in contact."""
        count = plate_force_step(
            self._no_wrench if wrench is None else np.asarray(wrench, dtype=float),
            self.state,
            self.readings,
            self.plate_mass,
            yaw,
            acceleration[0],
            acceleration[1],
            self.alpha,
            0.0 if in_contact else self.tare_gain,
        )
        if count < 0:
            self.missing += 1
        else:
            self.missing, self.readings = 0, count

    def tare_now(self) -> None:
        """Take the filtered force as the tare: the plate's reading just before the can touches it."""
        self.tare[:] = self.force
