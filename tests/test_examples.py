"""Every script in examples/ runs and does what it prints."""

import pathlib
import re
import subprocess
import sys

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


def run(name: str) -> str:
    done = subprocess.run([sys.executable, str(EXAMPLES / name)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_every_example_is_tested():
    assert {path.name for path in EXAMPLES.glob("*.py")} == {"task_in_a_few_lines.py", "closed_loop.py"}


def test_the_task_holds_the_tcp_over_the_moving_base_and_a_force_constraint_presses():
    out = run("task_in_a_few_lines.py")
    error_mm = float(re.search(r"largest error ([0-9.]+) mm", out).group(1))
    assert error_mm < 0.5  # the feed-forward: 0.2 m of base motion leave the TCP where it was
    assert float(re.search(r"reference: ([-+0-9.]+) m/s", out).group(1)) < 0.0


@pytest.mark.episode
def test_the_closed_loop_holds_the_tcp_over_the_estimated_base_within_5_mm():
    out = run("closed_loop.py")
    assert float(re.search(r"max ([0-9.]+) mm", out).group(1)) < 5.0
