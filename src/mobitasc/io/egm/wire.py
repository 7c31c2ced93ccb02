"""The proto2 wire format, as far as EGM uses it: field tables, varints, encode and decode.

The EGM message classes (:mod:`mobitasc.io.egm.codec`) are dataclasses over :class:`EgmMessage`,
each with a table of its fields; this module reads and writes their bytes. The rules are those of
proto2:

- fields are written in field-number order; repeated doubles are written unpacked (one tag per
  element), as a proto2 encoder does; the decoder also accepts the packed form, as protobuf does;
- a singular submessage that appears more than once is merged (protobuf's "parse the
  concatenation" rule); a singular scalar that appears more than once keeps the last value;
- unknown fields (and known fields with the wrong wire type, and enum values outside the enum)
  are skipped, as proto2 parsers do;
- uint32 values wider than 32 bits are truncated, as protobuf does.

Malformed input (truncated, over-long varints, bad wire types, a missing required field, a
repeated field of more than :data:`MAX_REPEATED` values) raises :class:`EgmDecodeError` and
nothing else; decoding is a single forward pass over the bytes, so it ends in time linear in the
input (the message tree has a fixed depth of at most five).
"""

from __future__ import annotations

import dataclasses
import enum
import functools
import operator
import struct
from typing import Any, ClassVar

from mobitasc.errors import MobitascError

__all__ = [
    "MAX_REPEATED",
    "EgmDecodeError",
    "EgmEncodeError",
    "EgmMessage",
    "Field",
    "ForceLayout",
    "Kind",
    "as_double",
    "optional",
    "repeated",
    "required",
]

# Values one repeated field may hold: EGM's carry at most a dozen (joints 6, test signals 12),
# so a message with more is a forgery, refused before it costs more than a look.
MAX_REPEATED = 64


class EgmDecodeError(MobitascError, ValueError):
    """The bytes are not a valid encoding of the requested EGM message."""


class EgmEncodeError(MobitascError, ValueError):
    """A message field holds a value the wire format cannot carry."""


class ForceLayout(enum.Enum):
    """Field numbering of ``EgmMeasuredForce``, which changed with RobotWare 6.07."""

    RW_6_07 = "6.07+"  # fcActive = 1, force = 2 (RobotWare 6.07 and later, RobotWare 7)
    RW_PRE_6_07 = "<6.07"  # force = 1 (protocol V1.1)


# Wire types of the protobuf encoding.
_VARINT, _FIXED64, _LEN, _SGROUP, _EGROUP, _FIXED32 = 0, 1, 2, 3, 4, 5

_U32 = 0xFFFFFFFF
_U64 = 0xFFFFFFFFFFFFFFFF
_DOUBLE = struct.Struct("<d")


class Kind(enum.Enum):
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


class Label(enum.Enum):
    OPTIONAL = "optional"
    REQUIRED = "required"
    REPEATED = "repeated"


@dataclasses.dataclass(frozen=True)
class Field:
    number: int
    name: str
    kind: Kind
    label: Label
    type: Any = None  # the enum or message class for ENUM and MESSAGE fields


def optional(number, name, kind, type_=None):
    return Field(number, name, kind, Label.OPTIONAL, type_)


def required(number, name, kind, type_=None):
    return Field(number, name, kind, Label.REQUIRED, type_)


