"""The EGM codec: round trips, and agreement byte for byte with protobuf's own implementation.

The independent implementation is protobuf's, with message classes built at test time from the
shipped ``mobitasc/io/egm/egm.proto`` (RobotWare 6.07+ layout): a small parser below turns the file
into a ``FileDescriptorProto`` (protoc is not needed) for protobuf's ``message_factory``. The
pre-6.07 force numbering is one message, built from a descriptor directly.
"""

from __future__ import annotations

import re
import struct
import types
from importlib import resources

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf.message import DecodeError as PbDecodeError
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mobitasc.io.egm import codec as egm
from mobitasc.io.egm.codec import EgmDecodeError, EgmEncodeError, ForceLayout

_Field = descriptor_pb2.FieldDescriptorProto
_SCALARS = {
    "double": _Field.TYPE_DOUBLE,
    "uint32": _Field.TYPE_UINT32,
    "uint64": _Field.TYPE_UINT64,
    "bool": _Field.TYPE_BOOL,
}
_LABELS = {"optional": _Field.LABEL_OPTIONAL, "required": _Field.LABEL_REQUIRED, "repeated": _Field.LABEL_REPEATED}


def parse_proto(text: str, name: str) -> descriptor_pb2.FileDescriptorProto:
    """The descriptor of a proto2 file holding messages with nested enums and scalar, enum or message
    fields (what egm.proto uses); anything else fails on the spot."""
    tokens = iter(re.findall(r'"[^"]*"|[\w.]+|[{}=;\[\]]', re.sub(r"//[^\n]*", "", text)))

    def expect(token):
        got = next(tokens)
        assert got == token, f"{name}: expected {token!r}, got {got!r}"

    def message(msg):
        expect("{")
        for token in tokens:
            if token == "}":
                return
            if token == "enum":
                enum = msg.enum_type.add(name=next(tokens))
                expect("{")
                for value in iter(lambda: next(tokens), "}"):
                    expect("=")
                    enum.value.add(name=value, number=int(next(tokens)))
                    expect(";")
                continue
            field = msg.field.add(label=_LABELS[token])
            kind, field.name = next(tokens), next(tokens)
            expect("=")
            field.number = int(next(tokens))
            if kind in _SCALARS:
                field.type = _SCALARS[kind]
            elif kind in {e.name for e in msg.enum_type}:
                field.type, field.type_name = _Field.TYPE_ENUM, f".{proto.package}.{msg.name}.{kind}"
            else:
                field.type, field.type_name = _Field.TYPE_MESSAGE, f".{proto.package}.{kind}"
            token = next(tokens)
            if token == "[":
                expect("default")
                expect("=")
                field.default_value = next(tokens)
                expect("]")
                token = next(tokens)
            assert token == ";", f"{name}: expected ';' after field {field.name}, got {token!r}"

    proto = descriptor_pb2.FileDescriptorProto(name=name)
    for token in tokens:
        if token == "syntax":
            expect("=")
            proto.syntax = next(tokens).strip('"')
            expect(";")
        elif token == "package":
            proto.package = next(tokens)
            expect(";")
        else:
            assert token == "message", f"{name}: unexpected {token!r}"
            message(proto.message_type.add(name=next(tokens)))
    return proto


def _egm_classes():
    """protobuf message classes of every message in the shipped egm.proto, by message name."""
    proto = parse_proto(resources.files("mobitasc.io.egm").joinpath("egm.proto").read_text(), "egm.proto")
    pool = descriptor_pool.DescriptorPool()
    pool.Add(proto)
    return types.SimpleNamespace(
        **{
            m.name: message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{proto.package}.{m.name}"))
            for m in proto.message_type
        }
    )


egm_pb2 = _egm_classes()

SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _scalar(kind_name: str, field_type, allow_nan: bool):
    if kind_name == "DOUBLE":
        return st.floats(allow_nan=allow_nan, allow_infinity=True)
    if kind_name == "UINT32":
        return st.integers(0, 2**32 - 1)
    if kind_name == "UINT64":
        return st.integers(0, 2**64 - 1)
    if kind_name == "BOOL":
        return st.booleans()
    assert kind_name == "ENUM"
    return st.sampled_from(list(field_type))


