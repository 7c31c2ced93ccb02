"""The 7-axis arm (IRB 14000) on the EGM wire: joint order, units and speed limits.

EGM carries six robot joints plus the elbow in ``externalJoints[0]``; the physical chain order,
which is our arm-joint order (joint_1, joint_2, joint_7, joint_3, ..., joint_6), is
``[joints[0], joints[1], ext[0], joints[2], joints[3], joints[4], joints[5]]``. The wire is in
degrees and deg/s, everything inside in radians and rad/s.
"""

from __future__ import annotations

import numpy as np

__all__ = ["IRB14000_SPEED_LIMIT", "N_ARM_JOINTS", "egm_to_joints", "joints_to_egm"]

N_ARM_JOINTS = 7
# rad/s in arm-joint order, as the arm's URDF writes them (ABB's data sheet: 180 deg/s for axes
# 1, 2, 7 and 3, 400 deg/s for axes 4 to 6), so that no reference the controller's own velocity
# limit allows is clamped. Both ends clamp speed references to them.
IRB14000_SPEED_LIMIT = np.array([3.141592654] * 4 + [6.981317008] * 3)


def egm_to_joints(joints, external) -> np.ndarray:
    """EGM ``joints`` (6, deg) and ``externalJoints`` (>= 1, deg) -> arm joint positions (7, rad)."""
    j = np.asarray(joints, dtype=np.float64)
    e = np.asarray(external, dtype=np.float64)
    if j.shape != (6,) or e.ndim != 1 or e.size < 1:
        raise ValueError(f"need 6 robot joints and >= 1 external joint, got {j.shape} and {e.shape}")
    return np.deg2rad(np.array([j[0], j[1], e[0], j[2], j[3], j[4], j[5]]))


def joints_to_egm(q) -> tuple[list[float], list[float]]:
    """Arm joint values (7, rad or rad/s) -> EGM (``joints`` 6, ``externalJoints`` 1) in deg (or deg/s)."""
    d = np.rad2deg(np.asarray(q, dtype=np.float64))
    if d.shape != (N_ARM_JOINTS,):
        raise ValueError(f"need {N_ARM_JOINTS} arm joint values, got shape {d.shape}")
    return [d[0], d[1], d[3], d[4], d[5], d[6]], [d[2]]
