"""Time one full control cycle (kinematics, chain, constraint controllers, solve), side by side with pink.

Problems (both solvers hold the TCP at a pose relative to the plate corner f1):
- 7 DOF: the arm fixed in the world, the base (carrying the plate) on a circle at 0.3 m/s;
  mobitasc gets the base pose and rate as uncertainty coordinates (with the feed-forward);
  pink gets the arm alone and a world-frame target recomputed from the base pose each cycle.
- 10 DOF: the arm on the base, base joints controlled, the shelf fixed in the world; both
  solvers see the same 10-joint model (pink with a RelativeFrameTask of tcp_l in plate_corner).
Each cycle's q is integrated from the previous qdot, so every cycle solves a fresh problem.
``skill_us``: what running the shipped pick_and_place skill adds to a cycle (its decide and conclude:
the F/T front end, the safety and transition monitors, the move, the state bookkeeping), replayed
on the recorded inputs of a one-can episode (feedback, the tracker's base state, the solved
outputs), median per cycle: the task's solve is timed by the other keys.
Prints the median microseconds per cycle; the last line is one JSON object.

    python benchmarks/control_cycle.py [--cycles N]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time

import numpy as np
import pink
import pinocchio as pin
from pink.tasks import FrameTask, RelativeFrameTask

from mobitasc.estimation.tracker import EstimatorTracker
from mobitasc.experiments.episode import knowledge_of
from mobitasc.experiments.scenario import load_scenario
from mobitasc.loop import cycle as control_cycle
from mobitasc.robots import load_arrangement, load_urdf, part_urdf
from mobitasc.sim import SimRobot
from mobitasc.skill import Skill, load_skill
from mobitasc.task import ImpedanceConstraint, PIConstraint, TaskController
from mobitasc.task.presets import shelf_corner_task

DT = 0.004
ARM_HOME = np.deg2rad([-33.8, -15.5, 68.0, 22.2, -108.9, -24.5, -42.1])
HOLD = np.array([0.10, 0.10, 0.15, 0.0, 0.0, math.pi])
HOLD_POSE = pin.SE3(pin.rpy.rpyToMatrix(math.pi, 0.0, 0.0), HOLD[:3])  # f2 in f1: Rx(pi)
BASE_CENTER = np.array([0.42, 0.22, 0.0])
PINK_GAIN = 10.0 * DT  # pink's task velocity is gain * error / dt: a proportional gain of 10 1/s


def base_circle(t: float) -> tuple[np.ndarray, np.ndarray]:
    radius, speed = 0.1, 0.3
    w = speed / radius
    pose = BASE_CENTER + [radius * math.cos(w * t), radius * math.sin(w * t), 0.0]
    return pose, np.array([-speed * math.sin(w * t), speed * math.cos(w * t), 0.0])


def mobitasc_controller(spec, solver="pseudoinverse") -> TaskController:
    controller = TaskController(spec, solver=solver)
    for name, value in zip(spec.outputs, HOLD):
        if name in ("x", "y", "z"):
            controller.constraints.set(name, ImpedanceConstraint(M=1.0, D=20.0, K=100.0, reference=value))
        else:
            controller.constraints.set(name, PIConstraint(kp=10.0, ki=1.0, reference=value))
    return controller


def timed(cycle, cycles: int) -> float:
    """Median microseconds per call over batches of 50 calls."""
    batches = []
    for _ in range(cycles // 50):
        start = time.perf_counter()
        for _ in range(50):
            cycle()
        batches.append((time.perf_counter() - start) / 50 * 1e6)
    return statistics.median(batches)


def mobitasc_7dof(robot):
    controller = mobitasc_controller(shelf_corner_task(robot))
    state = {"q": ARM_HOME.copy(), "t": 0.0}

    def cycle():
        chi_u, chi_u_dot = base_circle(state["t"])
        state["q"] += controller.step(state["q"], chi_u, chi_u_dot, None, DT).qdot * DT
        state["t"] += DT

    return cycle


def mobitasc_10dof(robot, solver="pseudoinverse"):
    controller = mobitasc_controller(shelf_corner_task(robot, control_base=True), solver=solver)
    state = {"q": np.r_[0.0, 0.0, 0.0, ARM_HOME]}

    def cycle():
        state["q"] += controller.step(state["q"], None, None, None, DT).qdot * DT

    return cycle


def pink_7dof():
    arm = load_urdf(part_urdf("yumi_left_arm"), name="arm")
    base = load_arrangement("arm_fixed")
    corner_in_base = base.frame_pose(base.neutral(), "plate_corner")  # plate corner at base pose 0
    task = FrameTask("tcp_l", position_cost=1.0, orientation_cost=1.0, gain=PINK_GAIN)
    state = {"q": ARM_HOME.copy(), "t": 0.0}

    def cycle():
        chi_u, _ = base_circle(state["t"])
        world_base = pin.SE3(pin.rpy.rpyToMatrix(0.0, 0.0, chi_u[2]), np.array([chi_u[0], chi_u[1], 0.0]))
        task.set_target(world_base * corner_in_base * HOLD_POSE)
        configuration = pink.Configuration(arm.model, arm.data, state["q"])
        state["q"] += pink.solve_ik(configuration, [task], DT, solver="daqp") * DT
        state["t"] += DT

    return cycle


def pink_10dof(robot):
    task = RelativeFrameTask("tcp_l", "plate_corner", position_cost=1.0, orientation_cost=1.0, gain=PINK_GAIN)
    task.set_target(HOLD_POSE)
    state = {"q": np.r_[0.0, 0.0, 0.0, ARM_HOME]}

    def cycle():
        configuration = pink.Configuration(robot.model, robot.data, state["q"])
        state["q"] += pink.solve_ik(configuration, [task], DT, solver="daqp") * DT

    return cycle


class _BaseState:
    """The tracker's state as one cycle left it (what the skill reads of it)."""

    def __init__(self, tracker):
        self.chi_u, self.chi_u_dot = tracker.chi_u.copy(), tracker.chi_u_dot.copy()
        self.acceleration = np.array(tracker.acceleration, dtype=float)
        self.pose_sigma, self.started = tracker.pose_sigma, tracker.started


