import pytest
import yaml

from mobitasc.experiments.scenario import ScenarioError, load_scenario, save_scenario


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
