"""The commands' stderr: prefixed, counted warnings, the verbosity, the compile notice, the progress line."""

import io
import logging
import os
import subprocess
import sys
import time

import numpy as np
import pytest
from numba import njit

from mobitasc.experiments.console import Console, command_console
from mobitasc.experiments.progress import ProgressLine
from mobitasc.jit import compile_notice
from mobitasc.loop import CycleRecord

LINK_LOG = logging.getLogger("mobitasc.io.egm.link")
STATE_LOG = logging.getLogger("mobitasc.strategy.pick_place")


def _log_a_run():
    STATE_LOG.info("t=%.3f can %d: %s", 2.0, 0, "pick_descend")
    for i in range(21):  # as the EGM run on a loaded machine
        LINK_LOG.warning("%s by %.2f ms: sending zero velocity", "control loop missed its deadline", 1.0 + 0.37 * i)
    LINK_LOG.warning("EGM send failed: %s", "[Errno 111] Connection refused")


def test_a_repeated_warning_is_shown_once_prefixed_and_counted(capsys):
    with command_console("mobitasc run") as console:
        _log_a_run()
        assert console.warnings == 22
    lines = capsys.readouterr().err.splitlines()
    assert lines == [
        "mobitasc run: warning: control loop missed its deadline by 1.00 ms: sending zero velocity",
        "mobitasc run: warning: EGM send failed: [Errno 111] Connection refused",
        "mobitasc run: warning: 20 more like 'control loop missed its deadline by 1.00 ms: sending zero velocity' (21 in all)",
    ]


def test_verbose_adds_the_state_transitions_and_quiet_prints_nothing(capsys):
    with command_console("mobitasc run", verbose=True):
        _log_a_run()
    lines = capsys.readouterr().err.splitlines()
    assert lines[0] == "mobitasc run: t=2.000 can 0: pick_descend" and len(lines) == 4
    with command_console("mobitasc run", quiet=True):
        _log_a_run()
    assert capsys.readouterr().err == ""
    # The library's logger is left as it was found: nothing is printed outside a command.
    assert not logging.getLogger("mobitasc").handlers and logging.getLogger("mobitasc").level == logging.NOTSET


def test_the_compile_notice_comes_once_when_numba_compiles_and_not_from_the_cache():
    told = []

    def twice(x):
        return 2 * x

    kernel = njit(cache=False)(twice)
    with compile_notice(lambda: told.append(1)):
        kernel(1)  # compiles
        kernel(1.5)  # compiles a second signature
        kernel(2)  # compiled already
    assert told == [1]
    with compile_notice(lambda: told.append(2)):
        kernel(3)
    assert told == [1]


def _record(t, phase, paper_state, can):
    zeros = np.zeros(3)
    return CycleRecord(t, phase, paper_state, can, zeros, zeros, zeros, zeros, zeros, None, False, "running")


def _live_console():
    return Console("mobitasc run", io.StringIO(), live=True)


def test_the_progress_line_shows_time_state_can_and_the_cans_placed():
    console = _live_console()
    progress = ProgressLine(console, time_limit=120.0, cans=3, rate=1e9)  # every look at the clock draws
    steps = [("transport", 2, 0), ("release", 6, 0), ("retract", 6, 0), ("return", 1, 1), ("release", 6, 1)]
    for i, (phase, paper_state, can) in enumerate(steps):
        progress.cycle(_record(10.0 * i, phase, paper_state, can), None)
    assert progress.text(41.25) == "mobitasc run: t  41.2 of 120 s  release       can 1  placed 2/3"
    assert console.stream.getvalue().endswith("\r\033[Kmobitasc run: t  40.0 of 120 s  release       can 1  placed 2/3")


def test_the_progress_line_is_drawn_at_most_ten_times_a_second_and_costs_little():
    console = _live_console()
    progress = ProgressLine(console, time_limit=120.0, cans=3)
    records = [_record(0.004 * i, "transport", 2, 0) for i in range(25_000)]  # 100 s simulated
    start = time.perf_counter()
    for record in records:
        progress.cycle(record, None)
    wall = time.perf_counter() - start
    draws = console.stream.getvalue().count("\r")
    assert 1 <= draws <= 10 * wall + 1
    assert wall / len(records) < 20e-6  # s per cycle; a simulated control cycle takes over 500 us


def test_off_a_terminal_the_status_line_is_not_drawn_and_lines_are_plain():
    console = Console("mobitasc run", io.StringIO(), live=False)
    console.status("t 1.0")
    console.line("warning: x")
    assert console.stream.getvalue() == "mobitasc run: warning: x\n"
    console = _live_console()
    console.status("t 1.0")
    console.line("warning: x")  # above the status line, which is drawn again below it
    assert console.stream.getvalue() == "\r\033[Kt 1.0\r\033[Kmobitasc run: warning: x\nt 1.0"


@pytest.mark.episode
def test_a_command_says_when_it_compiles_the_kernels_and_only_then(tmp_path):
    # An empty numba cache of its own: a fresh install's first run.
    environment = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    notices = []
    for out in ("first", "second"):
        command = [sys.executable, "-m", "mobitasc", "demo", "--duration", "3", "--out", str(tmp_path / out)]
        result = subprocess.run(command, capture_output=True, text=True, env=environment, check=True)
        notices.append(result.stderr.splitlines())
    assert notices == [["mobitasc demo: compiling kernels (first run only)"], []]


def test_quiet_draws_no_status_line_even_on_a_terminal(monkeypatch):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    with command_console("mobitasc run") as console:
        assert console.live
    with command_console("mobitasc run", quiet=True) as console:
        assert not console.live
