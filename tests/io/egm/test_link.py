"""The EGM link over loopback UDP: controller side against the robot-side server and raw sockets."""

from __future__ import annotations

import json
import multiprocessing
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from mobitasc.interface import Command
from mobitasc.io.egm import codec as egm
from mobitasc.io.egm.link import EgmRobotInterface, EgmSessionLost
from mobitasc.io.egm.link_config import EgmLinkConfig
from mobitasc.io.egm.mapping import egm_to_joints, joints_to_egm
from mobitasc.io.egm.screening import seqno_newer
from mobitasc.io.egm.server import EgmRobotServer
from mobitasc.io.egm.server import main as egm_server_main
from tests.io.egm.fakes import HOME, KinematicArm, serve_recording

pytestmark = pytest.mark.episode  # real-time UDP sessions over loopback

PERIOD = 0.004


def _commands(n: int) -> list[np.ndarray]:
    k = np.arange(n)[:, None]
    return list(0.3 * np.sin(0.05 * k + np.arange(7)[None, :]))


def _held_references(received, sent, cycles: int) -> np.ndarray:
    """The speed reference the robot held at the start of each of its first ``cycles`` cycles,
    from its own record: (time, qdot) received and {seqno: time} sent (cycle k ends with seqno k + 1)."""
    held = np.zeros((cycles, len(HOME)))
    for k in range(cycles):
        before = [qdot for t, qdot in received if t < sent[k + 1]]
        if before:
            held[k] = before[-1]
    return held


class ServerThread:
    """An EgmRobotServer around a KinematicArm in a background thread, recording what it saw."""

    def __init__(self, link: EgmRobotInterface, **kwargs):
        self.arm = KinematicArm()
        self.received: list[tuple[float, np.ndarray]] = []
        self.sent: dict[int, float] = {}
        side = link.side_address
        self.server = EgmRobotServer(
            self.arm,
            controller_egm_port=link.egm_address[1],
            controller_side_port=None if side is None else side[1],
            on_sensor=lambda t, qd: self.received.append((t, qd)),
            on_cycle=lambda t, s: self.sent.__setitem__(s, t),
            **kwargs,
        )
        self.stop = threading.Event()
        self.result = None
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        self.result = self.server.run(duration=10.0, stop_event=self.stop)

    def __enter__(self):
        self.thread.start()
        return self

    def __exit__(self, *exc):
        self.stop.set()
        self.thread.join(timeout=5.0)
        self.server.close()
        assert not self.thread.is_alive()


def test_joint_mapping():
    q = np.deg2rad([10.0, 20.0, 70.0, 30.0, 40.0, 50.0, 60.0])  # chain order 1, 2, 7, 3, 4, 5, 6
    joints, external = joints_to_egm(q)
    assert joints == pytest.approx([10.0, 20.0, 30.0, 40.0, 50.0, 60.0])
    assert external == pytest.approx([70.0])
    assert np.allclose(egm_to_joints(joints, external), q, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="7 arm joint values"):
        joints_to_egm(np.zeros(6))
    with pytest.raises(ValueError, match="6 robot joints"):
        egm_to_joints([0.0] * 7, [0.0])


def test_seqno_order_survives_wrap():
    assert seqno_newer(11, 10) and not seqno_newer(10, 10) and not seqno_newer(9, 10)
    assert seqno_newer(0, 0xFFFFFFFF) and seqno_newer(5, 0xFFFFFFF0)
    assert not seqno_newer(0xFFFFFFF0, 5)


def test_bad_configuration_and_command():
    with pytest.raises(ValueError, match=r"EgmLinkConfig.control_period = 0 must be a positive"):
        EgmLinkConfig(control_period=0)
    with pytest.raises(ValueError, match=r"EgmLinkConfig.egm_port = 70000 outside \[0, 65535\]"):
        EgmLinkConfig(egm_port=70000)
    link = EgmRobotInterface(EgmLinkConfig(egm_port=0, side_port=None))
    try:
        with pytest.raises(ValueError, match=r"Command.qdot must have shape \(7,\)"):
            link.exchange(Command(qdot=np.zeros(6)))
        with pytest.raises(ValueError, match="Command.qdot must be finite"):
            link.exchange(Command(qdot=np.full(7, np.nan)))
        with pytest.raises(RuntimeError, match="started"):
            link.exchange(Command(qdot=np.zeros(7)))
    finally:
        link.stop()


