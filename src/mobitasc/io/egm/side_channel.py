"""The side channel: what EGM does not carry, as a second UDP stream next to it.

EGM carries only the arm joints. The base sensors (IMU, wheel encoders, roof camera), the F/T
wrench and the vacuum gripper reach a real controller over other channels (ROS topics on the
base). For the two-process simulation they travel on this small stream instead, so that the
controller side of the EGM link returns the same :class:`~mobitasc.interface.Feedback` as the
in-process simulation. Nothing here knows about MuJoCo: it carries the generic records of
:mod:`mobitasc.interface`.

Wire format (little-endian, every datagram self-contained)::

    header   magic b"MT" | version u8 (=1) | kind u8
    FEEDBACK (kind 1, robot -> controller)
             seqno u32       the header.seqno of the EgmRobot of the same cycle
             flags u8        bit0 gripper holding, bit1 wrench follows, bit2 last record of the cycle
             count u8        measurements in this record (a cycle with more is split into records)
             [wrench 6 x f64]
             count x ( sensor u8 (index in SENSORS) | t_capture f64 | t_arrival f64 | values f64 x width )
    COMMAND  (kind 2, controller -> robot)
             seqno u32       the header.seqno of the EgmSensor sent with it
             flags u8        bit0 base twist follows, bit1 gripper command given, bit2 gripper on
             [base twist 3 x f64]

The value width of each sensor is fixed (imu, wheel, camera: 3; ft: 6), so each kind has a
largest size (:data:`MAX_FEEDBACK_SIZE`, :data:`MAX_COMMAND_SIZE`), checked before decoding.
Decoding checks the magic, version, kind, flags, sensor indices, exact length and that the time
stamps and the base twist are finite; anything else raises :class:`SideChannelError`. Readings
(measurement values, the wrench) may be NaN or infinite: a broken sensor's reading is carried as
it is, as the in-process simulation hands it over, and the controller's checks judge it.
"""

from __future__ import annotations

import dataclasses
import math
import struct

import numpy as np

from mobitasc.errors import MobitascError
from mobitasc.interface import SENSORS, Command, Measurement
from mobitasc.io.egm.screening import Peer, RejectLog

__all__ = [
    "MAX_COMMAND_SIZE",
    "MAX_FEEDBACK_SIZE",
    "MAX_MEASUREMENTS_PER_RECORD",
    "SENSOR_WIDTH",
    "SideChannelError",
    "SideCommand",
    "SideFeedback",
    "decode",
    "feedback_records",
]

MAGIC = b"MT"
VERSION = 1
_KIND_FEEDBACK = 1
_KIND_COMMAND = 2

# Value count of each sensor, as documented in mobitasc.interface.
SENSOR_WIDTH = {"imu": 3, "wheel": 3, "camera": 3, "ft": 6}
if set(SENSOR_WIDTH) != set(SENSORS):
    raise ImportError(f"side channel widths {sorted(SENSOR_WIDTH)} do not cover interface.SENSORS {SENSORS}")

MAX_MEASUREMENTS_PER_RECORD = 255  # the count is one byte; a record stays under 17 kB

_HEADER = struct.Struct("<2sBB")
_FEEDBACK = struct.Struct("<IBB")
_COMMAND = struct.Struct("<IB")
_MEAS_HEAD = struct.Struct("<Bdd")
_F_HOLDING, _F_WRENCH, _F_LAST = 1, 2, 4
_F_TWIST, _F_GRIPPER_GIVEN, _F_GRIPPER_ON = 1, 2, 4

MAX_FEEDBACK_SIZE = (
    _HEADER.size
    + _FEEDBACK.size
    + 8 * 6
    + MAX_MEASUREMENTS_PER_RECORD * (_MEAS_HEAD.size + 8 * max(SENSOR_WIDTH.values()))
)
MAX_COMMAND_SIZE = _HEADER.size + _COMMAND.size + 8 * 3


class SideChannelError(MobitascError, ValueError):
    """A side-channel datagram is malformed."""


