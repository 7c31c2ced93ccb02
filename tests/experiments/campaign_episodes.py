"""Cheap real episode functions for the campaign tests (importable by spawned and Ray workers).

:func:`sim_episode` runs the simulator for a fraction of a second from the scenario and its seed
and reports metrics in the pick-and-place episode's shape, computed from the world's truth: the
numbers change with the seed (can sizes, base path, camera delay, arm motion), so equal records
from different schedules mean the same episodes really ran.
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from mobitasc.interface import Command
from mobitasc.sim import SimRobot

CYCLES = 60  # 0.24 s of simulated time
PLACE_RADIUS = 0.037  # m: a "can" counts as placed when it is slimmer than this (about 70 % of them)


def sim_episode(scenario, out=None) -> dict:
    """With ``out`` (a campaign's --logs) it also writes its metrics there, as the real episode does."""
    metrics = _simulate(scenario)
    if out is not None:
        (out / "metrics.json").write_text(json.dumps({k: v for k, v in metrics.items() if k != "final_q"}))
    return metrics


def _simulate(scenario) -> dict:
    robot = SimRobot(scenario.sim, seed=scenario.seed)
    feedback = robot.start()
    rng = np.random.default_rng(scenario.seed)
    amplitude, frequency = rng.uniform(0.05, 0.3, 7), rng.uniform(1.0, 4.0, 7)
    forces = []
    for k in range(CYCLES):
        t = k * robot.control_period
        feedback = robot.exchange(Command(qdot=amplitude * np.sin(frequency * t)))
        forces.append(feedback.wrench[2])
    truth = robot.world.truth()
    force_rms = float(np.sqrt(np.mean((np.array(forces) - np.mean(forces)) ** 2)))
    travel_mm = 1000 * float(np.linalg.norm(truth.base_pose[:2] - np.array(scenario.sim.random_path.center)))
    cans = []
    for radius, height in zip(truth.can_radii, truth.can_heights):
        placed = bool(radius < PLACE_RADIUS)
        cans.append(
            {
                "placed": placed,
                "placement_error_mm": travel_mm + 1000 * (PLACE_RADIUS - radius) if placed else None,
                "force_rms_error_n": force_rms * height / 0.1,
                "peak_force_n": float(np.max(np.abs(forces))),
                "duration_s": truth.camera_delay + 10 * height,
            }
        )
    placed = sum(c["placed"] for c in cans)
    return {
        "seed": scenario.seed,
        "success": placed == len(cans),
        "cans_total": len(cans),
        "cans_placed": placed,
        "cans": cans,
        "sim_time_s": truth.time,
        "outcome": "ok" if placed == len(cans) else "fault: can too wide",
        "final_q": feedback.q,  # numpy array: the campaign must store it as plain JSON
    }


def slow_episode(scenario) -> dict:
    """sim_episode stretched to a known wall time, so that a test can kill a campaign midway."""
    time.sleep(0.3)
    return sim_episode(scenario)


def flaky_episode(scenario) -> dict:
    """Raises for a quarter of the seeds and kills its worker process for another quarter."""
    if scenario.seed % 4 == 1:
        raise RuntimeError(f"no grip for seed {scenario.seed}")
    if scenario.seed % 4 == 2:
        os._exit(3)
    return sim_episode(scenario)


def process_episode(scenario) -> dict:
    """The shipped pick-and-place episode, its record naming the process that ran it."""
    from mobitasc.experiments.episode import run_episode

    return {**run_episode(scenario), "pid": os.getpid()}
