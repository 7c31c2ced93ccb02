"""The side channel's record format: round trips, splitting, and strict validation."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from mobitasc.interface import Command, Measurement
from mobitasc.io.egm import side_channel as sc


def _meas(i: int) -> Measurement:
    sensor = ("imu", "wheel", "camera", "ft")[i % 4]
    return Measurement(sensor, 0.001 * i, 0.001 * i + 0.03, np.arange(sc.SENSOR_WIDTH[sensor], dtype=float) + i)


def _same(a: sc.SideFeedback, b: sc.SideFeedback) -> bool:
    if (a.seqno, a.gripper_holding, a.last) != (b.seqno, b.gripper_holding, b.last):
        return False
    if (a.wrench is None) != (b.wrench is None) or (a.wrench is not None and not np.array_equal(a.wrench, b.wrench)):
        return False
    return len(a.measurements) == len(b.measurements) and all(
        (x.sensor, x.t_capture, x.t_arrival) == (y.sensor, y.t_capture, y.t_arrival)
        and np.array_equal(x.values, y.values)
        for x, y in zip(a.measurements, b.measurements, strict=True)
    )


def test_feedback_round_trip():
    rec = sc.SideFeedback(
        seqno=0xFFFFFFFF,
        measurements=tuple(_meas(i) for i in range(9)),
        wrench=np.array([1.0, 2, 3, 4, 5, 6]),
        gripper_holding=True,
        last=False,
    )
    assert _same(sc.decode(rec.encode()), rec)
    bare = sc.SideFeedback(seqno=3)
    assert _same(sc.decode(bare.encode()), bare)


def test_non_finite_readings_travel_as_they_are():
    # A broken sensor's NaN or inf reading reaches the controller as the in-process run gives it.
    bad = (
        Measurement("imu", 0.1, 0.1, np.array([np.nan, 0.0, 1.0])),
        Measurement("camera", 0.2, 0.25, np.array([0.0, np.inf, -np.inf])),
    )
    rec = sc.SideFeedback(seqno=5, measurements=bad, wrench=np.array([0.0, np.nan, 0, 0, np.inf, 0]))
    out = sc.decode(rec.encode())
    assert np.array_equal(out.wrench, rec.wrench, equal_nan=True)
    for got, sent in zip(out.measurements, bad, strict=True):
        assert np.array_equal(got.values, sent.values, equal_nan=True)


def test_size_bounds_follow_from_the_format():
    fullest = sc.SideFeedback(
        seqno=1, measurements=tuple(_meas(3) for _ in range(sc.MAX_MEASUREMENTS_PER_RECORD)), wrench=np.zeros(6)
    )
    assert len(fullest.encode()) == sc.MAX_FEEDBACK_SIZE  # ft readings are the widest
    largest_command = sc.SideCommand(seqno=1, base_twist=np.zeros(3), gripper_on=True)
    assert len(largest_command.encode()) == sc.MAX_COMMAND_SIZE


def test_command_round_trip():
    for cmd in (
        Command(qdot=np.zeros(7)),
        Command(qdot=np.zeros(7), base_twist=np.array([0.1, -0.2, 0.3]), gripper_on=True),
        Command(qdot=np.zeros(7), gripper_on=False),
    ):
        out = sc.decode(sc.SideCommand.from_command(42, cmd).encode())
        assert isinstance(out, sc.SideCommand) and out.seqno == 42 and out.gripper_on == cmd.gripper_on
        assert (out.base_twist is None) == (cmd.base_twist is None)
        if cmd.base_twist is not None:
            assert np.array_equal(out.base_twist, cmd.base_twist)


def test_a_busy_cycle_is_split_into_records():
    meas = [_meas(i) for i in range(600)]
    records = sc.feedback_records(7, meas, None, False)
    assert [len(r.measurements) for r in records] == [255, 255, 90]
    assert [r.last for r in records] == [False, False, True]
    decoded = [sc.decode(r.encode()) for r in records]
    assert [m.t_capture for r in decoded for m in r.measurements] == [m.t_capture for m in meas]
    assert len(sc.feedback_records(8, [], None, True)) == 1
    with pytest.raises(ValueError, match="at most 255 per record"):
        sc.SideFeedback(seqno=1, measurements=tuple(meas)).encode()


@pytest.mark.parametrize(
    ("data", "match"),
    [
        (b"MT", "shorter than the 4-byte header"),
        (b"XX\x01\x01" + struct.pack("<IBB", 1, 4, 0), "bad magic"),
        (b"MT\x02\x01" + struct.pack("<IBB", 1, 4, 0), "version 2 not supported"),
        (b"MT\x01\x09", "unknown record kind 9"),
        (b"MT\x01\x01" + struct.pack("<IBB", 1, 0x40, 0), "undefined bits"),
        (b"MT\x01\x01" + struct.pack("<IBB", 1, 4, 1), "measurement 0 of 1 truncated"),
        (b"MT\x01\x01" + struct.pack("<IBB", 1, 4, 1) + struct.pack("<Bdd", 9, 0, 0), "sensor index 9 outside"),
        (
            b"MT\x01\x01" + struct.pack("<IBB", 1, 4, 1) + struct.pack("<Bdd", 0, float("nan"), 0) + b"\0" * 24,
            "non-finite",
        ),
        (b"MT\x01\x01" + struct.pack("<IBB", 1, 6, 0) + b"\0" * 40, "wrench truncated"),
        (b"MT\x01\x01" + struct.pack("<IBB", 1, 4, 0) + b"\0", "1 trailing bytes"),
        (b"MT\x01\x02" + struct.pack("<IB", 1, 4), "without 'gripper given'"),
        (b"MT\x01\x02" + struct.pack("<IB", 1, 1) + b"\0" * 16, "base twist truncated"),
        (b"MT\x01\x02" + struct.pack("<I", 1), "command record truncated"),
    ],
)
def test_malformed_records_raise_side_channel_error(data, match):
    with pytest.raises(sc.SideChannelError, match=match):
        sc.decode(data)


def test_encode_rejects_bad_values():
    with pytest.raises(ValueError, match=r"Measurement\(imu\).values must have shape \(3,\)"):
        sc.SideFeedback(seqno=1, measurements=(Measurement("imu", 0.0, 0.0, np.zeros(6)),)).encode()
    with pytest.raises(ValueError, match="'sonar' is not one of"):
        sc.SideFeedback(seqno=1, measurements=(Measurement("sonar", 0.0, 0.0, np.zeros(3)),)).encode()
    with pytest.raises(ValueError, match="SideCommand.base_twist must be finite"):
        sc.SideCommand(seqno=1, base_twist=np.array([np.nan, 0, 0])).encode()
    with pytest.raises(ValueError, match=r"SideFeedback.seqno = -1 outside"):
        sc.SideFeedback(seqno=-1).encode()
