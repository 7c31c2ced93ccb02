"""ABB EGM messages (package ``abb.egm``, proto2) with a small wire codec of our own.

The messages are plain dataclasses; ``encode()`` writes proto2 wire bytes and ``decode()`` reads
them (the wire rules and their limits: :mod:`mobitasc.io.egm.wire`). A hand-rolled codec avoids
generated protobuf code, whose import breaks when the protobuf runtime is older than the generator
(see the EGM note).

RobotWare before 6.07 numbered ``EgmMeasuredForce.force`` 1; 6.07 added ``fcActive`` as 1 and moved
``force`` to 2. The two layouts are wire-incompatible, so every ``encode``/``decode`` takes a
:class:`ForceLayout`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from typing import ClassVar

from mobitasc.io.egm.wire import (
    EgmDecodeError,
    EgmEncodeError,
    EgmMessage,
    Field,
    ForceLayout,
    Kind,
    optional,
    repeated,
    required,
)

__all__ = [
    "EgmCartesian",
    "EgmCartesianSpeed",
    "EgmClock",
    "EgmCollisionInfo",
    "EgmDecodeError",
    "EgmEncodeError",
    "EgmEuler",
    "EgmExternalJoints",
    "EgmFeedBack",
    "EgmHeader",
    "EgmJoints",
    "EgmMCIState",
    "EgmMeasuredForce",
    "EgmMessage",
    "EgmMotorState",
    "EgmPathCorr",
    "EgmPlanned",
    "EgmPose",
    "EgmQuaternion",
    "EgmRAPIDdata",
    "EgmRapidCtrlExecState",
    "EgmRobot",
    "EgmSensor",
    "EgmSensorPathCorr",
    "EgmSpeedRef",
    "EgmTestSignals",
    "ForceLayout",
    "MCIStateType",
    "MessageType",
    "MotorStateType",
    "RapidCtrlExecStateType",
]


class MessageType(enum.IntEnum):
    MSGTYPE_UNDEFINED = 0
    MSGTYPE_COMMAND = 1
    MSGTYPE_DATA = 2  # from the robot
    MSGTYPE_CORRECTION = 3  # from the sensor (our controller)
    MSGTYPE_PATH_CORRECTION = 4


class MotorStateType(enum.IntEnum):
    MOTORS_UNDEFINED = 0
    MOTORS_ON = 1
    MOTORS_OFF = 2


class MCIStateType(enum.IntEnum):
    MCI_UNDEFINED = 0
    MCI_ERROR = 1
    MCI_STOPPED = 2
    MCI_RUNNING = 3


class RapidCtrlExecStateType(enum.IntEnum):
    RAPID_UNDEFINED = 0
    RAPID_STOPPED = 1
    RAPID_RUNNING = 2


# ---------------------------------------------------------------------------------------------
# The messages (field table of the EGM note)

_D, _U32K, _U64K, _B, _E, _M = Kind.DOUBLE, Kind.UINT32, Kind.UINT64, Kind.BOOL, Kind.ENUM, Kind.MESSAGE
_list = dict(default_factory=list)


@dataclasses.dataclass
class EgmHeader(EgmMessage):
    seqno: int | None = None
    tm: int | None = None  # ms, the sender's clock
    mtype: MessageType | None = None
    _FIELDS: ClassVar = (optional(1, "seqno", _U32K), optional(2, "tm", _U32K), optional(3, "mtype", _E, MessageType))


@dataclasses.dataclass
class EgmCartesian(EgmMessage):
    x: float  # mm
    y: float
    z: float
    _FIELDS: ClassVar = (required(1, "x", _D), required(2, "y", _D), required(3, "z", _D))


@dataclasses.dataclass
class EgmQuaternion(EgmMessage):
    u0: float  # w
    u1: float
    u2: float
    u3: float
    _FIELDS: ClassVar = (required(1, "u0", _D), required(2, "u1", _D), required(3, "u2", _D), required(4, "u3", _D))


@dataclasses.dataclass
class EgmEuler(EgmMessage):
    x: float  # deg
    y: float
    z: float
    _FIELDS: ClassVar = (required(1, "x", _D), required(2, "y", _D), required(3, "z", _D))


@dataclasses.dataclass
class EgmClock(EgmMessage):
    sec: int
    usec: int
    _FIELDS: ClassVar = (required(1, "sec", _U64K), required(2, "usec", _U64K))

    @classmethod
    def from_seconds(cls, t: float) -> EgmClock:
        if not (math.isfinite(t) and t >= 0.0):
            raise EgmEncodeError(f"EgmClock time {t!r} must be finite and >= 0 s")
        usec_total = round(t * 1e6)
        return cls(sec=usec_total // 1_000_000, usec=usec_total % 1_000_000)

    def seconds(self) -> float:
        return self.sec + self.usec * 1e-6


@dataclasses.dataclass
class EgmPose(EgmMessage):
    pos: EgmCartesian | None = None
    orient: EgmQuaternion | None = None
    euler: EgmEuler | None = None  # wins over orient when both are sent
    _FIELDS: ClassVar = (
        optional(1, "pos", _M, EgmCartesian),
        optional(2, "orient", _M, EgmQuaternion),
        optional(3, "euler", _M, EgmEuler),
    )


@dataclasses.dataclass
class EgmCartesianSpeed(EgmMessage):
    value: list[float] = dataclasses.field(**_list)  # 6 values: mm/s, deg/s
    _FIELDS: ClassVar = (repeated(1, "value"),)


@dataclasses.dataclass
class EgmJoints(EgmMessage):
    joints: list[float] = dataclasses.field(**_list)  # deg (linear axes mm)
    _FIELDS: ClassVar = (repeated(1, "joints"),)


@dataclasses.dataclass
class EgmExternalJoints(EgmMessage):
    joints: list[float] = dataclasses.field(**_list)
    _FIELDS: ClassVar = (repeated(1, "joints"),)


@dataclasses.dataclass
class EgmPlanned(EgmMessage):
    joints: EgmJoints | None = None
    cartesian: EgmPose | None = None
    externalJoints: EgmJoints | None = None
    time: EgmClock | None = None
    _FIELDS: ClassVar = (
        optional(1, "joints", _M, EgmJoints),
        optional(2, "cartesian", _M, EgmPose),
        optional(3, "externalJoints", _M, EgmJoints),
        optional(4, "time", _M, EgmClock),
    )


@dataclasses.dataclass
class EgmSpeedRef(EgmMessage):
    joints: EgmJoints | None = None  # deg/s
    cartesians: EgmCartesianSpeed | None = None
    externalJoints: EgmJoints | None = None
    _FIELDS: ClassVar = (
        optional(1, "joints", _M, EgmJoints),
        optional(2, "cartesians", _M, EgmCartesianSpeed),
        optional(3, "externalJoints", _M, EgmJoints),
    )


@dataclasses.dataclass
class EgmPathCorr(EgmMessage):
    pos: EgmCartesian
    age: int  # ms
    _FIELDS: ClassVar = (required(1, "pos", _M, EgmCartesian), required(2, "age", _U32K))


@dataclasses.dataclass
class EgmFeedBack(EgmMessage):
    joints: EgmJoints | None = None
    cartesian: EgmPose | None = None
    externalJoints: EgmJoints | None = None
    time: EgmClock | None = None
    _FIELDS: ClassVar = EgmPlanned._FIELDS


@dataclasses.dataclass
class EgmMotorState(EgmMessage):
    state: MotorStateType
    _FIELDS: ClassVar = (required(1, "state", _E, MotorStateType),)


@dataclasses.dataclass
class EgmMCIState(EgmMessage):
    state: MCIStateType
    _FIELDS: ClassVar = (required(1, "state", _E, MCIStateType),)


@dataclasses.dataclass
class EgmRapidCtrlExecState(EgmMessage):
    state: RapidCtrlExecStateType
    _FIELDS: ClassVar = (required(1, "state", _E, RapidCtrlExecStateType),)


@dataclasses.dataclass
class EgmTestSignals(EgmMessage):
    signals: list[float] = dataclasses.field(**_list)
    _FIELDS: ClassVar = (repeated(1, "signals"),)


@dataclasses.dataclass
class EgmMeasuredForce(EgmMessage):
    fcActive: bool | None = None  # only in the 6.07+ layout
    force: list[float] = dataclasses.field(**_list)
    _FIELDS: ClassVar = (optional(1, "fcActive", _B), repeated(2, "force"))
    _FIELDS_PRE_6_07: ClassVar = (repeated(1, "force"),)

    @classmethod
    def _fields_for(cls, layout: ForceLayout) -> tuple[Field, ...]:
        return cls._FIELDS if layout is ForceLayout.RW_6_07 else cls._FIELDS_PRE_6_07

    def _encode_into(self, out: bytearray, layout: ForceLayout) -> None:
        if layout is ForceLayout.RW_PRE_6_07 and self.fcActive is not None:
            raise EgmEncodeError("EgmMeasuredForce.fcActive does not exist before RobotWare 6.07; leave it None")
        super()._encode_into(out, layout)


@dataclasses.dataclass
class EgmCollisionInfo(EgmMessage):
    collsionTriggered: bool | None = None  # (sic), as in ABB's proto
    collDetQuota: list[float] = dataclasses.field(**_list)
    _FIELDS: ClassVar = (optional(1, "collsionTriggered", _B), repeated(2, "collDetQuota"))


@dataclasses.dataclass
class EgmRAPIDdata(EgmMessage):
    digVal: bool | None = None
    dnum: list[float] = dataclasses.field(**_list)
    _FIELDS: ClassVar = (optional(1, "digVal", _B), repeated(2, "dnum"))


@dataclasses.dataclass
class EgmRobot(EgmMessage):
    """What the robot controller sends every cycle."""

    header: EgmHeader | None = None
    feedBack: EgmFeedBack | None = None
    planned: EgmPlanned | None = None
    motorState: EgmMotorState | None = None
    mciState: EgmMCIState | None = None
    mciConvergenceMet: bool | None = None
    testSignals: EgmTestSignals | None = None
    rapidExecState: EgmRapidCtrlExecState | None = None
    measuredForce: EgmMeasuredForce | None = None
    utilizationRate: float | None = None
    moveIndex: int | None = None
    CollisionInfo: EgmCollisionInfo | None = None
    RAPIDfromRobot: EgmRAPIDdata | None = None
    _FIELDS: ClassVar = (
        optional(1, "header", _M, EgmHeader),
        optional(2, "feedBack", _M, EgmFeedBack),
        optional(3, "planned", _M, EgmPlanned),
        optional(4, "motorState", _M, EgmMotorState),
        optional(5, "mciState", _M, EgmMCIState),
        optional(6, "mciConvergenceMet", _B),
        optional(7, "testSignals", _M, EgmTestSignals),
        optional(8, "rapidExecState", _M, EgmRapidCtrlExecState),
        optional(9, "measuredForce", _M, EgmMeasuredForce),
        optional(10, "utilizationRate", _D),
        optional(11, "moveIndex", _U32K),
        optional(12, "CollisionInfo", _M, EgmCollisionInfo),
        optional(13, "RAPIDfromRobot", _M, EgmRAPIDdata),
    )


@dataclasses.dataclass
class EgmSensor(EgmMessage):
    """What the sensor (our controller) answers."""

    header: EgmHeader | None = None
    planned: EgmPlanned | None = None
    speedRef: EgmSpeedRef | None = None
    RAPIDtoRobot: EgmRAPIDdata | None = None
    _FIELDS: ClassVar = (
        optional(1, "header", _M, EgmHeader),
        optional(2, "planned", _M, EgmPlanned),
        optional(3, "speedRef", _M, EgmSpeedRef),
        optional(4, "RAPIDtoRobot", _M, EgmRAPIDdata),
    )


@dataclasses.dataclass
class EgmSensorPathCorr(EgmMessage):
    header: EgmHeader | None = None
    pathCorr: EgmPathCorr | None = None
    _FIELDS: ClassVar = (optional(1, "header", _M, EgmHeader), optional(2, "pathCorr", _M, EgmPathCorr))
