import dataclasses
import functools
import os
import pathlib
import typing

import pytest
import yaml

from mobitasc.experiments.scenario import (
    Scenario,
    ScenarioError,
    load_scenario,
    save_scenario,
    to_dict,
)
from mobitasc.settings_file import MAX_SETTINGS_BYTES


def test_defaults_file_and_overrides_layer_in_order(tmp_path):
    default = load_scenario()
    assert default.sim.camera.delay_range == (0.2, 0.2) and default.sim.scene.cans.count == 3
    path = tmp_path / "mine.yaml"
    path.write_text("sim:\n  camera:\n    rate: 5.0\nstrategy:\n  search_speed_z: 0.02\n")
    scenario = load_scenario(path, ["camera.delay=0.3", "strategy.search_speed_z=0.015", "estimator.q_ba=1e-6"], seed=7)
    assert scenario.sim.camera.rate == 5.0 and scenario.sim.camera.delay_range == (0.3, 0.3)
    assert scenario.strategy.search_speed_z == 0.015 and scenario.estimator.q_ba == 1e-6 and scenario.seed == 7
    assert scenario.sim.scene.cans.count == 3  # from the shipped defaults, untouched by the file
    saved = tmp_path / "saved.yaml"
    save_scenario(scenario, saved)
    assert load_scenario(saved) == scenario


@pytest.mark.parametrize(
    "override,message",
    [
        ("camera.dely=0.3", "sim.camera.dely: unknown key 'dely' under sim.camera"),
        (
            "strategy.search_speed_z=5",
            "strategy.search_speed_z: 5.0 is not allowed; expected a number in [0.002, 0.1] m/s",
        ),
        (
            "strategy.manipulability_gain=-1",
            "strategy.manipulability_gain: -1.0 is not allowed; expected a number in [0, 10] rad^2/s",
        ),
        ("sim.camera.rate=fast", "sim.camera.rate: expected a number, got 'fast'"),
        ("estimator_method=kalman", "estimator_method: 'kalman' is not one of"),
        (  # one spelling per method, as in mobitasc estimate --method and the experiment's --methods
            "estimator_method=apply-as-current",
            "estimator_method: 'apply-as-current' is not one of replay, al1, apply_as_current, ignore_camera, oracle",
        ),
        ("cans=3", "sim.scene.cans: is a section"),
        ("sim.imu.rate=0", "sim.imu.rate: 0.0 is not allowed; expected a number in"),
        ("seed", "--set 'seed': expected key.path=value"),
    ],
)
def test_bad_values_name_the_key(override, message):
    with pytest.raises(ScenarioError) as error:
        load_scenario(overrides=[override])
    assert message in str(error.value)


def test_print_config_lists_every_key_with_its_value_and_range(capsys):
    from mobitasc.experiments.episode import main
    from mobitasc.experiments.scenario import to_dict

    assert main(["--print-config", "--set", "cans.count=2", "--seed", "5"]) == 0
    printed = yaml.safe_load(capsys.readouterr().out)  # the notes are YAML comments
    scenario = load_scenario(overrides=["cans.count=2"], seed=5)

    def flat(tree, prefix=""):
        for key, value in tree.items():
            if isinstance(value, dict):
                yield from flat(value, f"{prefix}{key}.")
            else:
                yield f"{prefix}{key}", value

    assert printed == dict(flat(to_dict(scenario)))
    assert printed["sim.scene.cans.count"] == 2 and printed["seed"] == 5


@pytest.mark.parametrize(
    "override,message",
    [
        ("camera.rate={a: 1}", "sim.camera.rate: expected a number, got {'a': 1}"),
        ("sim.path={a: 1}", "sim.path: expected a string, got {'a': 1}"),
        ("camera.rate=[1, 2]", "sim.camera.rate: expected a number, got [1, 2]"),
        ("camera.delay_range=5", "sim.camera.delay_range: expected a list, got 5"),
        ("sim.camera=[1]", "sim.camera: is a section"),
        ("wheel.counts_per_rev=1.5", "sim.wheel.counts_per_rev: expected an integer, got 1.5"),
        ("wheel.counts_per_rev=2e7", "sim.wheel.counts_per_rev: 20000000 is not allowed; expected a whole number"),
        ("camera.rate=[", "camera.rate: cannot read value '[': line 1, column 2: expected the node content"),
        (
            "camera.rate={a: 1, a: 2}",
            "camera.rate: cannot read value '{a: 1, a: 2}': line 1, column 8: duplicate key 'a'",
        ),
    ],
)
def test_wrong_typed_values_name_the_key_on_one_line(override, message):
    with pytest.raises(ScenarioError) as error:
        load_scenario(overrides=[override])
    assert message in str(error.value) and "\n" not in str(error.value)


@pytest.mark.parametrize("text", ["1e7", "1.0e7", "10000000", "1E+7"])
def test_counts_per_rev_takes_ten_million_written_any_way(text, tmp_path):
    assert load_scenario(overrides=[f"wheel.counts_per_rev={text}"]).sim.wheel.counts_per_rev == 10_000_000
    path = tmp_path / "encoders.yaml"
    path.write_text(f"sim:\n  wheel:\n    steer_counts_per_rev: {text}\n")
    steer = load_scenario(path).sim.wheel.steer_counts_per_rev
    assert steer == 10_000_000 and type(steer) is int