def messages(cls, layout: ForceLayout = ForceLayout.RW_6_07, allow_nan: bool = False):
    """Random instances of an EGM message class, every field present or absent."""
    kwargs = {}
    for f in cls.wire_fields(layout):
        if f.label.name == "REPEATED":
            kwargs[f.name] = st.lists(st.floats(allow_nan=allow_nan), max_size=8)
            continue
        if f.kind.name == "MESSAGE":
            value = st.deferred(lambda t=f.type: messages(t, layout, allow_nan))
        else:
            value = _scalar(f.kind.name, f.type, allow_nan)
        kwargs[f.name] = value if f.label.name == "REQUIRED" else st.none() | value
    return st.builds(cls, **kwargs)


def to_pb(msg, pb, layout: ForceLayout = ForceLayout.RW_6_07):
    """Copy one of our messages into a protobuf message, field by field."""
    for f in type(msg).wire_fields(layout):
        value = getattr(msg, f.name)
        if f.label.name == "REPEATED":
            getattr(pb, f.name).extend(value)
        elif value is None:
            continue
        elif f.kind.name == "MESSAGE":
            sub = getattr(pb, f.name)
            sub.SetInParent()  # present even when all its own fields are absent
            to_pb(value, sub, layout)
        else:
            setattr(pb, f.name, int(value) if f.kind.name == "ENUM" else value)
    return pb


TOP_LEVEL = [egm.EgmRobot, egm.EgmSensor, egm.EgmSensorPathCorr]


@pytest.mark.parametrize("layout", list(ForceLayout))
@pytest.mark.parametrize("cls", TOP_LEVEL, ids=lambda c: c.__name__)
@SETTINGS
@given(data=st.data())
def test_round_trip(cls, layout, data):
    msg = data.draw(messages(cls, layout))
    wire = msg.encode(layout)
    assert cls.decode(wire, layout) == msg


@SETTINGS
@given(msg=messages(egm.EgmRobot, allow_nan=True))
def test_round_trip_keeps_bytes_with_nan(msg):
    # NaN != NaN, so compare the re-encoded bytes (NaN payloads survive a double's round trip).
    wire = msg.encode()
    assert egm.EgmRobot.decode(wire).encode() == wire


@pytest.mark.parametrize("cls", TOP_LEVEL, ids=lambda c: c.__name__)
@SETTINGS
@given(data=st.data())
def test_bytes_agree_with_protobuf(cls, data):
    msg = data.draw(messages(cls))
    ours = msg.encode()
    pb_cls = getattr(egm_pb2, cls.__name__)
    theirs = to_pb(msg, pb_cls()).SerializeToString()
    # Same field order, unpacked repeated doubles, same varints: identical bytes.
    assert ours == theirs
    parsed = pb_cls()
    parsed.ParseFromString(ours)
    assert parsed == to_pb(msg, pb_cls())
    assert cls.decode(theirs) == msg


