"""Figures of the robot's state over a whole episode: the base estimate against the truth with its
3-sigma band, the arm's joints against their limits, and the elbow's clearance to the plate."""

from __future__ import annotations

import numpy as np

from mobitasc.experiments.elbow_clearance import elbow_clearance
from mobitasc.experiments.figures.layout import EpisodeLog, shade_states
from mobitasc.experiments.run_table import ARM_COLUMNS
from mobitasc.robots import ARM_JOINTS

ESTIMATE_AXES = (("x", 1e3, "mm"), ("y", 1e3, "mm"), ("yaw", 1e3, "mrad"))


def _can_marks(axis, log: EpisodeLog) -> None:
    for _, rows in log.cans()[1:]:
        axis.axvline(log["t"][rows.start], color="0.3", lw=0.6, ls="--")


def refreshed_rows(log: EpisodeLog) -> np.ndarray:
    """Rows where the estimator refreshed its estimate (it is held between refreshes)."""
    estimate = np.column_stack([log["est_x"], log["est_y"], log["est_yaw"]])
    changed = np.r_[False, np.any(estimate[1:] != estimate[:-1], axis=1)]
    return np.flatnonzero(changed & np.all(np.isfinite(estimate), axis=1))


def estimate_errors(log: EpisodeLog) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per coordinate: (t, estimate - truth, sigma) at the refreshed rows (yaw's error wrapped)."""
    rows = refreshed_rows(log)
    out = {}
    for name, truth in (("x", "base_x"), ("y", "base_y"), ("yaw", "base_yaw")):
        error = log[f"est_{name}"][rows] - log[truth][rows]
        if name == "yaw":
            error = (error + np.pi) % (2 * np.pi) - np.pi
        out[name] = (log["t"][rows], error, log[f"est_sigma_{name}"][rows])
    return out


def plot_estimate(plt, log: EpisodeLog, path) -> dict[str, float]:
    """The estimate's error against the truth, x, y and yaw, inside its +-3 sigma band; returns the
    share of refreshes inside the band per coordinate."""
    figure, axes = plt.subplots(3, 1, figsize=(10, 7), sharex=True, layout="constrained")
    t_all, state = log["t"], log["paper_state"]
    inside = {}
    for axis, (name, scale, unit) in zip(axes, ESTIMATE_AXES):
        t, error, sigma = estimate_errors(log)[name]
        shade_states(axis, t_all, state)
        _can_marks(axis, log)
        axis.fill_between(t, -3 * sigma * scale, 3 * sigma * scale, color="tab:blue", alpha=0.25, lw=0, label="±3σ")
        axis.plot(t, error * scale, color="k", lw=0.8, label="estimate − truth")
        axis.axhline(0.0, color="0.5", lw=0.5)
        known = np.isfinite(error) & np.isfinite(sigma)
        inside[name] = float(np.mean(np.abs(error[known]) <= 3 * sigma[known])) if known.any() else float("nan")
        if known.any():  # the first frame's wide band would flatten the rest: the scale of 99 % of it
            reach = np.percentile(np.maximum(np.abs(error[known]), 3 * sigma[known]), 99) * scale
            axis.set_ylim(-1.3 * reach, 1.3 * reach)
        axis.set_ylabel(f"{name} [{unit}]")
        axis.set_title(f"{name}: {100 * inside[name]:.1f} % of the refreshes inside ±3σ", fontsize=9, loc="left")
        axis.legend(loc="upper right", fontsize=7, ncol=2)
    axes[0].set_xlim(t_all[0], t_all[-1])
    axes[-1].set_xlabel("time [s] (dashed: the next can begins)")
    figure.suptitle("Base pose estimate against the truth", fontsize=11)
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return inside


def plot_joints(plt, log: EpisodeLog, robot, path) -> dict[str, float]:
    """Each arm joint against its limits, in degrees; returns each joint's least margin to a limit (deg)."""
    figure, axes = plt.subplots(4, 2, figsize=(10, 8), sharex=True, layout="constrained")
    axes = axes.ravel()
    t, state = log["t"], log["paper_state"]
    margins = {}
    for axis, name, column in zip(axes, ARM_JOINTS, ARM_COLUMNS):
        k = robot.joint_index(name)
        lower, upper = np.degrees(robot.position_lower[k]), np.degrees(robot.position_upper[k])
        q = np.degrees(log[column])
        shade_states(axis, t, state)
        axis.plot(t, q, color="k", lw=0.9)
        for limit in (lower, upper):
            axis.axhline(limit, color="tab:red", ls="--", lw=0.9)
        margins[name] = float(np.nanmin(np.minimum(q - lower, upper - q)))
        span = upper - lower
        axis.set_ylim(lower - 0.06 * span, upper + 0.06 * span)
        axis.set_title(f"{name}: least margin {margins[name]:.1f}°", fontsize=9, loc="left")
        axis.set_ylabel("[deg]", fontsize=8)
        axis.tick_params(labelsize=7)
    axes[-1].set_visible(False)
    axes[-2].set_xlabel("time [s]")
    axes[-3].set_xlabel("time [s]")
    axes[-3].tick_params(labelbottom=True)
    axes[0].set_xlim(t[0], t[-1])
    figure.suptitle("Arm joints against their limits (red dashed)", fontsize=11)
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return margins


def plot_elbow(plt, log: EpisodeLog, robot, strategy, path) -> float:
    """The elbow's height above the plate's plane, with the clearance its objective keeps; returns the least (m)."""
    q_arm = np.column_stack([log[c] for c in ARM_COLUMNS])
    base = np.column_stack([log["base_x"], log["base_y"], log["base_yaw"]])
    height = elbow_clearance(robot, q_arm, base)
    t = log["t"]
    figure, axis = plt.subplots(figsize=(10, 3.4), layout="constrained")
    shade_states(axis, t, log["paper_state"])
    _can_marks(axis, log)
    axis.plot(t, 1e3 * height, color="k", lw=1, label="elbow above the plate")
    axis.axhline(1e3 * strategy.elbow_clearance, color="tab:orange", ls="--", lw=0.9, label="kept clearance")
    axis.axhline(0.0, color="tab:red", lw=0.9, label="the plate's plane")
    least = float(np.nanmin(height)) if np.isfinite(height).any() else float("nan")
    axis.set_xlim(t[0], t[-1])
    axis.set_xlabel("time [s]")
    axis.set_ylabel("height [mm]")
    axis.set_title(f"Elbow clearance to the plate (least {1e3 * least:.0f} mm)", fontsize=10, loc="left")
    axis.legend(loc="upper right", fontsize=7, ncol=3)
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return least
