"""Limits: velocity bounds at the joint positions, which the QP solver intersects and keeps."""

from mobitasc.task.limits.joint_position import JointPositionLimit
from mobitasc.task.limits.joint_velocity import JointVelocityLimit
from mobitasc.task.limits.limit import Limit, VelocityBounds

__all__ = ["JointPositionLimit", "JointVelocityLimit", "Limit", "VelocityBounds"]
