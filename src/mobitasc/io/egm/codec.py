"""ABB EGM messages (package ``abb.egm``, proto2) with a small wire codec of our own.

The messages are plain dataclasses; ``encode()`` writes proto2 wire bytes and ``decode()`` reads
them. A hand-rolled codec avoids generated protobuf code, whose import breaks when the protobuf
runtime is older than the generator (see the EGM note). The wire rules are those of proto2:

- fields are written in field-number order; repeated doubles are written unpacked (one tag per
  element), as a proto2 encoder does; the decoder also accepts the packed form, as protobuf does;
- a singular submessage that appears more than once is merged (protobuf's "parse the
  concatenation" rule); a singular scalar that appears more than once keeps the last value;
- unknown fields (and known fields with the wrong wire type, and enum values outside the enum)
  are skipped, as proto2 parsers do;
- uint32 values wider than 32 bits are truncated, as protobuf does.

Malformed input (truncated, over-long varints, bad wire types, a missing required field) raises
:class:`EgmDecodeError` and nothing else; decoding is a single forward pass over the bytes, so it
ends in time linear in the input (the message tree has a fixed depth of at most five).

RobotWare before 6.07 numbered ``EgmMeasuredForce.force`` 1; 6.07 added ``fcActive`` as 1 and moved
``force`` to 2. The two layouts are wire-incompatible, so every ``encode``/``decode`` takes a
:class:`ForceLayout`.
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import math
import operator
import struct
from typing import Any, ClassVar

from mobitasc.errors import MobitascError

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


class EgmDecodeError(MobitascError, ValueError):
    """The bytes are not a valid encoding of the requested EGM message."""


class EgmEncodeError(MobitascError, ValueError):
    """A message field holds a value the wire format cannot carry."""


class ForceLayout(enum.Enum):
    """Field numbering of ``EgmMeasuredForce``, which changed with RobotWare 6.07."""

    RW_6_07 = "6.07+"  # fcActive = 1, force = 2 (RobotWare 6.07 and later, RobotWare 7)
    RW_PRE_6_07 = "<6.07"  # force = 1 (protocol V1.1)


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


# Wire types of the protobuf encoding.
_VARINT, _FIXED64, _LEN, _SGROUP, _EGROUP, _FIXED32 = 0, 1, 2, 3, 4, 5

_U32 = 0xFFFFFFFF
_U64 = 0xFFFFFFFFFFFFFFFF
_DOUBLE = struct.Struct("<d")


class _Kind(enum.Enum):
    # value: (name, wire type); the name keeps the varint kinds distinct members
    DOUBLE = ("double", _FIXED64)
    UINT32 = ("uint32", _VARINT)
    UINT64 = ("uint64", _VARINT)
    BOOL = ("bool", _VARINT)
    ENUM = ("enum", _VARINT)
    MESSAGE = ("message", _LEN)

    @property
    def wire_type(self) -> int:
        return self.value[1]


class _Label(enum.Enum):
    OPTIONAL = "optional"
    REQUIRED = "required"
    REPEATED = "repeated"


@dataclasses.dataclass(frozen=True)
class _Field:
    number: int
    name: str
    kind: _Kind
    label: _Label
    type: Any = None  # the enum or message class for ENUM and MESSAGE fields


def _opt(number, name, kind, type_=None):
    return _Field(number, name, kind, _Label.OPTIONAL, type_)


def _req(number, name, kind, type_=None):
    return _Field(number, name, kind, _Label.REQUIRED, type_)


def _rep(number, name):
    # Every repeated field of EGM is a repeated double.
    return _Field(number, name, _Kind.DOUBLE, _Label.REPEATED)


# ---------------------------------------------------------------------------------------------
# Wire primitives


def _write_varint(out: bytearray, value: int) -> None:
    while value > 0x7F:
        out.append((value & 0x7F) | 0x80)
        value >>= 7
    out.append(value)


def _read_varint(buf, pos: int, end: int) -> tuple[int, int]:
    result = 0
    shift = 0
    # A varint is at most ten bytes (64 bits); more is malformed, which also bounds the loop.
    for _ in range(10):
        if pos >= end:
            raise EgmDecodeError(f"truncated varint at byte {pos}")
        byte = buf[pos]
        pos += 1
        result |= (byte & 0x7F) << shift
        if byte < 0x80:
            return result & _U64, pos
        shift += 7
    raise EgmDecodeError(f"varint longer than 10 bytes ending at byte {pos}")


def _skip_field(buf, pos: int, end: int, wire_type: int, number: int) -> int:
    """Skip the value of an unknown field; returns the position after it."""
    if wire_type == _VARINT:
        return _read_varint(buf, pos, end)[1]
    if wire_type == _FIXED64:
        size = 8
    elif wire_type == _FIXED32:
        size = 4
    elif wire_type == _LEN:
        size, pos = _read_varint(buf, pos, end)
    elif wire_type == _SGROUP:
        return _skip_group(buf, pos, end, number)
    else:
        raise EgmDecodeError(f"invalid wire type {wire_type} for field {number} at byte {pos}")
    if pos + size > end:
        raise EgmDecodeError(f"field {number} of {size} bytes runs past the end ({end - pos} left)")
    return pos + size


def _skip_group(buf, pos: int, end: int, number: int) -> int:
    """Skip a (deprecated, never used by EGM) proto2 group up to its matching end tag."""
    open_groups = [number]
    while open_groups:
        key, pos = _read_varint(buf, pos, end)
        inner, wire_type = key >> 3, key & 7
        if wire_type == _EGROUP:
            if inner != open_groups[-1]:
                raise EgmDecodeError(f"group {open_groups[-1]} closed by end tag of field {inner}")
            open_groups.pop()
        elif wire_type == _SGROUP:
            open_groups.append(inner)
        else:
            pos = _skip_field(buf, pos, end, wire_type, inner)
    return pos


# ---------------------------------------------------------------------------------------------
# Generic message machinery


class EgmMessage:
    """Base of the EGM dataclasses: encode/decode driven by each class's field table."""

    _FIELDS: ClassVar[tuple[_Field, ...]] = ()

    @classmethod
    def _fields_for(cls, layout: ForceLayout) -> tuple[_Field, ...]:
        return cls._FIELDS

    @classmethod
    def wire_fields(cls, layout: ForceLayout = ForceLayout.RW_6_07) -> tuple[_Field, ...]:
        """The field table (number, name, kind, label, type) of this message in a layout."""
        return cls._fields_for(layout)

    # -- encoding ----------------------------------------------------------------------------

    def encode(self, layout: ForceLayout = ForceLayout.RW_6_07) -> bytes:
        """The proto2 wire bytes of this message."""
        out = bytearray()
        self._encode_into(out, layout)
        return bytes(out)

    def _encode_into(self, out: bytearray, layout: ForceLayout) -> None:
        cls = type(self)
        for f in cls._fields_for(layout):
            value = getattr(self, f.name)
            where = f"{cls.__name__}.{f.name}"
            if f.label is _Label.REPEATED:
                if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
                    raise EgmEncodeError(f"{where} must be a sequence of floats, got {type(value).__name__}")
                for item in value:
                    _write_varint(out, (f.number << 3) | _FIXED64)
                    out += _DOUBLE.pack(_as_double(item, where))
                continue
            if value is None:
                if f.label is _Label.REQUIRED:
                    raise EgmEncodeError(f"{where} is required")
                continue
            _write_varint(out, (f.number << 3) | f.kind.wire_type)
            if f.kind is _Kind.DOUBLE:
                out += _DOUBLE.pack(_as_double(value, where))
            elif f.kind is _Kind.UINT32:
                _write_varint(out, _as_uint(value, _U32, where))
            elif f.kind is _Kind.UINT64:
                _write_varint(out, _as_uint(value, _U64, where))
            elif f.kind is _Kind.BOOL:
                if not isinstance(value, bool):
                    raise EgmEncodeError(f"{where} must be a bool, got {value!r}")
                out.append(int(value))
            elif f.kind is _Kind.ENUM:
                try:
                    member = f.type(value)
                except ValueError:
                    allowed = ", ".join(f"{m.name}={m.value}" for m in f.type)
                    raise EgmEncodeError(f"{where} = {value!r} is not one of {allowed}") from None
                _write_varint(out, int(member))
            else:
                if not isinstance(value, f.type):
                    raise EgmEncodeError(f"{where} must be a {f.type.__name__}, got {type(value).__name__}")
                sub = bytearray()
                value._encode_into(sub, layout)
                _write_varint(out, len(sub))
                out += sub

    # -- decoding ----------------------------------------------------------------------------

    @classmethod
    def decode(cls, data, layout: ForceLayout = ForceLayout.RW_6_07):
        """Parse proto2 wire bytes; raises :class:`EgmDecodeError` for anything malformed."""
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise TypeError(f"{cls.__name__}.decode needs bytes, got {type(data).__name__}")
        buf = bytes(data)
        return cls._decode_range(buf, 0, len(buf), layout)

    @classmethod
    def _decode_range(cls, buf: bytes, pos: int, end: int, layout: ForceLayout):
        fmap = _field_map(cls, layout)
        values: dict[str, Any] = {}
        repeated: dict[str, list[float]] = {f.name: [] for f in fmap.values() if f.label is _Label.REPEATED}
        sub_ranges: dict[_Field, list[tuple[int, int]]] = {}
        while pos < end:
            key, pos = _read_varint(buf, pos, end)
            if key > _U32:
                raise EgmDecodeError(f"tag {key} wider than 32 bits in {cls.__name__}")
            number, wire_type = key >> 3, key & 7
            if number == 0:
                raise EgmDecodeError(f"field number 0 in {cls.__name__} at byte {pos}")
            f = fmap.get(number)
            if f is not None and f.label is _Label.REPEATED and wire_type == _LEN:
                # Packed form of a repeated double: accepted as protobuf accepts it.
                size, pos = _read_varint(buf, pos, end)
                if pos + size > end or size % 8:
                    raise EgmDecodeError(f"{cls.__name__}.{f.name}: packed run of {size} bytes is malformed")
                repeated[f.name].extend(x for (x,) in _DOUBLE.iter_unpack(buf[pos : pos + size]))
                pos += size
                continue
            if f is None or wire_type != f.kind.wire_type:
                if wire_type == _EGROUP:
                    raise EgmDecodeError(f"unmatched end-group tag for field {number} in {cls.__name__}")
                pos = _skip_field(buf, pos, end, wire_type, number)
                continue
            if f.kind is _Kind.DOUBLE:
                if pos + 8 > end:
                    raise EgmDecodeError(f"{cls.__name__}.{f.name}: truncated double")
                (x,) = _DOUBLE.unpack_from(buf, pos)
                pos += 8
                if f.label is _Label.REPEATED:
                    repeated[f.name].append(x)
                else:
                    values[f.name] = x
            elif f.kind is _Kind.MESSAGE:
                size, pos = _read_varint(buf, pos, end)
                if pos + size > end:
                    raise EgmDecodeError(
                        f"{cls.__name__}.{f.name}: submessage of {size} bytes runs past the end ({end - pos} left)"
                    )
                sub_ranges.setdefault(f, []).append((pos, pos + size))
                pos += size
            else:
                raw, pos = _read_varint(buf, pos, end)
                if f.kind is _Kind.UINT32:
                    values[f.name] = raw & _U32
                elif f.kind is _Kind.UINT64:
                    values[f.name] = raw
                elif f.kind is _Kind.BOOL:
                    values[f.name] = raw != 0
                else:
                    try:
                        values[f.name] = f.type(raw)
                    except ValueError:
                        # proto2 enums are closed: an unknown value is an unknown field.
                        pass
        for f, ranges in sub_ranges.items():
            if len(ranges) == 1:
                values[f.name] = f.type._decode_range(buf, ranges[0][0], ranges[0][1], layout)
            else:
                joined = b"".join(buf[a:b] for a, b in ranges)
                values[f.name] = f.type._decode_range(joined, 0, len(joined), layout)
        for f in fmap.values():
            if f.label is _Label.REQUIRED and f.name not in values:
                raise EgmDecodeError(f"{cls.__name__}.{f.name}: required field missing")
        values.update(repeated)
        return cls(**values)


