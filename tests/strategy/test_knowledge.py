"""What the controller is told of the world: the pick places where the simulator puts the cans, and checked settings."""

import numpy as np
import pinocchio as pin
import pytest

from mobitasc.errors import ScenarioError
from mobitasc.experiments.episode import knowledge_of
from mobitasc.experiments.scenario import load_scenario
from mobitasc.sim import SimRobot
from mobitasc.strategy.knowledge import WorldKnowledge


@pytest.mark.parametrize("overrides", [[], ["cans.count=2", "cans.spacing=0.1", "sim.scene.stand.top=0.08"]])
def test_the_pick_places_are_where_the_cans_stand(overrides):
    scenario = load_scenario(overrides=overrides)
    robot = SimRobot(scenario.sim, seed=3)
    truth, description = robot.world.truth(), robot.world.robot
    data = description.model.createData()
    pin.framesForwardKinematics(description.model, data, description.neutral())
    arm_base = data.oMf[description.frame_id("yumi_body")]  # the pick task's f1
    places = knowledge_of(scenario.sim.scene).pick_places
    assert len(places) == scenario.sim.scene.cans.count
    for k, place in enumerate(places):
        centre = arm_base.rotation.T @ (truth.can_positions[k] - arm_base.translation)
        np.testing.assert_allclose(place, centre - [0.0, 0.0, truth.can_heights[k] / 2], atol=1e-9)  # on the stand top


def test_bad_knowledge_names_the_field():
    with pytest.raises(
        ScenarioError, match=r"knowledge.can_count: 0 is not allowed; expected a whole number in \[1, 6\]"
    ):
        WorldKnowledge(can_count=0)
    with pytest.raises(ScenarioError, match=r"knowledge.can_height_range: \(0.2, 0.1\) must be \(least, most\)"):
        WorldKnowledge(can_height_range=(0.2, 0.1))