def test_loopback_session_follows_commands():
    # A generous feedback timeout: a first-run stall (bytecode compiling on a fresh clone) is not
    # what this test is about; the timeout has its own test.
    link = EgmRobotInterface(EgmLinkConfig(egm_port=0, side_port=0, feedback_timeout=1.0))
    n = 250  # 1 s at 4 ms
    commands = _commands(n)
    delivered = []
    with ServerThread(link) as srv:
        feedback = link.start()
        delivered.append(feedback)
        for k, qdot in enumerate(commands):
            cmd = Command(qdot=qdot, base_twist=np.array([0.1, -0.05, 0.2]), gripper_on=k >= 100)
            feedback = link.exchange(cmd)
            delivered.append(feedback)
        link.stop()
    arm = srv.arm
    stats = link.stats

    # Every command reached the robot, in order (the watchdog's zeros aside).
    crossed = [qdot for _, qdot in srv.received if qdot.any()]
    assert np.allclose(crossed, commands, rtol=0, atol=1e-12)
    # In each cycle the robot applied the newest reference it held when the cycle began: two that
    # arrive within one cycle on a loaded machine leave the older unapplied, as on a real controller.
    assert np.array_equal(arm.applied, _held_references(srv.received, srv.sent, len(arm.applied)))

    # Every delivered feedback is the robot's own, through degrees and back; the side-channel
    # part is that of the same cycle unless its record was late (counted as side_missing).
    by_time = {round(fb.time * 1e6): fb for fb in arm.feedbacks}
    same_cycle = 0
    for fb in delivered:
        robot_fb = by_time[round(fb.time * 1e6)]
        assert np.allclose(fb.q, robot_fb.q, rtol=0, atol=1e-12)
        if fb.measurements and round(fb.measurements[-1].t_arrival * 1e6) == round(fb.time * 1e6):
            same_cycle += 1
            assert np.array_equal(fb.wrench, robot_fb.wrench)
            assert fb.gripper_holding == robot_fb.gripper_holding
    assert same_cycle >= len(delivered) - stats.side_missing
    # The measurements arrive exactly once each, in order: all of them up to the last delivered
    # cycle, except that cycle's own if its record was late.
    last = round(delivered[-1].time * 1e6)
    produced = [m for fb in arm.feedbacks if round(fb.time * 1e6) <= last for m in fb.measurements]
    got = [m for fb in delivered for m in fb.measurements]
    assert len(produced) - 4 <= len(got) <= len(produced)
    for a, b in zip(got, produced[: len(got)], strict=True):
        assert (a.sensor, a.t_capture, a.t_arrival) == (b.sensor, b.t_capture, b.t_arrival)
        assert np.array_equal(a.values, b.values)
    assert delivered[-1].gripper_holding  # the gripper command crossed the side channel
    assert np.allclose(arm.twist, [0.1, -0.05, 0.2])

    assert stats.egm_malformed == stats.egm_invalid == stats.egm_foreign == stats.egm_stale == 0
    assert stats.side_malformed == stats.side_foreign == 0
    assert stats.watchdog_fires <= 2, stats  # a descheduled test thread on a shared machine
    assert srv.result.sensor_stale == srv.result.sensor_malformed == 0

    rtts = _round_trips_us(srv.sent, srv.received)
    lost = srv.result.cycles - srv.result.sensor_accepted
    print(
        f"\nloopback 250 Hz, robot side in a thread: {srv.result.cycles} EgmRobot sent, "
        f"{srv.result.sensor_accepted} replies applied ({lost} lost or late), round trip median "
        f"{np.median(rtts):.0f} us, p99 {np.percentile(rtts, 99):.0f} us, "
        f"watchdog fires {stats.watchdog_fires}, side missing {stats.side_missing}"
    )
    assert np.median(rtts) < 2000


def _round_trips_us(sent: dict[int, float], received) -> np.ndarray:
    """Each accepted EgmSensor's arrival at the robot side minus the latest EgmRobot sent before it."""
    send_times = np.array(sorted(sent.values()))
    rtts = []
    for t_recv, _ in received:
        i = np.searchsorted(send_times, t_recv) - 1
        if i >= 0:
            rtts.append(t_recv - send_times[i])
    return np.array(rtts) * 1e6