@functools.cache
def _field_map(cls: type[EgmMessage], layout: ForceLayout) -> dict[int, _Field]:
    return {f.number: f for f in cls._fields_for(layout)}


def _as_double(value, where: str) -> float:
    if isinstance(value, bool):
        raise EgmEncodeError(f"{where} must be a float, got a bool")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise EgmEncodeError(f"{where} must be a float, got {value!r}") from None


def _as_uint(value, limit: int, where: str) -> int:
    if isinstance(value, bool):
        raise EgmEncodeError(f"{where} must be an integer, got a bool")
    try:
        n = operator.index(value)
    except TypeError:
        raise EgmEncodeError(f"{where} must be an integer, got {value!r}") from None
    if not 0 <= n <= limit:
        raise EgmEncodeError(f"{where} = {n} outside [0, {limit}]")
    return n


# ---------------------------------------------------------------------------------------------
# The messages (field table of the EGM note)

_D, _U32K, _U64K, _B, _E, _M = _Kind.DOUBLE, _Kind.UINT32, _Kind.UINT64, _Kind.BOOL, _Kind.ENUM, _Kind.MESSAGE
_list = dict(default_factory=list)


@dataclasses.dataclass
class EgmHeader(EgmMessage):
    seqno: int | None = None
    tm: int | None = None  # ms, the sender's clock
    mtype: MessageType | None = None
    _FIELDS: ClassVar = (_opt(1, "seqno", _U32K), _opt(2, "tm", _U32K), _opt(3, "mtype", _E, MessageType))