def test_parses_protobuf_message_built_by_hand():
    pb = egm_pb2.EgmRobot()
    pb.header.seqno = 4_000_000_000
    pb.header.tm = 17
    pb.header.mtype = egm_pb2.EgmHeader.MSGTYPE_DATA
    pb.feedBack.joints.joints.extend([10.0, -20.5, 30.0, 0.0, 45.0, -90.0])
    pb.feedBack.externalJoints.joints.append(12.25)
    pb.feedBack.time.sec = 1_700_000_000
    pb.feedBack.time.usec = 999_999
    pb.motorState.state = egm_pb2.EgmMotorState.MOTORS_ON
    pb.mciState.state = egm_pb2.EgmMCIState.MCI_RUNNING
    pb.rapidExecState.state = egm_pb2.EgmRapidCtrlExecState.RAPID_RUNNING
    pb.measuredForce.fcActive = False
    pb.measuredForce.force.extend([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    pb.CollisionInfo.collsionTriggered = True
    pb.utilizationRate = 37.5
    ours = egm.EgmRobot.decode(pb.SerializeToString())
    assert ours.header == egm.EgmHeader(4_000_000_000, 17, egm.MessageType.MSGTYPE_DATA)
    assert ours.feedBack.joints.joints == [10.0, -20.5, 30.0, 0.0, 45.0, -90.0]
    assert ours.feedBack.externalJoints.joints == [12.25]
    assert ours.feedBack.time.seconds() == pytest.approx(1_700_000_000.999999, abs=1e-6)
    assert ours.motorState.state is egm.MotorStateType.MOTORS_ON
    assert ours.mciState.state is egm.MCIStateType.MCI_RUNNING
    assert ours.rapidExecState.state is egm.RapidCtrlExecStateType.RAPID_RUNNING
    assert ours.measuredForce == egm.EgmMeasuredForce(fcActive=False, force=[1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    assert ours.CollisionInfo.collsionTriggered is True
    assert ours.utilizationRate == 37.5
    assert ours.planned is None and ours.moveIndex is None


def _legacy_force_class():
    """EgmMeasuredForce as RobotWare before 6.07 declared it: repeated double force = 1."""
    fdp = descriptor_pb2.FileDescriptorProto(name="egm_legacy_test.proto", package="legacy.egm", syntax="proto2")
    msg = fdp.message_type.add(name="EgmMeasuredForce")
    msg.field.add(
        name="force",
        number=1,
        label=descriptor_pb2.FieldDescriptorProto.LABEL_REPEATED,
        type=descriptor_pb2.FieldDescriptorProto.TYPE_DOUBLE,
    )
    pool = descriptor_pool.DescriptorPool()
    pool.Add(fdp)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("legacy.egm.EgmMeasuredForce"))


def test_force_layout_switch():
    forces = [1.5, -2.0, 3.25, 0.0, 0.5, -0.5]
    legacy_pb = _legacy_force_class()(force=forces).SerializeToString()
    legacy = egm.EgmMeasuredForce(force=forces)
    assert legacy.encode(ForceLayout.RW_PRE_6_07) == legacy_pb
    assert egm.EgmMeasuredForce.decode(legacy_pb, ForceLayout.RW_PRE_6_07) == legacy
    # The same forces in the 6.07 layout sit under field 2, which protobuf's current message reads.
    new_pb = egm_pb2.EgmMeasuredForce(fcActive=True, force=forces).SerializeToString()
    assert egm.EgmMeasuredForce.decode(new_pb) == egm.EgmMeasuredForce(fcActive=True, force=forces)
    # The layouts are wire-incompatible: read with the wrong one, the forces vanish.
    assert egm.EgmMeasuredForce.decode(legacy_pb, ForceLayout.RW_6_07).force == []
    assert egm.EgmMeasuredForce.decode(new_pb, ForceLayout.RW_PRE_6_07).force == []
    with pytest.raises(EgmEncodeError, match="fcActive"):
        egm.EgmMeasuredForce(fcActive=True, force=forces).encode(ForceLayout.RW_PRE_6_07)


def test_packed_repeated_doubles_are_accepted():
    values = [1.0, -2.5, 1e300]
    packed = bytes([0x0A, 8 * len(values)]) + b"".join(struct.pack("<d", v) for v in values)
    assert egm.EgmJoints.decode(packed).joints == values
    with pytest.raises(EgmDecodeError, match="packed"):
        egm.EgmJoints.decode(bytes([0x0A, 7]) + b"\0" * 7)


def test_unknown_fields_are_skipped_like_protobuf():
    base = egm.EgmSensor(
        header=egm.EgmHeader(seqno=3, tm=0, mtype=egm.MessageType.MSGTYPE_CORRECTION),
        speedRef=egm.EgmSpeedRef(joints=egm.EgmJoints([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])),
    )
    extra = (
        bytes([0xA8, 0x01, 0x96, 0x01])  # field 21 varint
        + bytes([0xB1, 0x01])
        + b"\x01" * 8  # field 22 fixed64
        + bytes([0xBA, 0x01, 0x03])
        + b"abc"  # field 23 bytes
        + bytes([0xC5, 0x01])
        + b"\x02" * 4  # field 24 fixed32
        + bytes([0xCB, 0x01, 0x08, 0x01, 0xCC, 0x01])  # field 25 group holding a varint
        + bytes([0x08, 0x07])  # header (field 1) with the wrong wire type: unknown
    )
    wire = base.encode() + extra
    assert egm.EgmSensor.decode(wire) == base
    pb = egm_pb2.EgmSensor()
    pb.ParseFromString(wire)
    assert egm.EgmSensor.decode(pb.SerializeToString()) == base


def test_repeated_submessage_merges_like_protobuf():
    first = egm.EgmRobot(header=egm.EgmHeader(seqno=1, tm=5), feedBack=egm.EgmFeedBack(joints=egm.EgmJoints([1.0])))
    second = egm.EgmRobot(header=egm.EgmHeader(seqno=2), feedBack=egm.EgmFeedBack(joints=egm.EgmJoints([2.0])))
    wire = first.encode() + second.encode()
    merged = egm.EgmRobot.decode(wire)
    assert merged.header == egm.EgmHeader(seqno=2, tm=5)
    assert merged.feedBack.joints.joints == [1.0, 2.0]
    pb = egm_pb2.EgmRobot()
    pb.ParseFromString(wire)
    assert pb.SerializeToString() == merged.encode()


def test_truncated_bytes_rejected_by_both():
    msg = egm.EgmRobot(feedBack=egm.EgmFeedBack(joints=egm.EgmJoints([1.0, 2.0]), time=egm.EgmClock(1, 2)))
    wire = msg.encode()
    cut = wire[:-3]  # inside the clock: a truncated submessage
    with pytest.raises(EgmDecodeError):
        egm.EgmRobot.decode(cut)
    with pytest.raises(PbDecodeError):
        egm_pb2.EgmRobot().ParseFromString(cut)


@pytest.mark.parametrize(
    ("cls", "wire", "match"),
    [
        (egm.EgmClock, bytes([0x08]), "truncated varint"),
        (egm.EgmClock, bytes([0x08]) + b"\xff" * 10 + b"\x01", "longer than 10 bytes"),
        (egm.EgmCartesian, bytes([0x09, 1, 2]), "truncated double"),
        (egm.EgmClock, bytes([0x09, 1, 2]), "runs past the end"),  # wrong wire type: skipped, then short
        (egm.EgmRobot, bytes([0x12, 0x05, 0x0A]), "runs past the end"),
        (egm.EgmClock, bytes([0x0F]), "invalid wire type 7"),
        (egm.EgmClock, bytes([0x00, 0x00]), "field number 0"),
        (egm.EgmClock, bytes([0x0C]), "unmatched end-group"),
        (egm.EgmClock, bytes([0x0B, 0x14]), "group 1 closed by end tag of field 2"),
        (egm.EgmClock, bytes([0x08, 0x01]), "EgmClock.usec: required field missing"),
        (egm.EgmRobot, bytes([0x12, 0x02, 0x22, 0x00]), "EgmClock.sec: required field missing"),
    ],
)
def test_malformed_input_raises_decode_error(cls, wire, match):
    with pytest.raises(EgmDecodeError, match=match):
        cls.decode(wire)


def test_encode_errors_name_field_and_range():
    with pytest.raises(EgmEncodeError, match=r"EgmHeader.seqno = -1 outside \[0, 4294967295\]"):
        egm.EgmHeader(seqno=-1).encode()
    with pytest.raises(EgmEncodeError, match=r"EgmHeader.tm = 4294967296 outside"):
        egm.EgmHeader(tm=2**32).encode()
    with pytest.raises(EgmEncodeError, match="EgmHeader.mtype = 9 is not one of MSGTYPE_UNDEFINED=0"):
        egm.EgmHeader(mtype=9).encode()
    with pytest.raises(EgmEncodeError, match="EgmCartesian.y is required"):
        egm.EgmCartesian(x=1.0, y=None, z=2.0).encode()
    with pytest.raises(EgmEncodeError, match="EgmJoints.joints must be a float"):
        egm.EgmJoints(joints=[1.0, "two"]).encode()
    with pytest.raises(EgmEncodeError, match="EgmRobot.feedBack must be a EgmFeedBack"):
        egm.EgmRobot(feedBack=egm.EgmPlanned()).encode()
    with pytest.raises(EgmEncodeError, match="EgmClock time -1.0"):
        egm.EgmClock.from_seconds(-1.0)


def test_clock_seconds():
    clock = egm.EgmClock.from_seconds(12.345678)
    assert (clock.sec, clock.usec) == (12, 345678)
    assert clock.seconds() == pytest.approx(12.345678, abs=1e-9)
    assert egm.EgmClock.from_seconds(0.004) == egm.EgmClock(0, 4000)