def _robot_socket(host="127.0.0.1"):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, 0))
    sock.settimeout(1.0)
    return sock


def _egm_robot(seqno: int, q, t: float, force=None) -> bytes:
    joints, external = joints_to_egm(q)
    return egm.EgmRobot(
        header=egm.EgmHeader(seqno=seqno, tm=int(t * 1e3), mtype=egm.MessageType.MSGTYPE_DATA),
        feedBack=egm.EgmFeedBack(
            joints=egm.EgmJoints(joints), externalJoints=egm.EgmJoints(external), time=egm.EgmClock.from_seconds(t)
        ),
        measuredForce=None if force is None else egm.EgmMeasuredForce(fcActive=True, force=list(force)),
    ).encode()


def test_foreign_stale_and_malformed_datagrams_are_dropped_and_counted():
    # A long watchdog margin: this test pauses between cycles on purpose.
    link = EgmRobotInterface(EgmLinkConfig(egm_port=0, side_port=None, start_timeout=2.0, watchdog_margin=5.0))
    robot = _robot_socket()
    foreign = _robot_socket("127.0.0.2")
    dest = link.egm_address
    q = [HOME + 0.01 * i for i in range(4)]
    force = [1.0, 2.0, 3.0, 0.1, 0.2, 0.3]
    try:
        robot.sendto(_egm_robot(10, q[0], 1.0, force), dest)
        fb = link.start()
        assert fb.time == 1.0 and np.allclose(fb.q, q[0], atol=1e-12) and fb.measurements == []
        assert np.array_equal(fb.wrench, force)  # bare ABB: the wrench is EGM's measured force

        foreign.sendto(_egm_robot(11, q[1], 1.004), dest)
        robot.sendto(_egm_robot(9, q[2], 0.996), dest)  # older
        robot.sendto(_egm_robot(10, q[2], 1.0), dest)  # duplicate
        robot.sendto(b"\x0a\x05garbage", dest)
        robot.sendto(egm.EgmRobot(header=egm.EgmHeader(seqno=12)).encode(), dest)  # no feedback
        time.sleep(0.02)  # all queued and handled before the fresh one below
        robot.sendto(_egm_robot(13, q[3], 1.012), dest)
        qdot = np.deg2rad([1.0, 2.0, 7.0, 3.0, 4.0, 5.0, 6.0])
        fb = link.exchange(Command(qdot=qdot))
        assert fb.time == pytest.approx(1.012) and np.allclose(fb.q, q[3], atol=1e-12)

        reply = egm.EgmSensor.decode(robot.recvfrom(65535)[0])
        assert reply.header == egm.EgmHeader(seqno=1, tm=0, mtype=egm.MessageType.MSGTYPE_CORRECTION)
        assert reply.speedRef.joints.joints == pytest.approx([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])  # deg/s
        assert reply.speedRef.externalJoints.joints == pytest.approx([7.0])
        s = link.stats
        assert (s.egm_foreign, s.egm_stale, s.egm_malformed, s.egm_invalid, s.egm_accepted) == (1, 2, 1, 1, 2)
        foreign.settimeout(0.05)
        with pytest.raises(TimeoutError):
            foreign.recv(65535)  # nothing was ever sent to the foreign host
    finally:
        link.stop()
        robot.close()
        foreign.close()


def test_pinned_robot_port_rejects_other_ports_of_the_robot_host():
    robot, other = _robot_socket(), _robot_socket()
    link = EgmRobotInterface(EgmLinkConfig(egm_port=0, side_port=None, robot_port=robot.getsockname()[1]))
    try:
        assert not link.handle_egm_datagram(_egm_robot(1, HOME, 0.0), other.getsockname())
        assert link.handle_egm_datagram(_egm_robot(1, HOME, 0.0), robot.getsockname())
        assert link.stats.egm_foreign == 1
    finally:
        link.stop()
        robot.close()
        other.close()


def test_session_lost_sends_zero_and_raises():
    link = EgmRobotInterface(EgmLinkConfig(egm_port=0, side_port=None, feedback_timeout=0.05))
    robot = _robot_socket()
    try:
        robot.sendto(_egm_robot(1, HOME, 0.0), link.egm_address)
        link.start()
        t0 = time.perf_counter()
        with pytest.raises(EgmSessionLost, match="feedback_timeout"):
            link.exchange(Command(qdot=np.full(7, 0.1)))
        assert 0.05 <= time.perf_counter() - t0 < 0.5
        first = egm.EgmSensor.decode(robot.recv(65535))
        last = egm.EgmSensor.decode(robot.recv(65535))
        assert first.speedRef.joints.joints == pytest.approx([np.rad2deg(0.1)] * 6)
        assert last.speedRef.joints.joints == [0.0] * 6 and last.speedRef.externalJoints.joints == [0.0]
    finally:
        link.stop()
        robot.close()