@dataclasses.dataclass
class EgmCartesian(EgmMessage):
    x: float  # mm
    y: float
    z: float
    _FIELDS: ClassVar = (_req(1, "x", _D), _req(2, "y", _D), _req(3, "z", _D))


@dataclasses.dataclass
class EgmQuaternion(EgmMessage):
    u0: float  # w
    u1: float
    u2: float
    u3: float
    _FIELDS: ClassVar = (_req(1, "u0", _D), _req(2, "u1", _D), _req(3, "u2", _D), _req(4, "u3", _D))


@dataclasses.dataclass
class EgmEuler(EgmMessage):
    x: float  # deg
    y: float
    z: float
    _FIELDS: ClassVar = (_req(1, "x", _D), _req(2, "y", _D), _req(3, "z", _D))


@dataclasses.dataclass
class EgmClock(EgmMessage):
    sec: int
    usec: int
    _FIELDS: ClassVar = (_req(1, "sec", _U64K), _req(2, "usec", _U64K))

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
        _opt(1, "pos", _M, EgmCartesian),
        _opt(2, "orient", _M, EgmQuaternion),
        _opt(3, "euler", _M, EgmEuler),
    )


@dataclasses.dataclass
class EgmCartesianSpeed(EgmMessage):
    value: list[float] = dataclasses.field(**_list)  # 6 values: mm/s, deg/s
    _FIELDS: ClassVar = (_rep(1, "value"),)


