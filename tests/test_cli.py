import itertools
import json
import pathlib
import subprocess
import sys
import tomllib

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


def _bad_scenarios(tmp_path):
    """(name, path, what the message must say) for each kind of unusable scenario file."""
    tmp_path.joinpath("folder").mkdir()
    tmp_path.joinpath("latin1.yaml").write_bytes(b"seed: 1 # caf\xe9\n")
    tmp_path.joinpath("twice.yaml").write_text("sim:\n  camera:\n    rate: 5\n    rate: 6\n")
    return {
        "missing": (tmp_path / "missing.yaml", "No such file or directory"),
        "directory": (tmp_path / "folder", "is a directory"),
        "unreadable": (pathlib.Path("/proc/self/mem"), "Input/output error"),
        "non-utf8": (tmp_path / "latin1.yaml", "not UTF-8 text: byte 0xe9 at byte offset 13 (line 1)"),
        "duplicate": (tmp_path / "twice.yaml", "line 4, column 5: duplicate key 'rate' (first at line 3)"),
    }


COMMAND_LINES = {
    "run": lambda scenario, out: ["run", str(scenario), "--out", str(out)],
    "campaign": lambda scenario, out: ["campaign", str(scenario), "--episodes", "1", "--out", str(out)],
    "experiment": lambda scenario, out: ["experiment", "estimation", str(scenario), "--out", str(out)],
}


def _one_line_error(capsys, argv) -> str:
    assert cli.main(argv) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1, lines
    return lines[0]


@pytest.mark.parametrize("command", COMMAND_LINES)
@pytest.mark.parametrize("kind", ["missing", "directory", "unreadable", "non-utf8", "duplicate"])
def test_an_unusable_scenario_file_is_one_line_naming_it(command, kind, tmp_path, capsys):
    path, message = _bad_scenarios(tmp_path)[kind]
    line = _one_line_error(capsys, COMMAND_LINES[command](path, tmp_path / "out"))
    assert f"scenario file {str(path)!r}" in line and message in line
    assert not (tmp_path / "out").exists()  # refused before anything was written


@pytest.mark.parametrize("command", COMMAND_LINES)
@pytest.mark.parametrize(
    "override,message",
    [
        ("camera.rate={a: 1}", "sim.camera.rate: expected a number, got {'a': 1}"),
        ("cans.count=[2]", "sim.scene.cans.count: expected an integer, got [2]"),
        ("sim.camera=5", "sim.camera: is a section"),
        ("camera.rate=[", "camera.rate: cannot read value '[': line 1, column 2"),
    ],
)
def test_a_wrong_typed_override_is_one_line_naming_the_key(command, override, message, tmp_path, capsys):
    argv = [arg for arg in COMMAND_LINES[command]("x", tmp_path / "out") if arg != "x"]
    line = _one_line_error(capsys, [*argv, "--set", override])
    assert message in line


def test_estimate_names_the_file_it_cannot_use(tmp_path, capsys):
    log = tmp_path / "log.csv"
    log.write_text("sensor,t_capture,t_arrival,a,b,c\nimu,0.0,0.0,0,0,0\ncamera,0.0,0.01,0,0,0\n")
    tmp_path.joinpath("latin1.csv").write_bytes(b"sensor,t_capture,t_arrival,a,b,c\ncaf\xe9\n")
    tmp_path.joinpath("latin1.yaml").write_bytes(b"q_ba: 1 # caf\xe9\n")
    latin1 = str(tmp_path / "latin1.csv")
    cases = [
        ([latin1, "--out", str(tmp_path / "e.csv")], f"{latin1}:2: not UTF-8 text"),
        (
            [str(log), "--out", str(tmp_path / "e.csv"), "--config", str(tmp_path / "latin1.yaml")],
            f"estimator config '{tmp_path / 'latin1.yaml'}': not UTF-8 text",
        ),
        ([str(log), "--out", str(tmp_path)], f"--out '{tmp_path}': is a directory"),
        ([str(log), "--out", str(log / "e.csv")], f"--out '{log / 'e.csv'}': Not a directory"),
    ]
    for argv, message in cases:
        line = _one_line_error(capsys, ["estimate", *argv])
        assert line.startswith(f"mobitasc estimate: {message}"), line


def test_experiment_names_an_out_it_cannot_write(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("mine\n")
    line = _one_line_error(capsys, ["experiment", "estimation", "--out", str(blocker / "run")])
    assert f"out {str(blocker / 'run')!r}: cannot write there: Not a directory" in line
    assert blocker.read_text() == "mine\n"


def test_version_is_the_packages_and_python_m_mobitasc_runs_the_command():
    version = tomllib.loads((pathlib.Path(__file__).parents[1] / "pyproject.toml").read_text())["project"]["version"]
    for command in (["-m", "mobitasc", "--version"], ["-m", "mobitasc.cli", "--version"]):
        result = subprocess.run([sys.executable, *command], capture_output=True, text=True, check=True)
        assert result.stdout == f"mobitasc {version}\n"
    result = subprocess.run([sys.executable, "-m", "mobitasc", "fly"], capture_output=True, text=True)
    assert result.returncode == 2 and "unknown command 'fly'" in result.stderr


def _help(capsys, argv) -> str:
    with pytest.raises(SystemExit) as exit_info:
        cli.main([*argv, "--help"])
    assert exit_info.value.code == 0
    return " ".join(capsys.readouterr().out.replace("│", " ").split())  # tyro's boxes, unwrapped


@pytest.mark.parametrize("command", ["run", "demo", "estimate", "experiment estimation", "campaign"])
def test_every_commands_help_names_it_and_says_nothing_twice(command, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    text = _help(capsys, command.split())
    assert text.startswith(f"usage: mobitasc {command} [-h] [OPTIONS]")
    assert "(repeatable) (repeatable)" not in text and "{None}" not in text
    assert "-q, --quiet" in text and ("-v, --verbose" in text or command == "estimate")
    words = text.split()  # but the metavars (upper case) of a tuple: FLOAT FLOAT FLOAT
    assert not [a for a, b in itertools.pairwise(words) if a.lower() == b.lower() and a.isalpha() and not a.isupper()]


@pytest.mark.parametrize("command", ["run", "experiment estimation", "campaign"])
def test_the_scenario_and_set_are_the_same_in_every_command(command, capsys, monkeypatch):
    monkeypatch.setenv("COLUMNS", "200")
    text = _help(capsys, command.split())
    assert text.startswith(f"usage: mobitasc {command} [-h] [OPTIONS] [SCENARIO.yaml]")
    assert "--set KEY.PATH=VALUE Override a scenario value, e.g. --set camera.delay=0.3;" in text
    assert "(repeatable)" in text


def test_experiment_without_a_name_says_which_there_are(capsys):
    assert cli.main(["experiment"]) == 2
    assert capsys.readouterr().err == (
        "mobitasc experiment: name the experiment to run; usage: mobitasc experiment NAME [ARGS...]; NAME: estimation\n"
    )
    assert cli.main(["experiment", "--help"]) == 0
    assert "NAME: estimation" in capsys.readouterr().out
    assert "exit codes: 0 done" in (cli.main([]), capsys.readouterr().out)[1]
