import json
import subprocess
import sys

import pytest

from mobitasc import cli


def test_demo_writes_metrics_figure_and_log(tmp_path, capsys):
    assert cli.main(["demo", "--out", str(tmp_path), "--duration", "4"]) == 0
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["tcp_error_max_mm"] < 1.0
    assert (tmp_path / "tracking.png").stat().st_size > 10_000
    assert len((tmp_path / "log.csv").read_text().splitlines()) == 1 + 1000
    assert "tcp_error_rms_mm" in capsys.readouterr().out


def test_unknown_command_and_bad_value_are_reported(capsys):
    assert cli.main(["fly"]) == 2
    assert "unknown command 'fly'" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["demo", "--dt", "0.5"])
    assert exit_info.value.code == 2
    captured = capsys.readouterr()
    assert "dt: 0.5 must be in (0, 0.02] s" in " ".join((captured.out + captured.err).split())


def test_console_script_help():
    result = subprocess.run(
        [sys.executable, "-m", "mobitasc.cli", "--help"], capture_output=True, text=True, check=True
    )
    assert "run" in result.stdout
