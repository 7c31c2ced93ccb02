"""The checks both ends make before using a datagram: source, size, sequence window, speed clamp."""

from __future__ import annotations

import logging
import select
import socket

import numpy as np
import pytest

from mobitasc.interface import Command
from mobitasc.io.egm import codec as egm
from mobitasc.io.egm import side_channel as sc
from mobitasc.io.egm.link import EgmRobotInterface
from mobitasc.io.egm.link_config import EgmLinkConfig
from mobitasc.io.egm.mapping import IRB14000_SPEED_LIMIT, joints_to_egm
from mobitasc.io.egm.screening import (
    MAX_EGM_DATAGRAM,
    SEQNO_WINDOW,
    Peer,
    RejectLog,
    clamp_speed,
    read_datagram,
    seqno_newer,
)
from mobitasc.io.egm.server import EgmRobotServer
from mobitasc.io.egm.wire import MAX_REPEATED
from tests.io.egm.fakes import HOME, KinematicArm

ROBOT = ("127.0.0.1", 50000)
CONTROLLER = ("127.0.0.1", 6510)


def _robot_msg(seqno: int, q=HOME, pad: int = 0) -> bytes:
    joints, external = joints_to_egm(q)
    msg = egm.EgmRobot(
        header=egm.EgmHeader(seqno=seqno & 0xFFFFFFFF, tm=(4 * seqno) & 0xFFFFFFFF, mtype=egm.MessageType.MSGTYPE_DATA),
        feedBack=egm.EgmFeedBack(
            joints=egm.EgmJoints(joints),
            externalJoints=egm.EgmJoints(external),
            time=egm.EgmClock.from_seconds(0.004 * (seqno & 0xFFFFFFFF)),
        ),
        RAPIDfromRobot=egm.EgmRAPIDdata(dnum=[0.0] * pad) if pad else None,
    )
    return msg.encode()


def _sensor_msg(seqno: int, qdot) -> bytes:
    joints, external = joints_to_egm(qdot)
    return egm.EgmSensor(
        header=egm.EgmHeader(seqno=seqno, tm=0, mtype=egm.MessageType.MSGTYPE_CORRECTION),
        speedRef=egm.EgmSpeedRef(joints=egm.EgmJoints(joints), externalJoints=egm.EgmJoints(external)),
    ).encode()


def test_sequence_window():
    assert seqno_newer(11, 10) and seqno_newer(10 + SEQNO_WINDOW, 10)
    assert not seqno_newer(11 + SEQNO_WINDOW, 10)  # one past the window
    assert not seqno_newer(10 + (1 << 30), 10)  # the forged jump of the probe
    assert not seqno_newer(10, 10) and not seqno_newer(9, 10)
    assert seqno_newer(3, 0xFFFFFFFE)  # a step through the wrap is a step


def test_speed_clamp():
    limit = np.array([1.0, 2.0, 3.0, 1.0, 1.0, 1.0, 1.0])
    qdot = np.array([0.5, -2.5, 3.0, 0.0, 7.0, -1.0, 1.0])
    out, clamped = clamp_speed(qdot, limit)
    assert clamped and np.array_equal(out, [0.5, -2.0, 3.0, 0.0, 1.0, -1.0, 1.0])
    inside, clamped = clamp_speed(np.full(7, 0.9), limit)
    assert not clamped and np.array_equal(inside, np.full(7, 0.9))
    assert clamp_speed(qdot, None) == (qdot, False)
    # The link's default limits are the arm's URDF limits in arm-joint order.
    assert np.allclose(IRB14000_SPEED_LIMIT, np.deg2rad([180] * 4 + [400] * 3), rtol=1e-9)


def test_peer_pairs_once():
    peer = Peer("127.0.0.1")
    assert peer.matches(("127.0.0.1", 1)) and not peer.matches(("10.0.0.1", 1))
    peer.pair(("127.0.0.1", 4000))
    peer.pair(("127.0.0.1", 4001))  # never switches
    assert peer.address == ("127.0.0.1", 4000)
    assert peer.matches(("127.0.0.1", 4000)) and not peer.matches(("127.0.0.1", 4001))


def test_reject_log_reports_at_most_once_a_second_with_the_count(caplog):
    caplog.set_level(logging.WARNING, logger="test.rejects")
    rejects = RejectLog(logging.getLogger("test.rejects"), "end")
    for _ in range(1000):
        rejects.note("foreign", ROBOT)
    rejects.note("oversize", ROBOT)
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2  # the first of each kind; the other 999 wait for the next report
    assert "refused 1 foreign" in lines[0] and "refused 1 oversize" in lines[1]
    rejects._last["foreign"] -= 1.0  # a second later
    rejects.note("foreign", ROBOT)
    assert "refused 1000 foreign" in caplog.records[-1].getMessage()