def skill_replay() -> float:
    """Median microseconds of a skill's decide + conclude per cycle, on a recorded one-can episode."""
    scenario = load_scenario(overrides=["cans.count=1"], seed=5)
    robot = SimRobot(scenario.sim, seed=scenario.seed)
    dt = scenario.sim.control_period
    spec, knowledge = load_skill(scenario.skill), knowledge_of(scenario.sim.scene)

    def new_skill():
        return Skill(spec, robot.world.robot, scenario.strategy, knowledge, dt)

    skill = new_skill()
    tracker = EstimatorTracker(scenario.estimator, scenario.estimator_method, dt, scenario.strategy.pose_smoothing)
    feedback = first = robot.start()
    skill.start(feedback)
    recorded, concluded = [], []
    conclude = skill.conclude
    skill.conclude = lambda feedback, result: concluded.append(result) or conclude(feedback, result)
    while not skill.finished and feedback.time < 40.0:
        command, _ = control_cycle(feedback, tracker, skill, dt)
        result = concluded.pop()
        recorded.append((feedback, _BaseState(tracker), None if result is None else result._replace(y=result.y.copy())))
        feedback = robot.exchange(command)
    replay = new_skill()
    replay.start(first)
    times = []
    for feedback, base, result in recorded:
        start = time.perf_counter()
        replay.decide(feedback, base)
        replay.conclude(feedback, result)
        times.append(time.perf_counter() - start)
    assert replay.transitions == skill.transitions  # the replay went through the same states
    return statistics.median(times) * 1e6


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=5000, help="cycles per measurement")
    args = parser.parse_args()
    arm_fixed, arm_on_base = load_arrangement("arm_fixed"), load_arrangement("arm_on_base")
    cases = {
        "mobitasc_us_7dof": mobitasc_7dof(arm_fixed),
        "mobitasc_us_10dof": mobitasc_10dof(arm_on_base),
        "mobitasc_qp_us_10dof": mobitasc_10dof(load_arrangement("arm_on_base"), solver="qp"),
        "pink_us_7dof": pink_7dof(),
        "pink_us_10dof": pink_10dof(load_arrangement("arm_on_base")),
    }
    for cycle in cases.values():  # warm-up: first-call costs and caches
        for _ in range(200):
            cycle()
    results = {name: [] for name in cases}
    for _ in range(3):  # interleaved rounds, so drift in machine load hits every case alike
        for name, cycle in cases.items():
            results[name].append(timed(cycle, args.cycles // 3))
    figures = {name: round(statistics.median(values), 2) for name, values in results.items()}
    figures["skill_us"] = round(min(skill_replay() for _ in range(3)), 2)
    figures["speedup_7dof"] = round(figures["pink_us_7dof"] / figures["mobitasc_us_7dof"], 2)
    figures["speedup_10dof"] = round(figures["pink_us_10dof"] / figures["mobitasc_us_10dof"], 2)
    for name, value in figures.items():
        print(f"{name:24s} {value:10.2f}")
    print(json.dumps(figures))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
