"""The elbow's clearance to the plate after a run: its height above the plate's plane, from the
logged arm joints and the true base pose, by the robot description's forward kinematics."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from mobitasc.robots import ARM_JOINTS, BASE_JOINTS, Robot

ELBOW, PLATE = "elbow_l", "plate"


def elbow_clearance(robot: Robot, q_arm: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Per row: the elbow's signed height (m) above the plate's plane (its z = 0), in the plate frame.

    ``q_arm`` (n, 7) in ARM_JOINTS order, ``base`` (n, 3) the base pose (x, y, yaw); NaN where a
    row lacks either. This is what the skill's plane_clearance objective keeps above its margin.
    """
    arm, base_at = robot.joint_indices(ARM_JOINTS), robot.joint_indices(BASE_JOINTS)
    elbow, plate = robot.frame_id(ELBOW), robot.frame_id(PLATE)
    model, data = robot.model, robot.data
    q = robot.neutral()
    heights = np.full(len(q_arm), np.nan)
    for k in np.flatnonzero(np.all(np.isfinite(q_arm), axis=1) & np.all(np.isfinite(base), axis=1)):
        q[arm], q[base_at] = q_arm[k], base[k]
        pin.forwardKinematics(model, data, q)
        point = pin.updateFramePlacement(model, data, elbow).translation
        heights[k] = pin.updateFramePlacement(model, data, plate).actInv(point)[2]
    return heights
