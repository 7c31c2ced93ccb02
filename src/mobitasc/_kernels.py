"""Compiled inner loops of the control cycle (numba).

A control cycle is a few hundred flops on 6x10 matrices; done as numpy calls it costs ~1 us of
interpreter overhead per call, which dominated the cycle (about 30 us). Each kernel here is one
call instead of 10-20, with as few arguments as it can (each array argument costs ~0.1 us to
unbox: buffers are packed and their users keep views). They are private: the modules that own the
mathematics (strategy.pick_place) document
it and call them. ``cache=True`` keeps the compiled code between processes.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def plate_force_kernel(wrench, last, count, inertia_x, inertia_y, alpha, tare_gain, force, tare, contact_force, force_on_f2):
    """One F/T reading into the strategy's plate force (see PickAndPlace._sense for the steps).

    ``wrench`` is the reading (6 values; an empty array when none came, and one with a non-finite
    value or of another length counts as none); ``last`` the last three
    finite forces (a median of three drops single spikes); ``inertia_x/y`` the plate's inertia to
    add back (plate axes, N); ``alpha`` the low-pass gain; ``tare_gain`` how far the tare follows
    the force this cycle (0 in contact). Returns the reading count (-1: no finite reading).
    """
    finite = wrench.shape[0] == 6
    for i in range(wrench.shape[0]):
        finite = finite and math.isfinite(wrench[i])
    if finite:
        first = count == 0
        row = count % 3
        for i in range(3):
            last[row, i] = wrench[i]
            if first:
                last[1, i] = wrench[i]
                last[2, i] = wrench[i]
        count += 1
        for i in range(3):
            a, b, c = last[0, i], last[1, i], last[2, i]
            median = max(min(a, b), min(max(a, b), c))  # median of three
            if i == 0:
                median += inertia_x
            elif i == 1:
                median += inertia_y
            if first:  # the filter and the tare start from the plate's resting reading
                force[i] = median
                tare[i] = median
            force[i] += alpha * (median - force[i])
    for i in range(3):
        if tare_gain > 0.0:
            tare[i] += tare_gain * (force[i] - tare[i])
        contact_force[i] = force[i] - tare[i]
        force_on_f2[i] = -contact_force[i]
    return count if finite else -1


# The strategy's sensed state (PickAndPlace._sense) in one float buffer, so that a cycle's sensing
# is one compiled call with few arguments; the strategy keeps views of it (sensed_views).
_CHI_U, _ESTIMATE, _CHI_U_DOT, _BASE_ACCELERATION, _FT_LAST, _FORCE, _TARE, _CONTACT_FORCE, _FORCE_ON_F2, SENSED_SIZE = 0, 3, 6, 9, 11, 20, 23, 26, 29, 35
_SENSED_LAYOUT = {
    "chi_u": (_CHI_U, (3,)), "estimate": (_ESTIMATE, (3,)), "chi_u_dot": (_CHI_U_DOT, (3,)), "base_acceleration": (_BASE_ACCELERATION, (2,)),
    "ft_last": (_FT_LAST, (3, 3)), "force": (_FORCE, (3,)), "tare": (_TARE, (3,)), "contact_force": (_CONTACT_FORCE, (3,)),
    "force_on_f2": (_FORCE_ON_F2, (6,)),
}


def sensed_views(buffer: np.ndarray) -> dict[str, np.ndarray]:
    """The named views of a SENSED_SIZE buffer, as sense_kernel lays it out."""
    return {name: buffer[offset : offset + math.prod(shape)].reshape(shape) for name, (offset, shape) in _SENSED_LAYOUT.items()}


@njit(cache=True)
def sense_kernel(wrench, sensed, count, plate_mass, alpha, tare_gain, pose_gain, dt, smooth):
    """The per-cycle arithmetic of PickAndPlace._sense on a sensed buffer (sensed_views).

    With ``smooth``, chi_u follows the estimate's rate at once and its error with gain
    ``pose_gain`` per cycle (the yaw error wrapped as spatial.wrap_angle does). Then the F/T
    reading goes through plate_force_kernel, adding back the plate's inertia: plate_mass times the
    base acceleration, in plate axes by chi_u's yaw. Returns plate_force_kernel's count.
    """
    chi_u, estimate, chi_u_dot = sensed[_CHI_U : _CHI_U + 3], sensed[_ESTIMATE : _ESTIMATE + 3], sensed[_CHI_U_DOT : _CHI_U_DOT + 3]
    if smooth:
        for i in range(3):
            rate = chi_u_dot[i]
            error = estimate[i] - chi_u[i]
            if i == 2:
                error = (error + math.pi) % (2 * math.pi) - math.pi
                if error == -math.pi:
                    error = math.pi
            chi_u[i] += rate * dt + pose_gain * (error - rate * dt)
    c, s = math.cos(chi_u[2]), math.sin(chi_u[2])
    ax, ay = sensed[_BASE_ACCELERATION], sensed[_BASE_ACCELERATION + 1]
    return plate_force_kernel(
        wrench, sensed[_FT_LAST : _FT_LAST + 9].reshape((3, 3)), count,
        plate_mass * (c * ax + s * ay), plate_mass * (-s * ax + c * ay), alpha, tare_gain,
        sensed[_FORCE : _FORCE + 3], sensed[_TARE : _TARE + 3], sensed[_CONTACT_FORCE : _CONTACT_FORCE + 3],
        sensed[_FORCE_ON_F2 : _FORCE_ON_F2 + 6],
    )
