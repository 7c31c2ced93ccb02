"""Other processes on the robot's host cannot steer a session, nor stall it with large datagrams.

A third process sends to all four ports of a running session (the link's EGM and side-channel
ports, and the robot side's): well-formed, higher-sequence EGM feedback, speed references, a
camera frame and a base command from its own port; then a flood of 64 KB datagrams.
"""

from __future__ import annotations

import logging
import multiprocessing
import re
import time

import numpy as np
import pytest

from mobitasc.interface import Command
from mobitasc.io.egm.link import EgmRobotInterface
from mobitasc.io.egm.link_config import EgmLinkConfig
from tests.io.egm import intruder
from tests.io.egm.fakes import serve_recording
from tests.io.egm.test_link import PERIOD, ServerThread, _commands

pytestmark = pytest.mark.episode  # real-time UDP sessions over loopback

SPOOF_ROUNDS = 200  # of each kind, at 500 Hz: 0.4 s of forgeries
FLOOD_SIZE = 65507  # the largest UDP payload over IPv4
FLOOD_RATE = 50.0  # datagrams a second into each port
FLOOD_S = 3.0


def _targets(link: EgmRobotInterface, server) -> dict[str, tuple[str, int]]:
    return {
        "link_egm": link.egm_address,
        "link_side": link.side_address,
        "robot_egm": server.egm_address,
        "robot_side": server.side_address,
    }


@pytest.mark.parametrize("pinned", [True, False], ids=["pinned", "paired"])
def test_spoofed_datagrams_from_another_port_are_refused_and_counted(pinned):
    link = EgmRobotInterface(EgmLinkConfig(egm_port=0, side_port=0, feedback_timeout=1.0))
    ctx = multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    with ServerThread(link) as srv:
        if pinned:  # as EgmRobotProcess does; unpinned, the first valid datagrams pair the ports
            link.pin_robot(srv.server.egm_address[1], srv.server.side_address[1])
        feedbacks = [link.start()]
        commands = _commands(1000)
        attacker = ctx.Process(target=intruder.spoof, args=(_targets(link, srv.server), SPOOF_ROUNDS, 500.0, queue))
        k = 0
        for k in range(50):  # the session runs before the intruder starts
            feedbacks.append(link.exchange(Command(qdot=commands[k])))
        attacker.start()
        result = None
        while result is None and k < len(commands) - 1:  # the session goes on while it sends
            k += 1
            feedbacks.append(link.exchange(Command(qdot=commands[k], base_twist=np.zeros(3), gripper_on=False)))
            if not queue.empty():
                result = queue.get()
        for _ in range(25):
            k += 1
            feedbacks.append(link.exchange(Command(qdot=commands[k], base_twist=np.zeros(3), gripper_on=False)))
        link.stop()
    attacker.join(timeout=10.0)
    assert result is not None, "the intruder did not finish while the session ran"
    _, sent = result
    assert all(n == SPOOF_ROUNDS for n in sent.values())
    # Every forgery was counted as foreign at the end it reached (loopback loses nothing here).
    assert link.stats.egm_foreign == SPOOF_ROUNDS and link.stats.side_foreign == SPOOF_ROUNDS
    assert srv.result.sensor_foreign == SPOOF_ROUNDS and srv.result.side_foreign == SPOOF_ROUNDS
    assert srv.result.ended_by == "stop_event"  # the session went on to its end
    # None was applied: the controller saw only the arm's own positions and readings, ...
    own = {round(fb.time / PERIOD): fb.q for fb in srv.arm.feedbacks}  # by cycle: the wire rounds time to 1 us
    for fb in feedbacks:
        # (and degrees on the wire round the last bit)
        assert np.allclose(fb.q, own[round(fb.time / PERIOD)], rtol=0, atol=1e-12)
        assert not np.allclose(fb.q, intruder.FAKE_Q)
        for m in fb.measurements:
            assert not np.array_equal(m.values, intruder.FAKE_CAMERA)
    # ... and the robot only the controller's references and commands.
    assert len(srv.received) > 0
    genuine = np.vstack([commands[: k + 1], np.zeros(7)])  # what was commanded, and the closing zeros
    for _, qdot in srv.received:
        assert np.min(np.max(np.abs(genuine - qdot), axis=1)) < 1e-12
    assert not srv.arm.holding  # the intruder's gripper_on never reached it


