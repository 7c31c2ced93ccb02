"""A third process on the same host that sends to the EGM link's ports (spawned by the tests).

Each function is a ``multiprocessing`` target: it sends from its own socket (so from a port that
neither end of the session uses) and puts what it sent in ``queue``.
"""

from __future__ import annotations

import socket
import time

import numpy as np

from mobitasc.interface import Measurement
from mobitasc.io.egm import codec as egm
from mobitasc.io.egm import side_channel as sc
from mobitasc.io.egm.mapping import joints_to_egm

FAKE_Q = np.deg2rad([10.0, 20.0, 30.0, 40.0, 50.0, 60.0, 70.0])  # far from any pose the session visits
FAKE_QDOT = np.full(7, 0.5)  # rad/s, well inside the speed limits: only the source gives it away
FAKE_CAMERA = np.array([9.0, 9.0, 9.0])  # a base pose nowhere near the robot's


def spoofed_datagrams(seqno: int, t: float) -> dict[str, bytes]:
    """Well-formed datagrams of every kind, as each end's peer would send them."""
    joints, external = joints_to_egm(FAKE_Q)
    robot = egm.EgmRobot(
        header=egm.EgmHeader(seqno=seqno, tm=int(1e3 * t), mtype=egm.MessageType.MSGTYPE_DATA),
        feedBack=egm.EgmFeedBack(
            joints=egm.EgmJoints(joints), externalJoints=egm.EgmJoints(external), time=egm.EgmClock.from_seconds(t)
        ),
    )
    speed_joints, speed_external = joints_to_egm(FAKE_QDOT)
    sensor = egm.EgmSensor(
        header=egm.EgmHeader(seqno=seqno, tm=0, mtype=egm.MessageType.MSGTYPE_CORRECTION),
        speedRef=egm.EgmSpeedRef(joints=egm.EgmJoints(speed_joints), externalJoints=egm.EgmJoints(speed_external)),
    )
    camera = sc.SideFeedback(seqno=seqno, measurements=(Measurement("camera", t, t, FAKE_CAMERA),))
    command = sc.SideCommand(seqno=seqno, base_twist=np.array([0.5, 0.5, 0.5]), gripper_on=True)
    return {
        "link_egm": robot.encode(),
        "link_side": camera.encode(),
        "robot_egm": sensor.encode(),
        "robot_side": command.encode(),
    }


def spoof(targets: dict[str, tuple[str, int]], count: int, rate: float, queue) -> None:
    """Send ``count`` rounds of spoofed datagrams (one of each kind to its target) at ``rate`` Hz.

    Sequence numbers run ahead of any genuine stream (from 100 on, one step a round, inside every
    window), so only the source port can give them away.
    """
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sent = dict.fromkeys(targets, 0)
    start = time.perf_counter()
    for i in range(count):
        for name, data in spoofed_datagrams(100 + i, 0.004 * (100 + i)).items():
            sock.sendto(data, targets[name])
            sent[name] += 1
        while time.perf_counter() < start + (i + 1) / rate:
            time.sleep(0.0002)
    port = sock.getsockname()[1]
    sock.close()
    queue.put((port, sent))


def flood(targets: list[tuple[str, int]], size: int, rate: float, duration: float, queue) -> None:
    """Send ``size``-byte random datagrams to every target, ``rate`` a second each, for ``duration`` s."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
    sock.bind(("127.0.0.1", 0))
    payload = np.random.default_rng(7).bytes(size)
    sent = 0
    start = time.perf_counter()
    rounds = round(rate * duration)
    for i in range(rounds):
        for target in targets:
            sock.sendto(payload, target)
            sent += 1
        while time.perf_counter() < start + (i + 1) / rate:
            time.sleep(0.0005)
    queue.put((start, time.perf_counter(), sent))
    sock.close()


def fuzz_pool(rng: np.random.Generator, size: int) -> list[bytes]:
    """Datagrams to fuzz with: mutations of valid messages of every kind, and random payloads up to 64 KB."""
    valid = [data for i in range(32) for data in spoofed_datagrams(100 + i, 0.004 * i).values()]
    pool = []
    for _ in range(size):
        base = bytearray(valid[rng.integers(len(valid))])
        kind = rng.integers(4)
        if kind == 0:  # truncated
            pool.append(bytes(base[: rng.integers(len(base))]))
        elif kind == 1:  # bytes overwritten
            for i in rng.integers(0, len(base), rng.integers(1, 6)):
                base[i] = rng.integers(256)
            pool.append(bytes(base))
        elif kind == 2:  # unchanged: well-formed, in sequence, from the wrong port
            pool.append(bytes(base))
        else:  # random, up to the largest UDP payload
            pool.append(rng.bytes(int(rng.choice([rng.integers(0, 2048), rng.integers(0, 65508)]))))
    return pool


def fuzz(targets: list[tuple[str, int]], count: int, rate: float, queue) -> None:
    """Send ``count`` datagrams from a pool of fuzzed ones, round robin over ``targets``, at ``rate`` a second."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, 4 << 20)
    sock.bind(("127.0.0.1", 0))
    pool = fuzz_pool(np.random.default_rng(16), 4096)
    start = time.perf_counter()
    sent = send_errors = 0
    batch = 1000
    for first in range(0, count, batch):
        for i in range(first, min(first + batch, count)):
            try:
                sock.sendto(pool[i % len(pool)], targets[i % len(targets)])
                sent += 1
            except OSError:  # a full send buffer: the datagram is lost, as on a busy host
                send_errors += 1
        while time.perf_counter() < start + (first + batch) / rate:
            time.sleep(0.0005)
    queue.put((time.perf_counter() - start, sent, send_errors))
    sock.close()
