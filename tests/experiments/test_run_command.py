"""`mobitasc run`'s exit codes and Ctrl-C: the run ends cleanly, its log and metrics written."""

import json
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from mobitasc import cli
from mobitasc.experiments import episode
from mobitasc.experiments.exit_codes import episode_exit_code
from tests.signals import default_sigint

ONE_CAN = ["--set", "cans.count=1", "--set", "time_limit=40"]


@pytest.mark.parametrize(
    "outcome,success,code",
    [
        ("ok", True, 0),
        ("ok", False, 1),  # the controller finished, but the truth has a can off the plate
        ("time limit", False, 1),
        ("timeout in pick_approach after 2.0 s", False, 1),  # a safe hold
        ("crash: RuntimeError: strategy fault", False, 1),
        ("link lost: no fresh EgmRobot within 0.5 s", False, 3),
        ("link lost: the robot process exited with code -9 before its result", False, 3),
        ("interrupted", False, 130),
        ("interrupted (robot side: KeyboardInterrupt)", False, 130),
    ],
)
def test_each_outcome_has_its_exit_code(outcome, success, code):
    assert episode_exit_code({"outcome": outcome, "success": success}) == code


@pytest.mark.episode
def test_every_can_placed_exits_0(tmp_path, capsys):
    assert cli.main(["run", *ONE_CAN, "--out", str(tmp_path), "-q"]) == 0
    assert json.loads((tmp_path / "metrics.json").read_text())["success"]
    assert capsys.readouterr() == ("", "")  # -q: nothing


@pytest.mark.episode
def test_an_interrupt_in_the_loop_writes_what_ran_and_exits_130(tmp_path, monkeypatch, capsys):
    decide, calls = episode.Skill.decide, []

    def interrupted(self, feedback, base):
        calls.append(1)
        if len(calls) > 300:
            raise KeyboardInterrupt
        return decide(self, feedback, base)

    monkeypatch.setattr(episode.Skill, "decide", interrupted)
    assert cli.main(["run", *ONE_CAN, "--out", str(tmp_path)]) == 130
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["outcome"] == "interrupted" and metrics["aborted"] and not metrics["success"]
    assert len(np.genfromtxt(tmp_path / "log.csv", delimiter=",", names=True)) == 300
    assert "outcome: interrupted" in capsys.readouterr().out


@pytest.mark.episode
def test_ctrl_c_ends_a_running_command_with_its_metrics_and_exit_130(tmp_path):
    command = [sys.executable, "-m", "mobitasc", "run", *ONE_CAN, "--out", str(tmp_path), "-v"]
    process = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint
    )
    lines = []
    reader = threading.Thread(target=lambda: lines.extend(process.stderr), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 240  # the import and the first cycles' compilation on a loaded machine
        while time.monotonic() < deadline and process.poll() is None:
            if any("can 0: pick_descend" in line for line in lines):  # cycling for 2 s simulated
                break
            time.sleep(0.02)
        process.send_signal(signal.SIGINT)
        out, _ = process.communicate(timeout=60)
    finally:
        process.kill()
    reader.join(timeout=5)
    assert process.returncode == 130, lines
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["outcome"] == "interrupted" and metrics["aborted"]
    assert 2.0 < metrics["sim_time_s"] < 40.0  # ended where it was, before the can was placed
    log = np.genfromtxt(tmp_path / "log.csv", delimiter=",", names=True)
    # A row per cycle that ran (the interrupted one may have stepped the simulator), its truth joined.
    assert abs(len(log) - metrics["sim_time_s"] / 0.004) <= 1 and not np.isnan(log["true_fz"]).any()
    assert "outcome: interrupted" in out and not any("Traceback" in line for line in lines)
