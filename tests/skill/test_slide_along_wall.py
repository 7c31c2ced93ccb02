"""The second shipped skill, in the MuJoCo world: the can slid along the wall y = 0 to x = 0.18 m,
pressed against it by force, left standing there (judged on the simulator's truth)."""

import pytest

from mobitasc.experiments.episode import run_episode
from mobitasc.experiments.scenario import load_scenario


@pytest.mark.episode
def test_the_can_is_slid_along_the_wall_to_its_target(tmp_path):
    scenario = load_scenario(overrides=["skill=slide_along_wall", "time_limit=40"], seed=3)
    metrics = run_episode(scenario, tmp_path)
    assert metrics["skill"] == "slide_along_wall" and metrics["outcome"] == "ok"
    assert metrics["cans_total"] == 1 and metrics["success"]
    (can,) = metrics["cans"]
    # placed: upright on the plate, touching the wall y = 0, its centre within 15 mm of x = 0.18 m
    assert can["placed"] and can["placement_error_mm"] < 15.0
    assert can["force_rms_error_n"] < 1.0  # the wall force against its 1.5 N reference
    names = [name for _, name in metrics["transitions"]]
    assert names[names.index("contact_y") :] == ["contact_y", "slide", "settle", "release", "retract", "done"]
