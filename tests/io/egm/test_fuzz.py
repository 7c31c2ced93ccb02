"""Malformed and truncated datagrams never crash or hang the codec or either end of the link.

The bulk (100 000 datagrams) comes from a seeded numpy generator: truncations, byte flips,
insertions, deletions and splices of valid EGM messages, and random bytes. A few hundred
structured cases come from hypothesis and are also checked against protobuf's own parser.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mobitasc.interface import Measurement
from mobitasc.io.egm import codec as egm
from mobitasc.io.egm import side_channel as sc
from mobitasc.io.egm.codec import EgmDecodeError
from mobitasc.io.egm.link import EgmRobotInterface
from mobitasc.io.egm.link_config import EgmLinkConfig
from mobitasc.io.egm.mapping import joints_to_egm
from mobitasc.io.egm.server import EgmRobotServer
from tests.io.egm.fakes import HOME, KinematicArm
from tests.io.egm.test_codec import messages, to_pb

try:
    from abb_robot_client._egm_protobuf import egm_pb2
    from google.protobuf.message import DecodeError as PbDecodeError
except ImportError:
    egm_pb2 = None

N_BULK = 100_000
ROBOT = ("127.0.0.1", 50000)
CONTROLLER_EGM = ("127.0.0.1", 6510)
CONTROLLER_SIDE = ("127.0.0.1", 6520)
# Why an end refuses a datagram on arrival (a stats field <socket>_<reason> where it exists).
REFUSALS = ("foreign", "oversize", "malformed", "invalid", "stale", "seqno_jump")
MAX_CALL_S = 0.05  # far above any single decode; a hang would show here first


def _valid_robot(seqno: int, rng: np.random.Generator) -> bytes:
    joints, external = joints_to_egm(HOME + rng.normal(0, 0.1, 7))
    return egm.EgmRobot(
        header=egm.EgmHeader(seqno=seqno, tm=4 * seqno, mtype=egm.MessageType.MSGTYPE_DATA),
        feedBack=egm.EgmFeedBack(
            joints=egm.EgmJoints(joints),
            externalJoints=egm.EgmJoints(external),
            time=egm.EgmClock.from_seconds(0.004 * seqno),
            cartesian=egm.EgmPose(pos=egm.EgmCartesian(1.0, 2.0, 3.0), orient=egm.EgmQuaternion(1.0, 0.0, 0.0, 0.0)),
        ),
        motorState=egm.EgmMotorState(egm.MotorStateType.MOTORS_ON),
        mciState=egm.EgmMCIState(egm.MCIStateType.MCI_RUNNING),
        measuredForce=egm.EgmMeasuredForce(fcActive=True, force=list(rng.normal(0, 1, 6))),
        utilizationRate=12.5,
    ).encode()


def _valid_sensor(seqno: int, rng: np.random.Generator) -> bytes:
    joints, external = joints_to_egm(rng.normal(0, 0.3, 7))
    return egm.EgmSensor(
        header=egm.EgmHeader(seqno=seqno, tm=0, mtype=egm.MessageType.MSGTYPE_CORRECTION),
        speedRef=egm.EgmSpeedRef(joints=egm.EgmJoints(joints), externalJoints=egm.EgmJoints(external)),
    ).encode()


def _valid_side(seqno: int, rng: np.random.Generator) -> bytes:
    meas = tuple(
        Measurement("imu", 0.004 * seqno, 0.004 * seqno, rng.normal(0, 1, 3)) for _ in range(rng.integers(0, 4))
    )
    return sc.SideFeedback(seqno=seqno, measurements=meas, wrench=rng.normal(0, 1, 6), gripper_holding=True).encode()


def _mutate(valid: list[bytes], rng: np.random.Generator) -> bytes:
    base = valid[rng.integers(len(valid))]
    kind = rng.integers(6)
    if kind == 0:  # truncation
        return base[: rng.integers(len(base))]
    if kind == 1:  # a few random bytes overwritten
        buf = bytearray(base)
        for i in rng.integers(0, len(buf), rng.integers(1, 6)):
            buf[i] = rng.integers(256)
        return bytes(buf)
    if kind == 2:  # single bit flips
        buf = bytearray(base)
        for i in rng.integers(0, len(buf), rng.integers(1, 4)):
            buf[i] ^= 1 << rng.integers(8)
        return bytes(buf)
    if kind == 3:  # insertion or deletion of a short run
        i = rng.integers(len(base))
        if rng.random() < 0.5:
            return base[:i] + rng.bytes(rng.integers(1, 8)) + base[i:]
        return base[:i] + base[i + rng.integers(1, 8) :]
    if kind == 4:  # splice of two messages at random points
        other = valid[rng.integers(len(valid))]
        return base[: rng.integers(len(base) + 1)] + other[rng.integers(len(other) + 1) :]
    return rng.bytes(rng.integers(0, 300))  # random bytes


def _timed(fn, *args):
    t0 = time.perf_counter()
    out = fn(*args)
    return out, time.perf_counter() - t0


@pytest.mark.episode  # a live link and robot over loopback
def test_bulk_malformed_datagrams():
    rng = np.random.default_rng(20240607)
    robot_valid = [_valid_robot(s, rng) for s in range(1, 60)]
    sensor_valid = [_valid_sensor(s, rng) for s in range(1, 60)]
    side_valid = [_valid_side(s, rng) for s in range(1, 60)]
    link = EgmRobotInterface(EgmLinkConfig(egm_port=0, side_port=0, robot_port=ROBOT[1]))
    server = EgmRobotServer(KinematicArm(), controller_side_port=CONTROLLER_SIDE[1])
    decoded = rejected = 0
    worst = 0.0
    t_start = time.perf_counter()
    try:
        for i in range(N_BULK):
            which = i % 4
            if which in (0, 1):  # EgmRobot: the decoder, then the link's receive path
                data = _mutate(robot_valid, rng)
                try:
                    _, dt = _timed(egm.EgmRobot.decode, data)
                    decoded += 1
                except EgmDecodeError:
                    rejected += 1
                    dt = 0.0
                _, dt2 = _timed(link.handle_egm_datagram, data, ROBOT)
            elif which == 2:  # EgmSensor through the robot side's receive path
                data = _mutate(sensor_valid, rng)
                _, dt = _timed(server.handle_sensor_datagram, data, CONTROLLER_EGM)
                _, dt2 = _timed(_decode_or_reject, data)
            else:  # side-channel records into both ends
                data = _mutate(side_valid, rng)
                _, dt = _timed(link.handle_side_datagram, data, ROBOT)
                _, dt2 = _timed(server.handle_side_datagram, data, CONTROLLER_SIDE)
            worst = max(worst, dt, dt2)
    finally:
        link.stop()
        server.close()
    elapsed = time.perf_counter() - t_start
    s = link.stats
    print(
        f"\nfuzz: {N_BULK} datagrams in {elapsed:.1f} s, worst call {1e3 * worst:.2f} ms; EgmRobot decoded "
        f"{decoded}, rejected {rejected}; link {s.egm_accepted} accepted, {s.egm_malformed} malformed, "
        f"{s.egm_invalid} invalid, {s.egm_stale} stale; side {s.side_accepted} accepted, {s.side_malformed} malformed"
    )
    assert worst < MAX_CALL_S
    assert s.egm_received == N_BULK // 2
    # Every datagram is accounted for exactly once.
    assert s.egm_received == s.egm_accepted + _refused(s, "egm")
    assert s.side_received == s.side_accepted + _refused(s, "side")
    st_ = server.stats
    assert st_.sensor_received == st_.sensor_accepted + _refused(st_, "sensor")
    assert st_.side_received == st_.side_accepted + _refused(st_, "side") + st_.side_stale
    # The mix exercised both outcomes everywhere (a fuzzer that only hits one path proves little).
    assert min(decoded, rejected, s.egm_accepted, s.egm_malformed, s.egm_invalid) > 0
    assert min(st_.sensor_accepted, st_.sensor_malformed, s.side_accepted, s.side_malformed) > 0


def _refused(stats, prefix: str) -> int:
    """The datagrams an end refused on arrival on one socket (``prefix``: egm, sensor or side)."""
    return sum(getattr(stats, f"{prefix}_{reason}", 0) for reason in REFUSALS)


def _decode_or_reject(data: bytes) -> None:
    try:
        egm.EgmSensor.decode(data)
    except EgmDecodeError:
        pass


@pytest.fixture(scope="module")
def fuzz_link():
    link = EgmRobotInterface(EgmLinkConfig(egm_port=0, side_port=None))
    yield link
    link.stop()


mutations = st.one_of(
    st.tuples(st.just("truncate"), st.integers(0, 10_000)),
    st.tuples(st.just("flip"), st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 7)), min_size=1, max_size=4)),
    st.tuples(st.just("insert"), st.integers(0, 10_000), st.binary(min_size=1, max_size=12)),
    st.tuples(st.just("append"), st.binary(min_size=1, max_size=24)),
)


def _apply(data: bytes, mutation) -> bytes:
    op = mutation[0]
    if op == "truncate":
        return data[: mutation[1] % (len(data) + 1)]
    if op == "flip":
        buf = bytearray(data)
        for pos, bit in mutation[1]:
            if buf:
                buf[pos % len(buf)] ^= 1 << bit
        return bytes(buf)
    if op == "insert":
        i = mutation[1] % (len(data) + 1)
        return data[:i] + mutation[2] + data[i:]
    return data + mutation[1]


@pytest.mark.skipif(egm_pb2 is None, reason="abb_robot_client's egm_pb2 does not import with the installed protobuf")
@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(msg=messages(egm.EgmRobot), mutation=mutations)
def test_structured_mutations_agree_with_protobuf(fuzz_link, msg, mutation):
    data = _apply(msg.encode(), mutation)
    pb = egm_pb2.EgmRobot()
    try:
        pb.ParseFromString(data)
        pb_ok = True
    except PbDecodeError:
        pb_ok = False
    try:
        ours = egm.EgmRobot.decode(data)
    except EgmDecodeError:
        ours = None
    if ours is not None:
        # Whatever we accept, protobuf accepts, with the same content once unknown fields are dropped.
        assert pb_ok
        pb.DiscardUnknownFields()
        # Bytes, not message equality: a flipped bit can make a NaN, and NaN != NaN.
        assert to_pb(ours, egm_pb2.EgmRobot()).SerializePartialToString() == pb.SerializePartialToString()
    elif pb_ok:
        # protobuf parses without checking required fields; then a required one must be missing.
        assert not pb.IsInitialized()
    before = fuzz_link.stats.egm_received
    fuzz_link.handle_egm_datagram(data, ROBOT)  # must not raise, whatever the bytes
    assert fuzz_link.stats.egm_received == before + 1
