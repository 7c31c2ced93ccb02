"""The preferred-posture objective: qdot_0 = gain (posture - q), and its posture changed at run time."""

import numpy as np
import pytest

from mobitasc.errors import TaskSpecError
from mobitasc.task import TaskController
from mobitasc.task.objectives import PreferredPosture
from mobitasc.task.presets import shelf_corner_task
from tests.conftest import ARM_HOME, BASE_NOMINAL


def test_the_pull_follows_a_posture_set_after_it_was_built(arm_fixed):
    controller = TaskController(shelf_corner_task(arm_fixed))
    objective = PreferredPosture(controller.chain, ARM_HOME, gain=0.5)
    controller.add_objective(objective)
    controller.step(np.array(ARM_HOME), BASE_NOMINAL)  # the chain now holds q = ARM_HOME
    np.testing.assert_allclose(objective.velocity(), 0.0, atol=1e-12)
    target = np.array(ARM_HOME) + np.linspace(-0.2, 0.2, 7)
    objective.set_posture(target)
    np.testing.assert_allclose(objective.velocity(), 0.5 * (target - np.array(ARM_HOME)), atol=1e-12)
    target[0] = 9.0  # the objective holds its own copy
    assert objective.posture[0] != 9.0


@pytest.mark.parametrize("posture", [np.zeros(6), np.full(7, np.nan)])
def test_a_posture_of_the_wrong_size_or_not_finite_is_refused(arm_fixed, posture):
    controller = TaskController(shelf_corner_task(arm_fixed))
    objective = PreferredPosture(controller.chain, ARM_HOME)
    with pytest.raises(TaskSpecError, match="posture: expected 7 finite joint values"):
        objective.set_posture(posture)
