"""A closed loop in the MuJoCo world: the arm holds its TCP 15 cm above the shelf's corner while the
base drives, its pose estimated from the IMU, the wheels and the late roof camera.

    python examples/closed_loop.py
"""

import math

import numpy as np

from mobitasc import loop
from mobitasc.estimation.tracker import EstimatorTracker
from mobitasc.experiments.scenario import load_scenario
from mobitasc.sim import SimRobot
from mobitasc.strategy.hold import HoldTask
from mobitasc.task import ImpedanceConstraint, PIConstraint, TaskController
from mobitasc.task.presets import shelf_corner_task

HOLD = (0.10, 0.10, 0.15, 0.0, 0.0, math.pi)  # x, y, z of f2 in f1 (m), then ZYX angles (rad): pointing down
arm_above_plate = [round(math.radians(a), 6) for a in (-33.8, -15.5, 68.0, 22.2, -108.9, -24.5, -42.1)]
scenario = load_scenario(overrides=["path=shuttle", f"sim.arm_home={arm_above_plate}"])
robot = SimRobot(scenario.sim, seed=1)

controller = TaskController(shelf_corner_task(robot.world.robot), solver="qp")
for name, reference in zip(controller.spec.outputs, HOLD):
    law = (
        ImpedanceConstraint(M=1.0, D=60.0, K=900.0, reference=reference)
        if name in "xyz"
        else PIConstraint(kp=8.0, ki=2.0, reference=reference)
    )
    controller.constraints.set(name, law)
tracker = EstimatorTracker(scenario.estimator, "replay", robot.control_period, pose_smoothing=0.3)

errors = []


def until(record, feedback):  # the truth, for this printout only: the controller never sees it
    truth = robot.world.truth()
    tcp_in_f1 = truth.plate_corner[:3, :3].T @ (truth.tcp[:3, 3] - truth.plate_corner[:3, 3])
    errors.append(np.linalg.norm(tcp_in_f1 - HOLD[:3]))
    return feedback.time >= 8.0


loop.run(robot, tracker, HoldTask(controller), until)
robot.stop()
print(
    f"TCP error over the last 4 s while the base shuttles: median {1000 * np.median(errors[-1000:]):.1f} mm, max {1000 * max(errors[-1000:]):.1f} mm"
)