@dataclasses.dataclass(frozen=True)
class SideFeedback:
    """Robot-side readings of one EGM cycle (or part of them, when split)."""

    seqno: int
    measurements: tuple[Measurement, ...] = ()
    wrench: np.ndarray | None = None
    gripper_holding: bool = False
    last: bool = True  # the final record of its cycle

    def encode(self) -> bytes:
        if not 0 <= self.seqno <= 0xFFFFFFFF:
            raise ValueError(f"SideFeedback.seqno = {self.seqno} outside [0, 4294967295]")
        if len(self.measurements) > MAX_MEASUREMENTS_PER_RECORD:
            raise ValueError(
                f"SideFeedback holds {len(self.measurements)} measurements; at most "
                f"{MAX_MEASUREMENTS_PER_RECORD} per record (use feedback_records to split)"
            )
        flags = (_F_HOLDING if self.gripper_holding else 0) | (_F_LAST if self.last else 0)
        parts = []
        if self.wrench is not None:
            flags |= _F_WRENCH
            parts.append(_floats(self.wrench, 6, "SideFeedback.wrench", finite=False))
        for m in self.measurements:
            if m.sensor not in SENSOR_WIDTH:
                raise ValueError(f"Measurement.sensor {m.sensor!r} is not one of {SENSORS}")
            head = _MEAS_HEAD.pack(
                SENSORS.index(m.sensor), _finite(m.t_capture, "t_capture"), _finite(m.t_arrival, "t_arrival")
            )
            values = _floats(m.values, SENSOR_WIDTH[m.sensor], f"Measurement({m.sensor}).values", finite=False)
            parts.append(head + values)
        return (
            _HEADER.pack(MAGIC, VERSION, _KIND_FEEDBACK)
            + _FEEDBACK.pack(self.seqno, flags, len(self.measurements))
            + b"".join(parts)
        )


@dataclasses.dataclass(frozen=True)
class SideCommand:
    """The parts of a :class:`~mobitasc.interface.Command` that EGM does not carry."""

    seqno: int
    base_twist: np.ndarray | None = None  # (vx, vy, wz) m/s, rad/s
    gripper_on: bool | None = None

    @classmethod
    def from_command(cls, seqno: int, command: Command) -> SideCommand:
        return cls(seqno=seqno, base_twist=command.base_twist, gripper_on=command.gripper_on)

    def encode(self) -> bytes:
        if not 0 <= self.seqno <= 0xFFFFFFFF:
            raise ValueError(f"SideCommand.seqno = {self.seqno} outside [0, 4294967295]")
        flags = 0
        tail = b""
        if self.base_twist is not None:
            flags |= _F_TWIST
            tail = _floats(self.base_twist, 3, "SideCommand.base_twist")
        if self.gripper_on is not None:
            flags |= _F_GRIPPER_GIVEN | (_F_GRIPPER_ON if self.gripper_on else 0)
        return _HEADER.pack(MAGIC, VERSION, _KIND_COMMAND) + _COMMAND.pack(self.seqno, flags) + tail


def feedback_records(seqno: int, measurements, wrench, gripper_holding: bool) -> list[SideFeedback]:
    """The records of one cycle: its measurements split into groups that fit one record each."""
    measurements = tuple(measurements)
    groups = [
        measurements[i : i + MAX_MEASUREMENTS_PER_RECORD]
        for i in range(0, len(measurements), MAX_MEASUREMENTS_PER_RECORD)
    ]
    groups = groups or [()]
    return [
        SideFeedback(
            seqno=seqno, measurements=g, wrench=wrench, gripper_holding=gripper_holding, last=i == len(groups) - 1
        )
        for i, g in enumerate(groups)
    ]