@dataclasses.dataclass
class EgmJoints(EgmMessage):
    joints: list[float] = dataclasses.field(**_list)  # deg (linear axes mm)
    _FIELDS: ClassVar = (_rep(1, "joints"),)


@dataclasses.dataclass
class EgmExternalJoints(EgmMessage):
    joints: list[float] = dataclasses.field(**_list)
    _FIELDS: ClassVar = (_rep(1, "joints"),)


@dataclasses.dataclass
class EgmPlanned(EgmMessage):
    joints: EgmJoints | None = None
    cartesian: EgmPose | None = None
    externalJoints: EgmJoints | None = None
    time: EgmClock | None = None
    _FIELDS: ClassVar = (
        _opt(1, "joints", _M, EgmJoints),
        _opt(2, "cartesian", _M, EgmPose),
        _opt(3, "externalJoints", _M, EgmJoints),
        _opt(4, "time", _M, EgmClock),
    )


@dataclasses.dataclass
class EgmSpeedRef(EgmMessage):
    joints: EgmJoints | None = None  # deg/s
    cartesians: EgmCartesianSpeed | None = None
    externalJoints: EgmJoints | None = None
    _FIELDS: ClassVar = (
        _opt(1, "joints", _M, EgmJoints),
        _opt(2, "cartesians", _M, EgmCartesianSpeed),
        _opt(3, "externalJoints", _M, EgmJoints),
    )