def _on_time_fraction(received, sent, first: int, last: int) -> float:
    """Share of the robot's cycles first..last whose reply came before the next cycle began."""
    times = np.array([t for t, _ in received])
    on_time = 0
    for k in range(first, last):
        on_time += bool(np.any((times > sent[k]) & (times < sent[k + 1])))
    return on_time / (last - first)


def test_flood_of_large_datagrams_stalls_neither_control_nor_watchdog(caplog):
    caplog.set_level(logging.WARNING, logger="mobitasc.io.egm.link")
    config = EgmLinkConfig(
        egm_port=0, side_port=0, start_timeout=20.0, feedback_timeout=0.5, feedback_watchdog=3 * PERIOD
    )
    link = EgmRobotInterface(config)
    ctx = multiprocessing.get_context("spawn")
    robot_queue, flood_queue = ctx.Queue(), ctx.Queue()
    serve_for = FLOOD_S + 2.0  # s; then the robot's feedback stops in mid-flood
    robot = ctx.Process(
        target=serve_recording,
        args=(robot_queue,),
        kwargs=dict(
            duration=serve_for,
            controller_egm_port=link.egm_address[1],
            controller_side_port=link.side_address[1],
            comm_timeout=0.5,
            egm_port=0,
            side_port=0,
        ),
    )
    robot.start()
    try:
        link.start()
        t0 = time.perf_counter()
        # The robot's ports are those its feedback came from (paired); the flood goes to them too.
        targets = [link.egm_address, link.side_address, link.robot_address, link.robot_side_address]
        flooder = ctx.Process(target=intruder.flood, args=(targets, FLOOD_SIZE, FLOOD_RATE, FLOOD_S + 1.0, flood_queue))
        flooder.start()
        lost_at = None
        while True:
            try:
                link.exchange(Command(qdot=np.zeros(7)))
            except Exception:
                lost_at = time.perf_counter()
                break
            if time.perf_counter() - t0 > serve_for + 5.0:
                break
        flood_start, flood_end, flooded = flood_queue.get(timeout=20.0)
        server_stats, received, sent = robot_queue.get(timeout=20.0)
    finally:
        link.stop()
        for proc in (robot, flooder):
            proc.join(timeout=10.0)
            if proc.is_alive():
                proc.kill()
    assert lost_at is not None  # the session ended when the robot stopped
    cycles = sorted(sent)
    in_flood = [k for k in cycles[:-1] if flood_start + 0.1 <= sent[k] and sent[k + 1] <= flood_start + FLOOD_S]
    fraction = _on_time_fraction(received, sent, in_flood[0], in_flood[-1])
    before = [k for k in cycles if sent[k] < flood_start]  # the flooder's spawn takes a while: a baseline
    quiet = _on_time_fraction(received, sent, before[0], before[-1]) if len(before) > 50 else float("nan")
    fired = [float(m) for m in re.findall(r"robot feedback overdue by ([0-9.]+) ms", caplog.text)]
    print(
        f"\nflood: {flooded} datagrams of {FLOOD_SIZE} B into 4 ports in {flood_end - flood_start:.1f} s; "
        f"{len(in_flood)} robot cycles in it, {100 * fraction:.1f} % answered on time ({100 * quiet:.1f} % of {len(before)} before it); link refused "
        f"{link.stats.egm_oversize + link.stats.egm_foreign} EGM, {link.stats.side_oversize + link.stats.side_foreign}"
        f" side datagrams; robot overruns {server_stats['overruns']}; feedback watchdog fired {fired} ms late"
    )
    assert flood_end - flood_start >= FLOOD_S
    assert fraction >= 0.95
    # The feedback watchdog fired when the robot stopped, within two cycles of its deadline, in
    # mid-flood (on a loaded 2-core machine a robot cycle late by 3 periods may fire it earlier too).
    assert fired and link.stats.watchdog_silence_fires == len(fired)
    assert fired[-1] <= 2 * 1e3 * PERIOD
    # The flood reached the ports and was refused there, not decoded.
    assert link.stats.egm_foreign + link.stats.egm_oversize > 0.5 * FLOOD_RATE * FLOOD_S
    assert server_stats["sensor_foreign"] + server_stats["sensor_oversize"] > 0.5 * FLOOD_RATE * FLOOD_S