def decode(data) -> SideFeedback | SideCommand:
    """Parse one side-channel datagram; raises :class:`SideChannelError` if it is malformed."""
    data = bytes(data)
    if len(data) < _HEADER.size:
        raise SideChannelError(f"datagram of {len(data)} bytes is shorter than the {_HEADER.size}-byte header")
    magic, version, kind = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise SideChannelError(f"bad magic {magic!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise SideChannelError(f"version {version} not supported (this side speaks {VERSION})")
    if kind == _KIND_FEEDBACK:
        return _decode_feedback(data)
    if kind == _KIND_COMMAND:
        return _decode_command(data)
    raise SideChannelError(f"unknown record kind {kind} (1 feedback, 2 command)")


def max_size(expected: type) -> int:
    """The largest datagram a record of kind ``expected`` (SideFeedback or SideCommand) can be."""
    return MAX_FEEDBACK_SIZE if expected is SideFeedback else MAX_COMMAND_SIZE


def screen(data, addr: tuple[str, int], peer: Peer, expected: type, stats, rejects: RejectLog):
    """The record of a datagram from ``peer`` of the ``expected`` kind, or None; counts on ``stats``.

    Both ends screen alike: every datagram counts in ``side_received``, one from another address
    or port in ``side_foreign``, one longer than the kind allows in ``side_oversize`` (not
    decoded), a malformed one or one of the wrong kind in ``side_malformed``. A valid record pairs
    an unpaired ``peer`` with its port. Every refusal is noted on ``rejects``.
    """
    stats.side_received += 1
    if not peer.matches(addr):
        stats.side_foreign += 1
        rejects.note("side-channel foreign", addr)
        return None
    if len(data) > max_size(expected):
        stats.side_oversize += 1
        rejects.note("side-channel oversize", addr, f"over {max_size(expected)} bytes")
        return None
    try:
        record = decode(data)
    except SideChannelError as error:
        stats.side_malformed += 1
        rejects.note("side-channel malformed", addr, str(error))
        return None
    if not isinstance(record, expected):
        stats.side_malformed += 1
        rejects.note("side-channel malformed", addr, f"a {type(record).__name__}, expected {expected.__name__}")
        return None
    peer.pair(addr)
    return record


def _decode_feedback(data: bytes) -> SideFeedback:
    pos = _HEADER.size
    if len(data) < pos + _FEEDBACK.size:
        raise SideChannelError("feedback record truncated in its header")
    seqno, flags, count = _FEEDBACK.unpack_from(data, pos)
    pos += _FEEDBACK.size
    if flags & ~(_F_HOLDING | _F_WRENCH | _F_LAST):
        raise SideChannelError(f"feedback flags 0x{flags:02x} use undefined bits")
    wrench = None
    if flags & _F_WRENCH:
        wrench, pos = _read_floats(data, pos, 6, "wrench", finite=False)
    measurements = []
    for i in range(count):
        if len(data) < pos + _MEAS_HEAD.size:
            raise SideChannelError(f"measurement {i} of {count} truncated")
        index, t_capture, t_arrival = _MEAS_HEAD.unpack_from(data, pos)
        pos += _MEAS_HEAD.size
        if index >= len(SENSORS):
            raise SideChannelError(f"measurement {i}: sensor index {index} outside [0, {len(SENSORS) - 1}]")
        sensor = SENSORS[index]
        if not (math.isfinite(t_capture) and math.isfinite(t_arrival)):
            raise SideChannelError(f"measurement {i} ({sensor}): non-finite time stamp")
        values, pos = _read_floats(data, pos, SENSOR_WIDTH[sensor], f"measurement {i} ({sensor}) values", finite=False)
        measurements.append(Measurement(sensor=sensor, t_capture=t_capture, t_arrival=t_arrival, values=values))
    if pos != len(data):
        raise SideChannelError(f"feedback record has {len(data) - pos} trailing bytes")
    return SideFeedback(
        seqno=seqno,
        measurements=tuple(measurements),
        wrench=wrench,
        gripper_holding=bool(flags & _F_HOLDING),
        last=bool(flags & _F_LAST),
    )


def _decode_command(data: bytes) -> SideCommand:
    pos = _HEADER.size
    if len(data) < pos + _COMMAND.size:
        raise SideChannelError("command record truncated in its header")
    seqno, flags = _COMMAND.unpack_from(data, pos)
    pos += _COMMAND.size
    if flags & ~(_F_TWIST | _F_GRIPPER_GIVEN | _F_GRIPPER_ON):
        raise SideChannelError(f"command flags 0x{flags:02x} use undefined bits")
    if flags & _F_GRIPPER_ON and not flags & _F_GRIPPER_GIVEN:
        raise SideChannelError("command sets 'gripper on' without 'gripper given'")
    twist = None
    if flags & _F_TWIST:
        twist, pos = _read_floats(data, pos, 3, "base twist")
    if pos != len(data):
        raise SideChannelError(f"command record has {len(data) - pos} trailing bytes")
    gripper = bool(flags & _F_GRIPPER_ON) if flags & _F_GRIPPER_GIVEN else None
    return SideCommand(seqno=seqno, base_twist=twist, gripper_on=gripper)


def _finite(x, name: str) -> float:
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"{name} = {x} must be finite")
    return x


def _floats(values, n: int, name: str, finite: bool = True) -> bytes:
    arr = np.asarray(values, dtype=np.float64)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr.astype("<f8").tobytes()


def _read_floats(data: bytes, pos: int, n: int, name: str, finite: bool = True) -> tuple[np.ndarray, int]:
    end = pos + 8 * n
    if len(data) < end:
        raise SideChannelError(f"{name} truncated: need {8 * n} bytes, {len(data) - pos} left")
    arr = np.frombuffer(data, dtype="<f8", count=n, offset=pos).astype(np.float64)
    if finite and not np.all(np.isfinite(arr)):
        raise SideChannelError(f"{name} not finite: {arr}")
    return arr, end