def _first_zero_after(received, t_from):
    zero_times = [t for t, qd in received if t > t_from and not np.any(qd)]
    assert zero_times, "the robot never received a zero reference"
    return zero_times[0]


def test_watchdog_fires_within_one_cycle_of_a_missed_deadline():
    config = EgmLinkConfig(egm_port=0, side_port=0, feedback_timeout=1.0)
    link = EgmRobotInterface(config)
    with ServerThread(link) as srv:
        link.start()
        qdot = np.full(7, 0.2)
        for _ in range(25):
            link.exchange(Command(qdot=qdot))
        t_ret = time.perf_counter()
        deadline = link.watchdog_deadline
        assert t_ret - 1e-3 < deadline - config.control_period - config.watchdog_margin <= t_ret
        time.sleep(0.04)  # the control loop misses its deadline by ten cycles
        zeros_during_stall = link.stats.watchdog_zeros_sent
        for _ in range(10):
            link.exchange(Command(qdot=qdot))  # and resumes
        link.stop()
    latency = _first_zero_after(srv.received, t_ret) - deadline
    print(f"\nwatchdog (control loop asleep): zero reference at the robot {1e3 * latency:.3f} ms after the deadline")
    assert 0.0 <= latency <= config.control_period
    assert link.stats.watchdog_fires == 1
    assert zeros_during_stall >= 5  # repeated every period while stalled, in case one is lost
    # The robot really stopped, then resumed on the next command.
    applied = np.array(srv.arm.applied)
    assert np.count_nonzero(~applied.any(axis=1)) >= 5
    assert np.allclose(applied[-3:], qdot)


def test_server_keeps_last_reference_then_stops_on_comm_timeout():
    controller = _robot_socket()
    arm = KinematicArm()
    server = EgmRobotServer(
        arm, controller_egm_port=controller.getsockname()[1], controller_side_port=None, comm_timeout=0.1
    )
    ref = egm.EgmSensor(
        header=egm.EgmHeader(seqno=1, mtype=egm.MessageType.MSGTYPE_CORRECTION),
        speedRef=egm.EgmSpeedRef(joints=egm.EgmJoints([6.0] * 6), externalJoints=egm.EgmJoints([6.0])),
    )

    def reply_once():
        _, addr = controller.recvfrom(65535)
        controller.sendto(ref.encode(), addr)

    helper = threading.Thread(target=reply_once)
    helper.start()
    t0 = time.perf_counter()
    stats = server.run(duration=5.0)
    elapsed = time.perf_counter() - t0
    helper.join()
    server.close()
    controller.close()
    assert stats.ended_by == "comm_timeout" and arm.stopped
    assert 0.1 <= elapsed < 0.5
    applied = np.array(arm.applied)
    held = applied[np.flatnonzero(applied.any(axis=1))[0] :]
    assert len(held) >= 15  # about 0.1 s of cycles on the one reference
    assert np.allclose(held, np.deg2rad(6.0), rtol=0, atol=1e-12)


@pytest.fixture(scope="module")
def two_process_session():
    """The controller here, the robot side in a spawned process, as ``mobitasc run --link egm`` runs them.

    125 cycles of commands, then the control loop spins in Python for 40 ms (holding the GIL, the
    hard case for a watchdog thread), then 10 more cycles.
    """
    config = EgmLinkConfig(egm_port=0, side_port=0, start_timeout=20.0, feedback_timeout=1.0)
    link = EgmRobotInterface(config)
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(
        target=serve_recording,
        args=(queue,),
        kwargs=dict(
            duration=10.0,
            controller_egm_port=link.egm_address[1],
            controller_side_port=link.side_address[1],
            comm_timeout=0.2,
        ),
    )
    proc.start()
    try:
        feedback = link.start()
        commands = _commands(125)
        measurements = list(feedback.measurements)
        for qdot in commands:
            feedback = link.exchange(Command(qdot=qdot))
            measurements.extend(feedback.measurements)
        t_ret = time.perf_counter()
        deadline = link.watchdog_deadline
        while time.perf_counter() - t_ret < 0.04:
            pass
        for _ in range(10):
            link.exchange(Command(qdot=commands[-1]))
        link.stop()
        server_stats, received, sent = queue.get(timeout=20.0)
        proc.join(timeout=10.0)
    finally:
        if proc.is_alive():
            proc.kill()
            proc.join()
    return dict(
        config=config,
        link=link,
        proc=proc,
        feedback=feedback,
        commands=commands,
        measurements=measurements,
        t_ret=t_ret,
        deadline=deadline,
        server_stats=server_stats,
        received=received,
        sent=sent,
    )


