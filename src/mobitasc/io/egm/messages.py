"""What each end of the link reads from and writes into EGM messages (degrees, 7-axis order).

The robot side writes its feedback as an ``EgmRobot`` and reads the speed reference of an
``EgmSensor``; the controller side reads the feedback (:class:`RobotSample`) and writes its
speed references. Each reader returns None for a message that lacks what its end needs.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mobitasc.interface import Feedback
from mobitasc.io.egm.codec import (
    EgmClock,
    EgmFeedBack,
    EgmHeader,
    EgmJoints,
    EgmMCIState,
    EgmMeasuredForce,
    EgmMotorState,
    EgmRapidCtrlExecState,
    EgmRobot,
    EgmSensor,
    EgmSpeedRef,
    ForceLayout,
    MCIStateType,
    MessageType,
    MotorStateType,
    RapidCtrlExecStateType,
)
from mobitasc.io.egm.mapping import egm_to_joints, joints_to_egm

__all__ = ["RobotSample", "correction_message", "feedback_message", "robot_sample", "speed_reference"]


@dataclasses.dataclass
class RobotSample:
    """The feedback of one EgmRobot, as the controller uses it."""

    seqno: int
    time: float
    q: np.ndarray
    wrench: np.ndarray | None


def robot_sample(msg: EgmRobot) -> RobotSample | None:
    """The usable content of an EgmRobot, or None when it lacks what the controller needs."""
    header, fb = msg.header, msg.feedBack
    if header is None or header.seqno is None:
        return None
    if header.mtype is not None and header.mtype is not MessageType.MSGTYPE_DATA:
        return None
    if fb is None or fb.joints is None or fb.externalJoints is None:
        return None
    if len(fb.joints.joints) != 6 or len(fb.externalJoints.joints) < 1:
        return None
    if fb.time is not None:
        t = fb.time.seconds()
    elif header.tm is not None:
        t = header.tm * 1e-3  # protocol V1.0 has no feedback time
    else:
        return None
    if not all(math.isfinite(x) for x in fb.joints.joints + fb.externalJoints.joints[:1]):
        return None
    q = egm_to_joints(fb.joints.joints, fb.externalJoints.joints)
    wrench = None
    force = msg.measuredForce.force if msg.measuredForce is not None else []
    if len(force) == 6 and all(math.isfinite(f) for f in force):
        wrench = np.array(force, dtype=np.float64)
    return RobotSample(seqno=header.seqno, time=t, q=q, wrench=wrench)


def correction_message(seqno: int, qdot) -> EgmSensor:
    """The EgmSensor carrying joint speed references ``qdot`` (7, rad/s)."""
    joints, external = joints_to_egm(qdot)
    return EgmSensor(
        header=EgmHeader(seqno=seqno, tm=0, mtype=MessageType.MSGTYPE_CORRECTION),
        speedRef=EgmSpeedRef(joints=EgmJoints(joints), externalJoints=EgmJoints(external)),
    )


def feedback_message(seqno: int, feedback: Feedback, elapsed: float, layout: ForceLayout) -> EgmRobot:
    """The EgmRobot of one robot cycle: ``feedback`` at ``elapsed`` s since the session began."""
    joints, external = joints_to_egm(feedback.q)
    force = None
    if feedback.wrench is not None:
        fc_active = False if layout is ForceLayout.RW_6_07 else None
        force = EgmMeasuredForce(fcActive=fc_active, force=[float(f) for f in feedback.wrench])
    return EgmRobot(
        header=EgmHeader(seqno=seqno, tm=int(elapsed * 1e3) & 0xFFFFFFFF, mtype=MessageType.MSGTYPE_DATA),
        feedBack=EgmFeedBack(
            joints=EgmJoints(joints), externalJoints=EgmJoints(external), time=EgmClock.from_seconds(feedback.time)
        ),
        motorState=EgmMotorState(MotorStateType.MOTORS_ON),
        mciState=EgmMCIState(MCIStateType.MCI_RUNNING),
        rapidExecState=EgmRapidCtrlExecState(RapidCtrlExecStateType.RAPID_RUNNING),
        measuredForce=force,
    )


def speed_reference(msg: EgmSensor) -> np.ndarray | None:
    """The 7-axis joint speed reference in rad/s, or None when the message has none usable."""
    ref = msg.speedRef
    if ref is None or ref.joints is None or ref.externalJoints is None:
        return None
    if len(ref.joints.joints) != 6 or len(ref.externalJoints.joints) < 1:
        return None
    if not all(math.isfinite(x) for x in ref.joints.joints + ref.externalJoints.joints[:1]):
        return None
    return egm_to_joints(ref.joints.joints, ref.externalJoints.joints)
