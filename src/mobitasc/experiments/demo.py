"""The kinematic demo: the base drives a varying-velocity path and the arm holds its TCP above
the plate corner, on a kinematic model of the robot (joint velocities integrated exactly).

It shows the iTaSC cycle with the base pose as uncertainty coordinate and the feed-forward
B chi_u_dot, through the one control loop (:mod:`mobitasc.loop`: a kinematic robot, the base
known exactly from its path, a strategy that holds one task), and writes DIR with
``metrics.json``, ``log.csv`` and ``tracking.png``.
"""

from __future__ import annotations

import csv
import dataclasses
import datetime
import json
import math
import pathlib
import sys
import time
import typing

import numpy as np
import tyro

from mobitasc import loop
from mobitasc.experiments import arguments as common
from mobitasc.experiments.console import command_console
from mobitasc.interface import Command, Feedback, RobotInterface
from mobitasc.robots import load_arrangement
from mobitasc.strategy.hold import HoldTask
from mobitasc.task import ImpedanceConstraint, PIConstraint, TaskController
from mobitasc.task.presets import shelf_corner_task

ARM_HOME = np.deg2rad([-33.8, -15.5, 68.0, 22.2, -108.9, -24.5, -42.1])
BASE_CENTER = np.array([0.42, 0.22, 0.0])


@dataclasses.dataclass
class DemoConfig:
    """Kinematic demo of a moving base with the arm holding the TCP above the plate corner."""

    out: common.OutDir = None
    """Output directory (default runs/demo-<time>)."""
    seed: common.SeedOf0 = 0
    """Seed of the base path's phase and speed variation."""
    duration: float = 12.0
    """Simulated time, s."""
    arrangement: str = "arm_fixed"
    """arm_fixed (paper) or arm_on_base (base driven as an uncertainty coordinate)."""
    feedforward: typing.Annotated[bool, tyro.conf.arg(help_behavior_hint="")] = True
    """Leave out the feed-forward B chi_u_dot, to see the lag it removes."""
    dt: float = 0.004
    """Control period, s."""
    hold: tuple[float, float, float] = (0.10, 0.10, 0.15)
    """TCP position held in the plate-corner frame f1, m."""
    settle_time: float = 2.0
    """Time excluded from the tracking metrics while the arm first reaches the hold pose, s."""
    verbose: common.Verbose = False
    quiet: common.Quiet = False

    def __post_init__(self):
        if not (math.isfinite(self.duration) and self.duration > self.settle_time):
            raise ValueError(f"duration: {self.duration!r} must exceed settle_time ({self.settle_time} s)")
        if not (math.isfinite(self.dt) and 0 < self.dt <= 0.02):
            raise ValueError(f"dt: {self.dt!r} must be in (0, 0.02] s")


def figure_eight(t: float, phase: float, speed_scale: float) -> tuple[np.ndarray, np.ndarray]:
    """Base pose and rate on a figure-eight (+-6 cm by +-4 cm) with speed varying in time."""
    # s(t) advances with a speed that varies by +-40 %, so the base accelerates and brakes.
    w = 1.2 * speed_scale
    s = w * t + 0.4 * math.sin(0.5 * w * t + phase) / 0.5
    s_dot = w * (1.0 + 0.4 * math.cos(0.5 * w * t + phase))
    pose = BASE_CENTER + np.array([0.06 * math.sin(s), 0.04 * math.sin(2 * s), 0.05 * math.sin(0.5 * s)])
    rate = s_dot * np.array([0.06 * math.cos(s), 0.08 * math.cos(2 * s), 0.025 * math.cos(0.5 * s)])
    return pose, rate


class KinematicRobot(RobotInterface):
    """The arm as a kinematic model: each command's joint velocities integrated exactly over the period."""

    def __init__(self, q: np.ndarray, control_period: float):
        self.q, self.control_period, self.cycles = q, control_period, 0

    def start(self) -> Feedback:
        return Feedback(time=0.0, q=self.q, measurements=[])

    def exchange(self, command: Command) -> Feedback:
        self.q += command.qdot * self.control_period
        self.cycles += 1
        return Feedback(time=self.cycles * self.control_period, q=self.q, measurements=[])

    def stop(self) -> None:
        pass


class KnownPath:
    """The base tracker of the demo: the base pose and rate known exactly, from the figure-eight."""

    started, refreshed, state = True, False, None

    def __init__(self, phase: float, speed_scale: float):
        self.phase, self.speed_scale = phase, speed_scale
        self.chi_u = self.estimate = np.zeros(3)
        self.chi_u_dot = np.zeros(3)

    def update(self, feedback: Feedback) -> None:
        self.chi_u[:], self.chi_u_dot[:] = figure_eight(feedback.time, self.phase, self.speed_scale)