def test_link_pairs_with_the_first_valid_robot_and_refuses_everyone_else():
    link = EgmRobotInterface(EgmLinkConfig(egm_port=0, side_port=0))
    try:
        other = ("127.0.0.1", 50001)
        assert not link.handle_egm_datagram(b"\xff" * 10, other)  # malformed: does not pair
        assert link.handle_egm_datagram(_robot_msg(1), ROBOT)
        assert link.robot_address == ROBOT
        assert not link.handle_egm_datagram(_robot_msg(2), other)
        assert link.handle_egm_datagram(_robot_msg(2), ROBOT)
        assert not link.handle_egm_datagram(_robot_msg(2 + (1 << 30)), ROBOT)  # a jump: not newer
        assert link.handle_egm_datagram(_robot_msg(3), ROBOT)  # ... nor does it make the stream stale
        record = sc.SideFeedback(seqno=3).encode()
        assert link.handle_side_datagram(record, ("127.0.0.1", 50002))  # the side channel pairs on its own
        assert not link.handle_side_datagram(record, other)
        s = link.stats
        assert (s.egm_accepted, s.egm_foreign, s.egm_malformed, s.egm_seqno_jump) == (3, 1, 1, 1)
        assert (s.side_accepted, s.side_foreign) == (1, 1)
    finally:
        link.stop()


def test_size_limits_are_checked_before_decoding():
    link = EgmRobotInterface(EgmLinkConfig(egm_port=0, side_port=0, robot_port=ROBOT[1], robot_side_port=ROBOT[1]))
    try:
        big = _robot_msg(1, pad=(MAX_EGM_DATAGRAM // 9))  # over the size bound (and the repeated cap)
        assert len(big) > MAX_EGM_DATAGRAM
        assert not link.handle_egm_datagram(big, ROBOT)  # refused as oversize, so never decoded
        assert link.handle_egm_datagram(_robot_msg(1, pad=MAX_REPEATED), ROBOT)  # within both bounds
        assert not link.handle_side_datagram(b"MT\x01\x01" + b"\0" * sc.MAX_FEEDBACK_SIZE, ROBOT)
        assert (link.stats.egm_oversize, link.stats.side_oversize, link.stats.egm_malformed) == (1, 1, 0)
    finally:
        link.stop()
    with pytest.raises(egm.EgmDecodeError, match=f"more than {MAX_REPEATED} values"):
        egm.EgmJoints.decode(egm.EgmJoints([0.0] * (MAX_REPEATED + 1)).encode())


def test_oversized_datagrams_are_cut_on_receipt():
    a, b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM), socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        b.bind(("127.0.0.1", 0))
        a.sendto(b"x" * 65507, b.getsockname())
        buffer = bytearray(MAX_EGM_DATAGRAM + 1)
        select.select([b], [], [], 1.0)
        data, _ = read_datagram(b, buffer)
        assert len(data) == MAX_EGM_DATAGRAM + 1  # enough to know it is too long, no more
        assert read_datagram(b, buffer) is None  # and nothing of it is left behind
    finally:
        a.close()
        b.close()


def test_robot_side_takes_only_its_controller_and_clamps_speed():
    server = EgmRobotServer(KinematicArm(), controller_side_port=6520)
    try:
        assert not server.handle_sensor_datagram(_sensor_msg(1, np.full(7, 0.1)), ("127.0.0.1", 6511))
        too_fast = np.array([10.0, 0.1, -10.0, 0.0, 0.0, 20.0, 0.0])
        assert server.handle_sensor_datagram(_sensor_msg(1, too_fast), CONTROLLER)
        assert np.allclose(server._qdot, np.clip(too_fast, -IRB14000_SPEED_LIMIT, IRB14000_SPEED_LIMIT))
        assert not server.handle_sensor_datagram(_sensor_msg(1 + (1 << 30), np.zeros(7)), CONTROLLER)
        assert not server.handle_side_datagram(sc.SideCommand(seqno=1, gripper_on=True).encode(), CONTROLLER)
        assert server.handle_side_datagram(sc.SideCommand(seqno=1, gripper_on=True).encode(), ("127.0.0.1", 6520))
        s = server.stats
        assert (s.sensor_foreign, s.sensor_clamped, s.sensor_seqno_jump, s.side_foreign) == (1, 1, 1, 1)
    finally:
        server.close()


def test_link_clamps_commands_before_sending():
    # A robot socket here receives what the link sends.
    robot = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    robot.bind(("127.0.0.1", 0))
    robot.settimeout(2.0)
    link = EgmRobotInterface(EgmLinkConfig(egm_port=0, side_port=None, feedback_timeout=0.2))
    try:
        robot.sendto(_robot_msg(1), link.egm_address)
        link.start()
        robot.sendto(_robot_msg(2), link.egm_address)  # the answer to the command below
        link.exchange(Command(qdot=np.full(7, 100.0)))
        sent = egm.EgmSensor.decode(robot.recv(4096))
        speed = np.deg2rad(sent.speedRef.joints.joints + sent.speedRef.externalJoints.joints)
        assert np.allclose(sorted(speed), sorted(IRB14000_SPEED_LIMIT), rtol=1e-12)
        assert link.stats.speed_clamped == 1
    finally:
        link.stop()
        robot.close()
