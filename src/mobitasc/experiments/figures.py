"""Figures of a pick-and-place episode, after the paper's Figs. 7-9."""

from __future__ import annotations

import pathlib

import numpy as np

STATE_COLOURS = {1: "#f2f2f2", 2: "#e0ecf8", 3: "#fde9d9", 4: "#e2f0d9", 5: "#fff2cc", 6: "#ead1f5", 0: "#f4cccc"}


def _shade_states(axis, t: np.ndarray, state: np.ndarray) -> None:
    edges = np.flatnonzero(np.diff(state)) + 1
    starts = np.r_[0, edges]
    ends = np.r_[edges, len(t) - 1]
    for a, b in zip(starts, ends):
        axis.axvspan(t[a], t[b], color=STATE_COLOURS.get(int(state[a]), "white"), lw=0)
        axis.text(
            0.5 * (t[a] + t[b]),
            1.0,
            str(int(state[a])),
            transform=axis.get_xaxis_transform(),
            ha="center",
            va="bottom",
            fontsize=7,
        )


def plot_episode(table: np.ndarray, columns, transitions, strategy, out: pathlib.Path) -> None:
    """Write forces.png, velocities.png and base_path.png to ``out``.

    ``table`` has one row per control cycle with the named ``columns`` (the episode's LOG_COLUMNS);
    ``strategy`` (StrategyConfig) gives the thresholds drawn on the force plot.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    index = {name: i for i, name in enumerate(columns)}

    def column(name: str) -> np.ndarray:
        return table[:, index[name]]

    t, state = column("t"), column("paper_state")
    fig, axis = plt.subplots(figsize=(10, 4))
    _shade_states(axis, t, state)
    for name, label, colour in (
        ("fx", "x-force", "tab:blue"),
        ("fy", "y-force", "tab:green"),
        ("fz", "z-force", "tab:red"),
    ):
        axis.plot(t, column(name), label=label, color=colour, lw=1)
    axis.axhline(strategy.contact_force_z, color="tab:red", ls=":", lw=0.8)
    axis.axhline(strategy.force_reference_z, color="tab:red", ls="--", lw=0.8)
    axis.set_xlabel("time [s]")
    axis.set_ylabel("contact force on the plate [N]")
    axis.set_title("Forces with the state (numbers: paper states, 0 = safe hold)", fontsize=10)
    axis.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "forces.png", dpi=100)
    plt.close(fig)

    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    for axis in (top, bottom):
        _shade_states(axis, t, state)
    top.plot(t, column("base_vx"), label="base vx (true)", color="tab:blue")
    top.plot(t, column("base_vy"), label="base vy (true)", color="tab:green")
    top.plot(t, column("est_vx"), ":", label="vx (estimate)", color="tab:blue")
    top.plot(t, column("est_vy"), ":", label="vy (estimate)", color="tab:green")
    top.set_ylabel("base velocity [m/s]")
    top.legend(loc="upper right", fontsize=8)
    for name, label, colour in (("yd_x", "x", "tab:blue"), ("yd_y", "y", "tab:green"), ("yd_z", "z", "tab:red")):
        bottom.plot(t, column(name), label=label, color=colour, lw=1)
    bottom.set_ylabel("modified desired output velocity [m/s]")
    bottom.set_xlabel("time [s]")
    bottom.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "velocities.png", dpi=100)
    plt.close(fig)

    fig, axis = plt.subplots(figsize=(6, 6))
    x, y = column("base_x"), column("base_y")
    axis.plot(x, y, color="0.3", lw=1)
    for time_s, name in transitions:
        k = min(np.searchsorted(t, time_s), len(t) - 1)
        axis.plot(x[k], y[k], "o", ms=4)
        axis.annotate(name, (x[k], y[k]), fontsize=6)
    axis.set_aspect("equal")
    axis.set_xlabel("base x [m]")
    axis.set_ylabel("base y [m]")
    axis.set_title("Base path with the transitions", fontsize=10)
    fig.tight_layout()
    fig.savefig(out / "base_path.png", dpi=100)
    plt.close(fig)