def test_every_integer_field_takes_a_whole_float():
    def integer_keys(cls, prefix=""):
        for name, hint in typing.get_type_hints(cls).items():
            if dataclasses.is_dataclass(hint):
                yield from integer_keys(hint, f"{prefix}{name}.")
            elif hint is int:
                yield f"{prefix}{name}"

    keys = list(integer_keys(Scenario))
    assert {"seed", "sim.wheel.counts_per_rev", "sim.scene.cans.count"} <= set(keys)
    default = to_dict(load_scenario())
    for key in keys:
        value = functools.reduce(lambda node, part: node[part], key.split("."), default)
        written = f"{float(value):e}"  # e.g. 3.000000e+00
        loaded = to_dict(load_scenario(overrides=[f"{key}={written}"]))
        assert functools.reduce(lambda node, part: node[part], key.split("."), loaded) == value, key


def test_a_file_written_in_yaml_1_1_style_still_reads_the_same(tmp_path):
    path = tmp_path / "old.yaml"
    path.write_text("estimator:\n  q_ba: 1.0e-06\nsim:\n  camera:\n    rate: 5\n    position_noise: 3.0e-3\n")
    scenario = load_scenario(path)
    assert scenario.estimator.q_ba == 1e-6 and scenario.sim.camera.rate == 5.0
    assert scenario.sim.camera.position_noise == 0.003


@pytest.mark.parametrize(
    "text,message",
    [
        ("seed: 1\nseed: 2\n", "line 2, column 1: duplicate key 'seed' (first at line 1)"),
        (
            "sim:\n  camera:\n    rate: 5.0\n  imu:\n    rate: 100\n  camera:\n    rate: 6\n",
            "line 6, column 3: duplicate key 'camera' (first at line 2)",
        ),
        (
            "sim:\n  camera: {rate: 5, dropout: 0, rate: 6}\n",
            "line 2, column 33: duplicate key 'rate' (first at line 2)",
        ),
    ],
)
def test_a_duplicate_key_at_any_depth_names_file_line_and_key(text, message, tmp_path):
    path = tmp_path / "twice.yaml"
    path.write_text(text)
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    assert str(error.value) == f"scenario file {str(path)!r}: not valid YAML: {message}"


def test_a_merge_key_overridden_beside_it_is_no_duplicate(tmp_path):
    path = tmp_path / "merged.yaml"
    path.write_text("sim:\n  camera: &cam {rate: 5.0, dropout: 0.1}\n  imu:\n    <<: {rate: 100}\n    rate: 200\n")
    assert load_scenario(path).sim.imu.rate == 200.0


def test_non_utf8_file_names_the_byte_offset_and_line(tmp_path):
    path = tmp_path / "latin1.yaml"
    path.write_bytes("sim:\n  camera:\n    rate: 5 # caf\xe9\n".encode("latin-1"))
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    offset = path.read_bytes().index(b"\xe9")
    assert str(error.value) == (
        f"scenario file {str(path)!r}: not UTF-8 text: byte 0xe9 at byte offset {offset} (line 3)"
    )


def _fifo(tmp_path):
    os.mkfifo(tmp_path / "pipe")
    return tmp_path / "pipe"


@pytest.mark.parametrize(
    "make,message",
    [
        (lambda tmp: tmp / "missing.yaml", "No such file or directory"),
        (lambda tmp: tmp, "is a directory; expected a YAML file"),
        (_fifo, "not a regular file"),
        (lambda tmp: pathlib.Path("/dev/zero"), "not a regular file"),
        (lambda tmp: pathlib.Path("/proc/self/mem"), "Input/output error"),  # unreadable, even by root
        (lambda tmp: _write(tmp / "big.yaml", b"#" * (MAX_SETTINGS_BYTES + 1)), "bytes; a settings file has at most"),
    ],
)
def test_unusable_scenario_paths_are_named(make, message, tmp_path):
    path = make(tmp_path)
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    assert str(error.value).startswith(f"scenario file {str(path)!r}: ") and message in str(error.value)


@pytest.mark.skipif(os.geteuid() == 0, reason="root reads a file whatever its mode")
def test_a_file_without_read_permission_is_named(tmp_path):
    path = _write(tmp_path / "locked.yaml", b"seed: 1\n")
    path.chmod(0)
    with pytest.raises(ScenarioError, match="Permission denied"):
        load_scenario(path)


def _write(path, data: bytes):
    path.write_bytes(data)
    return path


def test_an_unknown_key_in_a_file_names_the_file_and_the_key(tmp_path):
    path = tmp_path / "typo.yaml"
    path.write_text("sim:\n  camera:\n    rat: 5\n")
    with pytest.raises(ScenarioError) as error:
        load_scenario(path)
    assert str(error.value).startswith(f"scenario file {str(path)!r}: sim.camera.rat: unknown key; allowed here: rate")
