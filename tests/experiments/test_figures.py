"""The episode's figures: labels that never overlap, the elbow's clearance, the estimate's band,
the cans' stretches of the log, and every figure written from a log table."""

import itertools
import types

import matplotlib
import numpy as np
import pytest

from mobitasc.experiments.elbow_clearance import elbow_clearance
from mobitasc.experiments.figures import FIGURES, plot_episode
from mobitasc.experiments.figures.layout import EpisodeLog, place_labels, text_box
from mobitasc.experiments.figures.robot_state import estimate_errors
from mobitasc.experiments.run_table import LOG_COLUMNS
from mobitasc.robots import ARM_JOINTS, BASE_JOINTS
from mobitasc.strategy.config import StrategyConfig
from tests.conftest import ARM_HOME, BASE_NOMINAL

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def test_labels_of_points_on_top_of_each_other_do_not_overlap():
    figure, axis = plt.subplots(figsize=(5, 5))
    axis.set_xlim(0, 1), axis.set_ylim(0, 1)
    points = [(0.5, 0.5)] * 8 + [(0.51, 0.5), (0.5, 0.51), (0.2, 0.8), (0.21, 0.8)]
    texts = [f"{k} a state name" for k in range(len(points))]
    labels = place_labels(axis, points, texts)
    renderer = figure.canvas.get_renderer()
    boxes = [text_box(label, renderer) for label in labels]
    frame = axis.get_window_extent(renderer)
    assert len(labels) == len(points)  # room enough for all: none dropped
    assert not any(a.overlaps(b) for a, b in itertools.combinations(boxes, 2))
    assert all(frame.x0 <= b.x0 and b.x1 <= frame.x1 and frame.y0 <= b.y0 and b.y1 <= frame.y1 for b in boxes)
    plt.close(figure)


def test_the_elbow_clearance_is_its_height_over_the_plate_wherever_the_base_is(arm_fixed):
    robot = arm_fixed
    q = robot.neutral()
    q[robot.joint_indices(ARM_JOINTS)] = ARM_HOME
    q[robot.joint_indices(BASE_JOINTS)] = BASE_NOMINAL
    # The plate lies level: its plane's normal is the world's z, so the height is a difference of z.
    truth = robot.frame_pose(q, "elbow_l").translation[2] - robot.frame_pose(q, "plate").translation[2]
    bases = BASE_NOMINAL + np.array([[0, 0, 0], [0.05, -0.03, 0.0], [-0.02, 0.04, 0.3]])
    arms = np.tile(ARM_HOME, (4, 1))
    heights = elbow_clearance(robot, arms, np.vstack([bases, [np.nan, 0, 0]]))
    assert heights[:3] == pytest.approx([truth] * 3, abs=1e-9) and np.isnan(heights[3])
    lower = ARM_HOME.copy()
    lower[ARM_JOINTS.index("joint_2_l")] += 0.2  # the shoulder pitched: the elbow's height changes
    assert elbow_clearance(robot, lower[None], BASE_NOMINAL[None])[0] != pytest.approx(truth, abs=1e-3)


def _table(n=600, period=0.01):
    """A synthetic log: two cans; states 1..6 then 1 again; the base on a circle; the estimate a
    known offset from the truth with a known sigma, refreshed every other row."""
    table = np.zeros((n, len(LOG_COLUMNS)))
    column = {name: table[:, i] for i, name in enumerate(LOG_COLUMNS)}
    t = period * np.arange(1, n + 1)
    column["t"][:] = t
    column["can"][n // 2 :] = 1
    paper = np.repeat([1, 2, 3, 4, 5, 6], n // 12)
    column["paper_state"][:] = np.tile(paper, 2)
    column["phase"][:] = column["paper_state"] - 1
    column["base_x"][:], column["base_y"][:] = 0.4 + 0.02 * np.cos(t), 0.2 + 0.02 * np.sin(t)
    column["base_yaw"][:] = np.pi - 0.005
    held = np.repeat(np.arange(n // 2) * 2, 2)  # each estimate kept for two rows
    column["est_x"][:] = column["base_x"][held] + 0.003
    column["est_y"][:] = column["base_y"][held] - 0.004
    column["est_yaw"][:] = -np.pi + 0.005  # across the wrap: 0.01 rad from the truth
    column["est_sigma_x"][:], column["est_sigma_y"][:], column["est_sigma_yaw"][:] = 0.002, 0.001, 0.01
    for i, name in enumerate(ARM_JOINTS):
        column[f"q_{name}"][:] = ARM_HOME[i]
    return table


def test_the_log_is_cut_into_each_cans_stretch():
    log = EpisodeLog(_table(), LOG_COLUMNS)
    assert log.cans() == [(0, slice(0, 300)), (1, slice(300, 600))]


def test_the_estimate_is_compared_with_the_truth_where_it_was_refreshed():
    log = EpisodeLog(_table(), LOG_COLUMNS)
    errors = estimate_errors(log)
    t, error_x, sigma_x = errors["x"]
    assert np.all(np.diff(t) == pytest.approx(0.02))  # every other row: where the estimate changed
    assert error_x == pytest.approx(0.003) and sigma_x == pytest.approx(0.002)
    assert errors["y"][1] == pytest.approx(-0.004)
    assert errors["yaw"][1] == pytest.approx(0.01)  # wrapped, not 2 pi - 0.01


def test_every_figure_is_written_with_what_it_measured(tmp_path, arm_fixed):
    machine = types.SimpleNamespace(
        state_names=("s1", "s2", "s3", "s4", "s5", "s6"),
        spec=types.SimpleNamespace(states={f"s{k}": types.SimpleNamespace(joint_move=None) for k in range(1, 7)}),
    )
    measured = plot_episode(_table(), LOG_COLUMNS, machine, StrategyConfig(), arm_fixed, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(FIGURES)
    # x: 3 mm off with sigma 2 mm (inside 3 sigma); y: 4 mm with 1 mm (outside); yaw: 10 mrad, 10 mrad.
    assert measured["estimate_inside_3sigma"] == {"x": 1.0, "y": 0.0, "yaw": 1.0}
    k = arm_fixed.joint_index("joint_4_l")
    expected = np.degrees(min(ARM_HOME[4] - arm_fixed.position_lower[k], arm_fixed.position_upper[k] - ARM_HOME[4]))
    assert measured["joint_margin_deg"]["joint_4_l"] == pytest.approx(expected)
    assert measured["elbow_clearance_min_m"] > StrategyConfig().elbow_clearance  # the home posture clears the plate
