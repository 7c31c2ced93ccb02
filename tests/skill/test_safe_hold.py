"""The safe hold: entered on a safety monitor or a failing transition, it keeps the task that was
running, holds every output, rises, keeps the can, and ends the skill with the reason."""

import numpy as np
import pytest

from mobitasc.experiments.scenario import load_scenario
from tests.skill.test_pick_and_place import ONE_CAN, Started


@pytest.mark.episode
def test_a_force_above_the_safety_limit_holds_with_the_running_task():
    # A limit below the z search's contact force: the safety monitor fires in contact, placing.
    scenario = load_scenario(overrides=ONE_CAN + ["strategy.safety_force=3.0"])
    episode = Started(scenario)
    machine, robot = episode.machine, episode.robot
    episode.run_until(lambda: machine.state.name == "safe_hold")
    assert machine.outcome.startswith("force ") and machine.outcome.endswith("above the safety limit 3.0 N")
    assert machine.item.failure == machine.outcome
    before = [name for _, name in machine.transitions][-2]
    assert before in ("contact_z", "contact_y")  # where the force first passed 3 N
    place = machine.live["place"]
    assert machine.active is place  # the task that was running: the base pose stays an uncertainty coordinate
    entry_z = machine.entry.z
    start = episode.feedback.time
    episode.run_until(lambda: episode.feedback.time > start + 1.5)
    assert machine.finished and machine.state.name == "safe_hold"
    assert machine.last.y[2] == pytest.approx(entry_z + scenario.strategy.retract_height, abs=3e-3)
    assert robot.world.truth().held_can == 0  # the can stays in the cup
    # Every output is held (impedance on positions, PI on angles): no search goes on.
    assert all(type(kind).__name__ in ("ImpedanceConstraint", "PIConstraint") for kind in place.constraints.kinds)
    assert np.all(np.isfinite(machine.last.qdot))