def repeated(number, name):
    # Every repeated field of EGM is a repeated double.
    return Field(number, name, Kind.DOUBLE, Label.REPEATED)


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

    _FIELDS: ClassVar[tuple[Field, ...]] = ()

    @classmethod
    def _fields_for(cls, layout: ForceLayout) -> tuple[Field, ...]:
        return cls._FIELDS

    @classmethod
    def wire_fields(cls, layout: ForceLayout = ForceLayout.RW_6_07) -> tuple[Field, ...]:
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
            if f.label is Label.REPEATED:
                if isinstance(value, (str, bytes)) or not hasattr(value, "__iter__"):
                    raise EgmEncodeError(f"{where} must be a sequence of floats, got {type(value).__name__}")
                for item in value:
                    _write_varint(out, (f.number << 3) | _FIXED64)
                    out += _DOUBLE.pack(as_double(item, where))
                continue
            if value is None:
                if f.label is Label.REQUIRED:
                    raise EgmEncodeError(f"{where} is required")
                continue
            _write_varint(out, (f.number << 3) | f.kind.wire_type)
            if f.kind is Kind.DOUBLE:
                out += _DOUBLE.pack(as_double(value, where))
            elif f.kind is Kind.UINT32:
                _write_varint(out, _as_uint(value, _U32, where))
            elif f.kind is Kind.UINT64:
                _write_varint(out, _as_uint(value, _U64, where))
            elif f.kind is Kind.BOOL:
                if not isinstance(value, bool):
                    raise EgmEncodeError(f"{where} must be a bool, got {value!r}")
                out.append(int(value))
            elif f.kind is Kind.ENUM:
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
        lists: dict[str, list[float]] = {f.name: [] for f in fmap.values() if f.label is Label.REPEATED}
        sub_ranges: dict[Field, list[tuple[int, int]]] = {}
        while pos < end:
            key, pos = _read_varint(buf, pos, end)
            if key > _U32:
                raise EgmDecodeError(f"tag {key} wider than 32 bits in {cls.__name__}")
            number, wire_type = key >> 3, key & 7
            if number == 0:
                raise EgmDecodeError(f"field number 0 in {cls.__name__} at byte {pos}")
            f = fmap.get(number)
            if f is not None and f.label is Label.REPEATED and wire_type == _LEN:
                # Packed form of a repeated double: accepted as protobuf accepts it.
                size, pos = _read_varint(buf, pos, end)
                if pos + size > end or size % 8:
                    raise EgmDecodeError(f"{cls.__name__}.{f.name}: packed run of {size} bytes is malformed")
                values_of = lists[f.name]
                values_of.extend(x for (x,) in _DOUBLE.iter_unpack(buf[pos : pos + size]))
                _check_repeated(cls, f, values_of)
                pos += size
                continue
            if f is None or wire_type != f.kind.wire_type:
                if wire_type == _EGROUP:
                    raise EgmDecodeError(f"unmatched end-group tag for field {number} in {cls.__name__}")
                pos = _skip_field(buf, pos, end, wire_type, number)
                continue
            if f.kind is Kind.DOUBLE:
                if pos + 8 > end:
                    raise EgmDecodeError(f"{cls.__name__}.{f.name}: truncated double")
                (x,) = _DOUBLE.unpack_from(buf, pos)
                pos += 8
                if f.label is Label.REPEATED:
                    lists[f.name].append(x)
                    _check_repeated(cls, f, lists[f.name])
                else:
                    values[f.name] = x
            elif f.kind is Kind.MESSAGE:
                size, pos = _read_varint(buf, pos, end)
                if pos + size > end:
                    raise EgmDecodeError(
                        f"{cls.__name__}.{f.name}: submessage of {size} bytes runs past the end ({end - pos} left)"
                    )
                sub_ranges.setdefault(f, []).append((pos, pos + size))
                pos += size
            else:
                raw, pos = _read_varint(buf, pos, end)
                if f.kind is Kind.UINT32:
                    values[f.name] = raw & _U32
                elif f.kind is Kind.UINT64:
                    values[f.name] = raw
                elif f.kind is Kind.BOOL:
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
            if f.label is Label.REQUIRED and f.name not in values:
                raise EgmDecodeError(f"{cls.__name__}.{f.name}: required field missing")
        values.update(lists)
        return cls(**values)


def _check_repeated(cls, f: Field, values: list[float]) -> None:
    if len(values) > MAX_REPEATED:
        raise EgmDecodeError(f"{cls.__name__}.{f.name}: more than {MAX_REPEATED} values (MAX_REPEATED)")


@functools.cache
def _field_map(cls: type[EgmMessage], layout: ForceLayout) -> dict[int, Field]:
    return {f.number: f for f in cls._fields_for(layout)}


def as_double(value, where: str) -> float:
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
