"""Figures of a pick-and-place episode: the paper's Figs. 7-9 per can, and the robot's state.

matplotlib is imported only when the figures are drawn (a run without them never loads it).
"""

from __future__ import annotations

import pathlib

import numpy as np

# What plot_episode writes, with what each shows (the run page's captions).
FIGURES = {
    "forces.png": "Fig. 7 per can: the F/T forces with the state; the z contact threshold and reference.",
    "velocities.png": "Fig. 8 per can: the base velocity and the control signals (hatched: joint-space moves).",
    "base_path.png": "Fig. 9 per can: the base's true path coloured by state, each transition marked.",
    "estimate.png": "The base pose estimate against the truth, with its 3-sigma band.",
    "joints.png": "The arm's joints against their limits.",
    "elbow.png": "The elbow's clearance to the plate.",
}


def joint_move_phases(machine) -> list[int]:
    """The phase column's indices of the skill's joint-space moves (the robot's own control)."""
    states = machine.spec.states
    return [k for k, name in enumerate(machine.state_names) if name in states and states[name].joint_move is not None]


def plot_episode(table: np.ndarray, columns, machine, strategy, robot, out: pathlib.Path) -> dict:
    """Write FIGURES to ``out``; returns what they measured (the run page shows it).

    ``table`` has one row per control cycle with the named ``columns`` (LOG_COLUMNS); ``machine``
    (the skill run) names the phase column's states; ``strategy`` (StrategyConfig) gives the
    thresholds drawn; ``robot`` (the description) the joint limits and the elbow's kinematics.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mobitasc.experiments.figures import paper, robot_state
    from mobitasc.experiments.figures.layout import EpisodeLog

    log = EpisodeLog(table, columns, machine.state_names, joint_move_phases(machine))
    paper.plot_forces(plt, log, strategy, out / "forces.png")
    paper.plot_velocities(plt, log, strategy, out / "velocities.png")
    paper.plot_base_path(plt, log, out / "base_path.png")
    return {
        "estimate_inside_3sigma": robot_state.plot_estimate(plt, log, out / "estimate.png"),
        "joint_margin_deg": robot_state.plot_joints(plt, log, robot, out / "joints.png"),
        "elbow_clearance_min_m": robot_state.plot_elbow(plt, log, robot, strategy, out / "elbow.png"),
    }