def test_two_processes_over_loopback(two_process_session):
    s = two_process_session
    assert s["proc"].exitcode == 0
    assert s["server_stats"]["ended_by"] == "comm_timeout"  # its own CommTimeout after the link stopped
    feedback, link = s["feedback"], s["link"]
    # Every command crossed, in order (the watchdog's zeros aside; degrees on the wire round the last bit).
    crossed = [qdot for t, qdot in s["received"] if t < s["t_ret"] and qdot.any()]
    assert np.allclose(crossed, s["commands"], rtol=0, atol=1e-12)
    # The robot applies in each cycle the newest reference it held when the cycle began (a late one
    # holds the last, as a real controller does), so its position is that sum; the scheduler decides
    # how many cycles each command was held, not the link.
    held = _held_references(s["received"], s["sent"], round(feedback.time / PERIOD))
    assert np.max(np.abs(feedback.q - (HOME + PERIOD * held.sum(axis=0)))) < 1e-12
    # start() hands over every reading queued before it, from the robot's first cycle (t = 0) on.
    cycles = round(feedback.time / PERIOD) + 1
    imu = sum(m.sensor == "imu" for m in s["measurements"])
    assert imu == cycles or (imu == cycles - 1 and link.stats.side_missing > 0)
    assert link.stats.egm_accepted >= 125
    # Round trip before the stall (the watchdog's zeros are not replies).
    replies = [(t, qd) for t, qd in s["received"] if t < s["t_ret"]]
    rtts = _round_trips_us(s["sent"], replies)
    stats = s["server_stats"]
    print(
        f"\nloopback 250 Hz, two processes: {stats['cycles']} EgmRobot sent, {stats['sensor_accepted']} references "
        f"applied, round trip median {np.median(rtts):.0f} us, p99 {np.percentile(rtts, 99):.0f} us, "
        f"controller-side superseded {link.stats.egm_superseded}, side missing {link.stats.side_missing}"
    )
    assert np.median(rtts) < 2000


def test_watchdog_with_busy_control_loop_across_processes(two_process_session):
    s = two_process_session
    latency = _first_zero_after(s["received"], s["t_ret"]) - s["deadline"]
    print(
        f"\nwatchdog (control loop busy in Python, robot in another process): {1e3 * latency:.3f} ms after the deadline"
    )
    # Across two processes on a loaded 2-core CI machine the scheduler adds its own delay: two
    # cycles here; the one-cycle bound is asserted in-process (test_watchdog_fires_within_one_cycle...).
    assert 0.0 <= latency <= 2 * s["config"].control_period
    assert s["link"].stats.watchdog_fires == 1


def test_server_command_line():
    out = subprocess.run(
        [sys.executable, "-m", "mobitasc.io.egm.server", "--help"], capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0
    assert "--robot" in out.stdout and "--comm-timeout" in out.stdout
    # A short session with no controller listening: it ends on its own CommTimeout.
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).parents[3]))
    args = ["--robot", "tests.io.egm.fakes:make_kinematic_arm", "--controller-port", "1", "--comm-timeout", "0.1"]
    out = subprocess.run(
        [sys.executable, "-m", "mobitasc.io.egm.server", *args], capture_output=True, text=True, timeout=60, env=env
    )
    assert out.returncode == 0, out.stderr
    stats = json.loads(out.stdout.strip().splitlines()[-1])
    assert stats["ended_by"] == "comm_timeout" and stats["cycles"] >= 20 and stats["sensor_accepted"] == 0
    with pytest.raises(SystemExit):
        egm_server_main(["--robot", "no_colon_here"])
