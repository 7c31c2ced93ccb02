"""Real-time factors of the simulated world, on one core.

- ``scene_rtf``: the world alone (physics at 500 Hz, sensors at their rates, the 4 ms exchange through
  :class:`~mobitasc.sim.SimRobot`) with the arm commanded to rest and the base on its figure-eight.
- ``closed_loop_rtf``: the same world in closed loop with the base-pose estimator fed with every
  measurement as it arrives and queried at 100 Hz, and the iTaSC controller at 250 Hz holding the
  TCP above the plate corner f1 (the paper's chain, base pose as uncertainty coordinates).

Prints the tracking error of the closed loop (from the world's truth) for a sanity check, and as
its last line one JSON object ``{"scene_rtf": .., "closed_loop_rtf": ..}`` (median of the runs).

    python benchmarks/sim_speed.py [--seconds 10] [--runs 3]
"""

from __future__ import annotations

import os

# One core: no threaded BLAS or numba pools (set before numpy and numba load).
for _name in (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "NUMBA_NUM_THREADS",
):
    os.environ.setdefault(_name, "1")

import argparse
import json
import math
import statistics
import time

import numpy as np

from mobitasc.estimation import BaseEstimator
from mobitasc.interface import Command
from mobitasc.sim import SimConfig, SimRobot
from mobitasc.task import ImpedanceConstraint, PIConstraint, TaskController
from mobitasc.task.presets import shelf_corner_task

# A pose with the TCP above the plate corner, pointing down (the kinematic demo's start pose).
ARM_HOME = tuple(math.radians(a) for a in (-33.8, -15.5, 68.0, 22.2, -108.9, -24.5, -42.1))
HOLD = (0.10, 0.10, 0.15, 0.0, 0.0, math.pi)  # TCP in f1: position m, ZYX angles rad
ESTIMATOR_PERIOD = 0.01
BASE_SENSORS = ("imu", "wheel", "camera")


def scene_run(seconds: float, seed: int) -> float:
    robot = SimRobot(SimConfig(record=False), seed=seed)
    robot.start()
    command = Command(qdot=np.zeros(7))
    cycles = round(seconds / robot.control_period)
    start = time.perf_counter()
    for _ in range(cycles):
        robot.exchange(command)
    return seconds / (time.perf_counter() - start)


class ClosedLoop:
    """Estimator at 100 Hz and controller at 250 Hz on the simulated robot."""

    def __init__(self, seed: int):
        self.robot = SimRobot(SimConfig(record=False, arm_home=ARM_HOME), seed=seed)
        spec = shelf_corner_task(self.robot.world.robot)
        self.controller = TaskController(spec)
        for name, value in zip(spec.outputs, HOLD):
            if name in ("x", "y", "z"):
                self.controller.constraints.set(name, ImpedanceConstraint(M=1.0, D=20.0, K=100.0, reference=value))
            else:
                self.controller.constraints.set(name, PIConstraint(kp=10.0, ki=1.0, reference=value))

    def run(self, seconds: float) -> tuple[float, np.ndarray]:
        robot, controller = self.robot, self.controller
        feedback = robot.start()
        world = robot.world
        # The base starts where the camera sees it; the estimator knows that pose.
        estimator = BaseEstimator(initial_pose=world.truth().base_pose, initial_time=0.0)
        chi_u, chi_u_dot = world.truth().base_pose.copy(), np.zeros(3)
        next_estimate = 0.0
        errors = []
        cycles = round(seconds / robot.control_period)
        start = time.perf_counter()
        for k in range(cycles):
            for measurement in feedback.measurements:
                if measurement.sensor in BASE_SENSORS:
                    estimator.push(measurement)
            if feedback.time >= next_estimate - 1e-9:
                state = estimator.estimate(feedback.time)
                chi_u[:2], chi_u[2] = state.position, state.yaw
                chi_u_dot[:2], chi_u_dot[2] = state.velocity, state.yaw_rate
                next_estimate += ESTIMATOR_PERIOD
            result = controller.step(feedback.q, chi_u, chi_u_dot, None, robot.control_period)
            feedback = robot.exchange(Command(qdot=result.qdot))
            if k % 25 == 0:
                # The TCP in f1 from the true poses (what the controller holds), at 10 Hz.
                truth = world.truth()
                corner = truth.plate_corner
                errors.append(corner[:3, :3].T @ (truth.tcp[:3, 3] - corner[:3, 3]) - HOLD[:3])
        wall = time.perf_counter() - start
        return seconds / wall, np.array(errors)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="simulated seconds per run")
    parser.add_argument("--runs", type=int, default=3, help="runs of each; the median is reported")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    scene = [scene_run(args.seconds, args.seed) for _ in range(args.runs)]
    loop = ClosedLoop(args.seed)
    loop.run(0.2)  # warm-up: numba compiles the controller's inner loops on first use
    closed, errors = [], None
    for _ in range(args.runs):
        rtf, errors = loop.run(args.seconds)
        closed.append(rtf)
    settled = np.linalg.norm(errors[20:], axis=1)  # after the first 2 s
    print(f"scene runs rtf: {', '.join(f'{r:.1f}' for r in scene)}")
    print(f"closed-loop runs rtf: {', '.join(f'{r:.1f}' for r in closed)}")
    print(
        f"closed-loop TCP error in f1 after 2 s (truth): rms {1000 * math.sqrt(np.mean(settled**2)):.2f} mm, "
        f"max {1000 * settled.max():.2f} mm"
    )
    print(
        json.dumps(
            {
                "scene_rtf": round(statistics.median(scene), 2),
                "closed_loop_rtf": round(statistics.median(closed), 2),
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