FUZZ_COUNT = 1_000_000
FUZZ_RATE = 30_000.0  # datagrams a second, over the four ports


def test_a_million_fuzzed_datagrams_through_real_sockets_move_nothing():
    """1,000,000 fuzzed datagrams into the four ports of a running session, at 30,000 a second.

    Measured here (2 shared cores, four busy processes): 33 s; about 80 % of the datagrams reach
    their port (the kernel drops the rest when a queue is full), and the session keeps 250 Hz with
    no watchdog fire. At 50,000 a second the receiving Python threads fall behind and the
    genuine feedback drowns in the full queues: the session is lost (to its watchdog and
    feedback_timeout, a safe end). A foreign datagram is refused on its source before it is
    decoded; the decoder itself is fuzzed through the receive handlers in test_fuzz.py.
    """
    config = EgmLinkConfig(egm_port=0, side_port=0, start_timeout=20.0, feedback_timeout=1.0)
    link = EgmRobotInterface(config)
    ctx = multiprocessing.get_context("spawn")
    robot_queue, fuzz_queue = ctx.Queue(), ctx.Queue()
    robot = ctx.Process(
        target=serve_recording,
        args=(robot_queue,),
        kwargs=dict(
            controller_egm_port=link.egm_address[1], controller_side_port=link.side_address[1], comm_timeout=1.0
        ),
    )
    robot.start()
    commands = _commands(50)
    sent_commands = []
    try:
        link.start()
        targets = [link.egm_address, link.side_address, link.robot_address, link.robot_side_address]
        fuzzer = ctx.Process(target=intruder.fuzz, args=(targets, FUZZ_COUNT, FUZZ_RATE, fuzz_queue))
        fuzzer.start()
        k = 0
        while fuzz_queue.empty() and k < 250 * 120:
            qdot = commands[k % len(commands)]
            link.exchange(Command(qdot=qdot, base_twist=np.zeros(3)))
            sent_commands.append(qdot)
            k += 1
        took, sent, send_errors = fuzz_queue.get(timeout=10.0)
        assert link._io_thread.is_alive()  # the receive thread survived all of it
        link.stop()
        server_stats, received, _ = robot_queue.get(timeout=20.0)
    finally:
        link.stop()
        for proc in (robot, fuzzer):
            proc.join(timeout=10.0)
            if proc.is_alive():
                proc.kill()
    s = link.stats
    arrived_link = s.egm_foreign + s.side_foreign
    arrived_robot = server_stats["sensor_foreign"] + server_stats["side_foreign"]
    print(
        f"\nfuzz through sockets: {sent} datagrams sent in {took:.1f} s ({send_errors} not sent); "
        f"refused as foreign: link {arrived_link}, robot {arrived_robot}; {k} control cycles meanwhile, "
        f"link stale {s.egm_stale}, superseded {s.egm_superseded}, watchdog fires {s.watchdog_fires}"
    )
    assert sent + send_errors == FUZZ_COUNT and sent > 0.99 * FUZZ_COUNT
    assert took < 60.0
    assert robot.exitcode == 0 and server_stats["ended_by"] in ("stop_event", "comm_timeout")
    # Nothing the fuzzer sent was used: every datagram that arrived was refused on its source ...
    assert s.egm_received == s.egm_accepted + s.egm_foreign + s.egm_stale
    assert s.egm_malformed == s.egm_invalid == s.egm_oversize == s.side_malformed == s.side_oversize == 0
    assert server_stats["sensor_malformed"] == server_stats["sensor_invalid"] == 0
    assert arrived_link > 0.5 * sent / 2 and arrived_robot > 0.5 * sent / 2
    # ... and the arm moved only as commanded: every reference it took is one the controller sent.
    genuine = np.vstack([commands, np.zeros(7)])
    for _, qdot in received:
        assert np.min(np.max(np.abs(genuine - qdot), axis=1)) < 1e-12