class _TrackingLog:
    """One row per cycle (t, base pose and rate, TCP error in f1), written to the CSV as it runs."""

    def __init__(self, steps: int, controller: TaskController, reference: np.ndarray, writer):
        self.rows, self.count = np.zeros((steps, 9)), 0
        self.controller, self.reference, self.writer = controller, reference, writer

    def feedback(self, feedback: Feedback) -> None:
        pass

    def cycle(self, record: loop.CycleRecord, feedback: Feedback) -> None:
        row = self.rows[self.count]
        row[0], row[1:4], row[4:6] = record.time, record.chi_u, record.chi_u_dot[:2]
        row[6:9] = self.controller.chain.chi_f[:3] - self.reference[:3]
        self.writer.writerow([f"{v:.6g}" for v in row])  # written as it runs: nothing lost on failure
        self.count += 1


def run(config: DemoConfig) -> dict:
    rng = np.random.default_rng(config.seed)
    phase, speed_scale = rng.uniform(0, 2 * math.pi), rng.uniform(0.8, 1.2)
    robot = load_arrangement(config.arrangement)
    spec = shelf_corner_task(robot)
    controller = TaskController(spec, feedforward=config.feedforward)
    reference = np.r_[config.hold, 0.0, 0.0, math.pi]  # tool pointing down onto the plate
    for name, value in zip(spec.outputs, reference):
        if name in ("x", "y", "z"):
            controller.constraints.set(name, ImpedanceConstraint(M=1.0, D=20.0, K=100.0, reference=value))
        else:
            controller.constraints.set(name, PIConstraint(kp=10.0, ki=1.0, reference=value))
    out = config.out or pathlib.Path("runs") / f"demo-{datetime.datetime.now():%Y%m%d-%H%M%S}"
    out.mkdir(parents=True, exist_ok=True)
    steps = round(config.duration / config.dt)
    start = time.perf_counter()
    with open(out / "log.csv", "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["t", "base_x", "base_y", "base_yaw", "base_vx", "base_vy", "err_x", "err_y", "err_z"])
        tracking = _TrackingLog(steps, controller, reference, writer)
        loop.run(
            KinematicRobot(ARM_HOME.copy(), config.dt),
            KnownPath(phase, speed_scale),
            HoldTask(controller),
            lambda record, feedback: tracking.count == steps,
            tracking,
        )
    wall = time.perf_counter() - start
    rows = tracking.rows
    settled = rows[rows[:, 0] >= config.settle_time]
    error = np.linalg.norm(settled[:, 6:9], axis=1)
    metrics = {
        "arrangement": config.arrangement,
        "feedforward": config.feedforward,
        "seed": config.seed,
        "duration_s": config.duration,
        "tcp_error_rms_mm": float(1000 * np.sqrt(np.mean(error**2))),
        "tcp_error_max_mm": float(1000 * error.max()),
        "base_speed_max_m_s": float(np.linalg.norm(rows[:, 4:6], axis=1).max()),
        "cycle_us": float(wall / steps * 1e6),
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    plot(rows, out / "tracking.png", config)
    metrics["out"] = str(out)
    return metrics


def plot(rows: np.ndarray, path: pathlib.Path, config: DemoConfig) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for column, label in ((6, "x"), (7, "y"), (8, "z")):
        top.plot(rows[:, 0], 1000 * rows[:, column], label=f"{label} error")
    top.axvspan(0, config.settle_time, color="0.9", label="settling")
    top.set_ylabel("TCP - reference in f1 [mm]")
    top.set_ylim(-5, 5)
    top.legend(loc="upper right")
    bottom.plot(rows[:, 0], rows[:, 4], label="base vx")
    bottom.plot(rows[:, 0], rows[:, 5], label="base vy")
    bottom.set_ylabel("base velocity [m/s]")
    bottom.set_xlabel("time [s]")
    bottom.legend(loc="upper right")
    fig.suptitle(f"Kinematic demo ({config.arrangement}, feed-forward {'on' if config.feedforward else 'off'})")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    config = tyro.cli(DemoConfig, args=argv, prog="mobitasc demo", config=common.FLAGS)
    with command_console("mobitasc demo", config.verbose, config.quiet):
        metrics = run(config)
    if config.quiet:
        return 0
    print(f"{'metric':<22} value")
    for key in ("arrangement", "feedforward", "tcp_error_rms_mm", "tcp_error_max_mm", "base_speed_max_m_s", "cycle_us"):
        value = metrics[key]
        print(f"{key:<22} {value:.3f}" if isinstance(value, float) else f"{key:<22} {value}")
    print(f"results in {metrics['out']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
