"""The checks every value of a bag message passes (:mod:`mobitasc.io.logs.bag`): shapes, unit quaternions, covariances.

A wrong shape or a quaternion that is not a unit one is a programming error in the caller (a
ValueError naming the message field); a non-finite value passes: it is a reading, counted as such.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["cov", "planar_cov", "quat", "vec"]

_PLANAR = (0, 1, 5)  # x, y, yaw rows/columns of a ROS 6x6 (x, y, z, rx, ry, rz) covariance


def vec(values, n: int, name: str) -> np.ndarray:
    arr = np.array(values, dtype=np.float64)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    return arr


def quat(values, name: str) -> np.ndarray:
    q = vec(values, 4, f"{name} (x, y, z, w)")
    norm = math.sqrt(float(q @ q))
    if abs(norm - 1.0) > 1e-6:  # a non-finite one (NaN norm) passes: a reading, counted as such
        raise ValueError(f"{name} (x, y, z, w) must be a unit quaternion, norm {norm}")
    return q


def cov(values, n: int, name: str) -> np.ndarray:
    """An n x n covariance as its n*n values, row-major; all zeros (unknown, the ROS rule) when None."""
    if values is None:
        return np.zeros(n * n)
    arr = np.array(values, dtype=np.float64)
    if arr.shape != (n, n):
        raise ValueError(f"{name} must have shape ({n}, {n}), got {arr.shape}")
    return arr.ravel()


def planar_cov(values, name: str) -> np.ndarray:
    """A 3x3 covariance over (x, y, psi) as the ROS 6x6 over (x, y, z, rx, ry, rz)."""
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != (3, 3):
        raise ValueError(f"{name} must have shape (3, 3) over (x, y, psi), got {arr.shape}")
    full = np.zeros((6, 6))
    full[np.ix_(_PLANAR, _PLANAR)] = arr
    return full


def vec_rows(values, n: int, name: str) -> np.ndarray:
    """A sequence of n-vectors as an (m, n) array; ``name`` has a ``{}`` for the index of a bad one."""
    if len(values) == 0:
        return np.empty((0, n))
    try:
        arr = np.array(values, dtype=np.float64)
    except ValueError:  # ragged: the row-by-row check names the first bad one
        arr = None
    if arr is None or arr.ndim != 2 or arr.shape[1] != n:
        for i, row in enumerate(values):
            vec(row, n, name.format(i))
    return arr


def quat_rows(values, name: str) -> np.ndarray:
    """A sequence of unit quaternions (x, y, z, w) as an (m, 4) array (see :func:`quat`)."""
    arr = vec_rows(values, 4, name + " (x, y, z, w)")
    bad = np.abs(np.sqrt(np.einsum("ij,ij->i", arr, arr)) - 1.0) > 1e-6  # NaN norms pass, as in quat
    if bad.any():
        first = int(np.argmax(bad))
        quat(arr[first], name.format(first))
    return arr