@dataclasses.dataclass
class EgmPathCorr(EgmMessage):
    pos: EgmCartesian
    age: int  # ms
    _FIELDS: ClassVar = (_req(1, "pos", _M, EgmCartesian), _req(2, "age", _U32K))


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
    _FIELDS: ClassVar = (_req(1, "state", _E, MotorStateType),)


@dataclasses.dataclass
class EgmMCIState(EgmMessage):
    state: MCIStateType
    _FIELDS: ClassVar = (_req(1, "state", _E, MCIStateType),)


@dataclasses.dataclass
class EgmRapidCtrlExecState(EgmMessage):
    state: RapidCtrlExecStateType
    _FIELDS: ClassVar = (_req(1, "state", _E, RapidCtrlExecStateType),)


@dataclasses.dataclass
class EgmTestSignals(EgmMessage):
    signals: list[float] = dataclasses.field(**_list)
    _FIELDS: ClassVar = (_rep(1, "signals"),)


@dataclasses.dataclass
class EgmMeasuredForce(EgmMessage):
    fcActive: bool | None = None  # only in the 6.07+ layout
    force: list[float] = dataclasses.field(**_list)
    _FIELDS: ClassVar = (_opt(1, "fcActive", _B), _rep(2, "force"))
    _FIELDS_PRE_6_07: ClassVar = (_rep(1, "force"),)

    @classmethod
    def _fields_for(cls, layout: ForceLayout) -> tuple[_Field, ...]:
        return cls._FIELDS if layout is ForceLayout.RW_6_07 else cls._FIELDS_PRE_6_07

    def _encode_into(self, out: bytearray, layout: ForceLayout) -> None:
        if layout is ForceLayout.RW_PRE_6_07 and self.fcActive is not None:
            raise EgmEncodeError("EgmMeasuredForce.fcActive does not exist before RobotWare 6.07; leave it None")
        super()._encode_into(out, layout)


@dataclasses.dataclass
class EgmCollisionInfo(EgmMessage):
    collsionTriggered: bool | None = None  # (sic), as in ABB's proto
    collDetQuota: list[float] = dataclasses.field(**_list)
    _FIELDS: ClassVar = (_opt(1, "collsionTriggered", _B), _rep(2, "collDetQuota"))


@dataclasses.dataclass
class EgmRAPIDdata(EgmMessage):
    digVal: bool | None = None
    dnum: list[float] = dataclasses.field(**_list)
    _FIELDS: ClassVar = (_opt(1, "digVal", _B), _rep(2, "dnum"))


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
        _opt(1, "header", _M, EgmHeader),
        _opt(2, "feedBack", _M, EgmFeedBack),
        _opt(3, "planned", _M, EgmPlanned),
        _opt(4, "motorState", _M, EgmMotorState),
        _opt(5, "mciState", _M, EgmMCIState),
        _opt(6, "mciConvergenceMet", _B),
        _opt(7, "testSignals", _M, EgmTestSignals),
        _opt(8, "rapidExecState", _M, EgmRapidCtrlExecState),
        _opt(9, "measuredForce", _M, EgmMeasuredForce),
        _opt(10, "utilizationRate", _D),
        _opt(11, "moveIndex", _U32K),
        _opt(12, "CollisionInfo", _M, EgmCollisionInfo),
        _opt(13, "RAPIDfromRobot", _M, EgmRAPIDdata),
    )


@dataclasses.dataclass
class EgmSensor(EgmMessage):
    """What the sensor (our controller) answers."""

    header: EgmHeader | None = None
    planned: EgmPlanned | None = None
    speedRef: EgmSpeedRef | None = None
    RAPIDtoRobot: EgmRAPIDdata | None = None
    _FIELDS: ClassVar = (
        _opt(1, "header", _M, EgmHeader),
        _opt(2, "planned", _M, EgmPlanned),
        _opt(3, "speedRef", _M, EgmSpeedRef),
        _opt(4, "RAPIDtoRobot", _M, EgmRAPIDdata),
    )


@dataclasses.dataclass
class EgmSensorPathCorr(EgmMessage):
    header: EgmHeader | None = None
    pathCorr: EgmPathCorr | None = None
    _FIELDS: ClassVar = (_opt(1, "header", _M, EgmHeader), _opt(2, "pathCorr", _M, EgmPathCorr))
