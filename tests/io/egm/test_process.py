"""EgmRobotProcess: a robot in a spawned process behind EGM, its result at the end, its failures."""

import os
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from mobitasc.interface import Command
from mobitasc.io.egm.process import EgmRobotProcess, RobotProcessError
from tests.io.egm import intruder
from tests.io.egm.fakes import KinematicArm

pytestmark = pytest.mark.episode  # a robot process behind the link, in real time


class CountingArm(KinematicArm):
    def result(self) -> dict:
        return {"applied": len(self.applied), "stopped": self.stopped}


def make_counting_arm() -> CountingArm:
    return CountingArm()


def make_nothing():
    raise ValueError("no robot here")


def test_a_session_and_the_robot_sides_result():
    robot = EgmRobotProcess(make_counting_arm, start_timeout=20.0, feedback_timeout=1.0)
    # A forged feedback queued before the robot's first: unpinned, it would pair the link with
    # its sender; pinned to the robot's ports, it is refused.
    spoofer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    spoofer.sendto(intruder.spoofed_datagrams(1, 0.0)["link_egm"], robot.link.egm_address)
    spoofer.close()
    try:
        feedback = robot.start()
        assert not np.allclose(feedback.q, intruder.FAKE_Q)
        assert robot.robot_egm_address[0] == "127.0.0.1" and robot.robot_egm_address[1] > 0
        assert robot.link.robot_address == robot.robot_egm_address
        assert robot.link.robot_side_address == robot.robot_side_address
        for _ in range(50):
            feedback = robot.exchange(Command(qdot=np.full(7, 0.1)))
    finally:
        ending = robot.finish()
    assert feedback.time > 0.0 and len(feedback.q) == 7
    assert ending.error is None and ending.exitcode == 0
    assert ending.server_stats["ended_by"] == "stop_event"
    assert ending.result["stopped"] and ending.result["applied"] >= 50
    assert ending.link_stats.egm_accepted >= 51
    assert ending.link_stats.egm_foreign == 1
    assert robot.finish() is ending  # idempotent


def test_a_robot_that_cannot_be_built_fails_the_start_with_its_error():
    robot = EgmRobotProcess(make_nothing)
    with pytest.raises(RobotProcessError, match="failed before the start: ValueError: no robot here"):
        robot.start()
    ending = robot.finish()
    assert "ValueError: no robot here" in ending.error and ending.result is None
    assert ending.exitcode == 0 and ending.server_stats is None


def test_bad_timeouts_are_named():
    with pytest.raises(ValueError, match="EgmRobotProcess.result_timeout = 0 must be a positive number"):
        EgmRobotProcess(make_counting_arm, result_timeout=0)


def _children(pid: int) -> list[int]:
    """The processes whose parent is ``pid``, from /proc."""
    found = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = open(f"/proc/{entry}/stat").read()
            except OSError:
                continue
            if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                found.append(int(entry))
    return found


def _alive(pid: int) -> bool:
    try:
        state = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_the_robot_process_dies_with_a_killed_run(tmp_path):
    run = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "mobitasc.cli",
            "run",
            "--link",
            "egm",
            "--set",
            "cans.count=1",
            "--out",
            str(tmp_path / "run"),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60
        robots = []
        while not robots and time.monotonic() < deadline:
            robots = _children(run.pid)
            time.sleep(0.2)
        assert robots, "the run spawned no robot process"
        time.sleep(2.0)  # the session under way
        run.send_signal(signal.SIGKILL)
        run.wait(timeout=10)
        deadline = time.monotonic() + 5
        while any(_alive(pid) for pid in robots) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(pid) for pid in robots)
    finally:
        if run.poll() is None:
            run.kill()
