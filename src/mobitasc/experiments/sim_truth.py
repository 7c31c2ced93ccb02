"""The simulated robot's truth: kept each control period for the log and the metrics, never for the controller."""

from __future__ import annotations

import dataclasses

import numpy as np

from mobitasc.experiments.run_table import TRUTH_COLUMNS
from mobitasc.experiments.scenario import Scenario
from mobitasc.interface import Command, Feedback, RobotInterface
from mobitasc.sim import SimRobot
from mobitasc.sim.world import Truth


def sim_metrics(world, scenario: Scenario) -> dict:
    """Metrics only the simulator's truth gives, taken on the robot's side as the episode ends."""
    return {
        **world.safety.metrics(world, scenario.strategy.safety_force),  # truth: max force, joint limits, cans lost
        "start_offset": world.start_offset.tolist(),  # the base's drawn start (x m, y m, yaw rad) from the nominal one
    }


@dataclasses.dataclass
class SimTruth:
    """What the simulator knows about an episode, for its log and metrics (picklable)."""

    rows: np.ndarray  # (n, len(TRUTH_COLUMNS)): one row per control period
    final: Truth  # as the episode ended, before the robot was brought to rest
    sim_time_s: float
    camera_delay_s: float
    metrics: dict  # sim_metrics()


class TruthRecorder(RobotInterface):
    """The simulated robot, keeping its truth each control period; the same in either process."""

    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        self.robot = SimRobot(scenario.sim, seed=scenario.seed)
        self.world = self.robot.world
        self.control_period = self.robot.control_period
        self._rows = np.empty((round(scenario.time_limit / self.control_period) + 2, len(TRUTH_COLUMNS)))
        self._count = 0
        self._result: SimTruth | None = None

    @property
    def contact_time(self) -> float | None:
        """The first held-can contact with the plate (the link faults' ``contact`` trigger)."""
        return self.world.injector.contact_time

    def start(self) -> Feedback:
        self._count = 0
        self._result = None
        return self.robot.start()

    def exchange(self, command: Command) -> Feedback:
        feedback = self.robot.exchange(command)
        if self._count == len(self._rows):  # past the time limit (settling): room for as much again
            self._rows = np.concatenate([self._rows, np.empty_like(self._rows)])
        self.world.log_sample(self._rows[self._count])
        self._count += 1
        return feedback

    def latest(self) -> np.ndarray | None:
        """The truth row of the latest control period (TRUTH_COLUMNS), None before the first."""
        return self._rows[self._count - 1] if self._count else None

    def stop(self) -> None:
        self.result()  # the truth as the episode ended, not after the halt
        self.robot.stop()

    def result(self) -> SimTruth:
        if self._result is None:
            world = self.world
            self._result = SimTruth(
                rows=self._rows[: self._count].copy(),
                final=world.truth(),
                sim_time_s=float(world.time),
                camera_delay_s=float(world.camera.delay),
                metrics=sim_metrics(world, self.scenario),
            )
        return self._result
