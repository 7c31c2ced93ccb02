"""The paper's Figs. 7-9 for each can: the forces with the states, the base velocity with the
control signals, and the base path coloured by state with its transitions."""

from __future__ import annotations

import numpy as np

from mobitasc.experiments.figures.layout import (
    FORCE_COLOURS,
    STATE_COLOURS,
    EpisodeLog,
    draw_state_strip,
    place_labels,
    shade_states,
    state_legend_handles,
    state_spans,
)


def plot_forces(plt, log: EpisodeLog, strategy, path) -> None:
    """Fig. 7 per can: the state sequence above the F/T forces, with the contact threshold (-4 N) and
    the force reference (-5 N) of the z search."""
    cans = log.cans()
    figure = plt.figure(figsize=(10, 3.6 * len(cans)), layout="constrained")
    grid = figure.add_gridspec(2 * len(cans), 1, height_ratios=[1, 3] * len(cans))
    for k, (can, rows) in enumerate(cans):
        t, state = log["t"][rows], log["paper_state"][rows]
        strip = figure.add_subplot(grid[2 * k])
        axis = figure.add_subplot(grid[2 * k + 1], sharex=strip)
        draw_state_strip(strip, t, state)
        strip.set_title(f"can {can + 1}: forces with the state", fontsize=10, loc="left")
        strip.tick_params(labelbottom=False)
        shade_states(axis, t, state)
        for name in "xyz":
            axis.plot(t, log[f"f{name}"][rows], color=FORCE_COLOURS[name], lw=1, label=f"{name}-force")
        for level, style, what in (
            (strategy.contact_force_z, ":", "contact threshold"),
            (strategy.force_reference_z, "--", "z reference"),
        ):
            axis.axhline(level, color=FORCE_COLOURS["z"], ls=style, lw=0.9)
            axis.annotate(
                f"{what} {level:g} N",
                (1.0, level),
                xycoords=("axes fraction", "data"),
                xytext=(4, 0),
                textcoords="offset points",
                va="center",
                fontsize=7,
                color=FORCE_COLOURS["z"],
                annotation_clip=False,
            )
        axis.set_ylabel("force [N]")
        axis.legend(loc="upper left", fontsize=7, ncol=3)
        axis.set_xlim(t[0], t[-1])
    axis.set_xlabel("time [s]")
    figure.savefig(path, dpi=90)
    plt.close(figure)


def plot_velocities(plt, log: EpisodeLog, strategy, path) -> None:
    """Fig. 8 per can: the base velocity (true and estimated) above the control signals, the modified
    desired output velocities of (1); on a scale linear around zero, so that the search velocities
    read as clearly as the approach's. Joint-space moves (hatched) have no task output."""
    from matplotlib.ticker import FixedLocator

    cans = log.cans()
    search = max(strategy.search_speed_z, strategy.search_speed_xy)
    threshold = 2.5 * search  # linear within +-threshold, logarithmic beyond
    no_output = log.in_joint_move()
    figure, axes = plt.subplots(2 * len(cans), 1, figsize=(10, 5.4 * len(cans)), layout="constrained")
    axes = np.atleast_1d(axes)
    for k, (can, rows) in enumerate(cans):
        t, state, hatch = log["t"][rows], log["paper_state"][rows], no_output[rows]
        top, bottom = axes[2 * k], axes[2 * k + 1]
        for axis in (top, bottom):
            shade_states(axis, t, state, hatch)
            axis.set_xlim(t[0], t[-1])
        for name in "xy":
            colour = FORCE_COLOURS[name]
            top.plot(t, log[f"base_v{name}"][rows], color=colour, lw=1, label=f"{name}-velocity (true)")
            top.plot(t, log[f"est_v{name}"][rows], ":", color=colour, lw=1, label=f"{name}-velocity (estimate)")
        top.set_ylabel("base velocity [m/s]")
        top.set_title(f"can {can + 1}: base velocity and control signals", fontsize=10, loc="left")
        top.legend(loc="upper left", fontsize=7, ncol=4)
        for name in "xyz":
            signal = np.where(hatch, np.nan, log[f"yd_{name}"][rows])
            bottom.plot(t, signal, color=FORCE_COLOURS[name], lw=1, label=name)
        bottom.set_yscale("symlog", linthresh=threshold, linscale=2.0)
        ticks = [-0.3, -0.1, -2 * search, -search, 0.0, search, 2 * search, 0.1, 0.3]
        bottom.yaxis.set_major_locator(FixedLocator(ticks))
        bottom.set_yticklabels([f"{v:g}" for v in ticks], fontsize=7)
        for level in (-search, search):
            bottom.axhline(level, color="0.4", ls=":", lw=0.7)
        bottom.set_ylim(-0.4, 0.4)
        bottom.set_ylabel("control signal [m/s]")
        bottom.legend(loc="upper left", fontsize=7, ncol=3, title=f"search: {search:g} m/s", title_fontsize=7)
    axes[-1].set_xlabel("time [s]")
    figure.savefig(path, dpi=90)
    plt.close(figure)


def transitions_in(log: EpisodeLog, rows: slice) -> list[int]:
    """Row indices (into the whole log) where the state changes within ``rows``, its first row included."""
    phase = log["phase"][rows]
    return [rows.start, *(rows.start + np.flatnonzero(np.diff(phase)) + 1)]


def plot_base_path(plt, log: EpisodeLog, path) -> list:
    """Fig. 9 per can: the base's true path coloured by paper state, each state change marked and
    labelled with the state entered (labels placed apart); returns the labels (annotations)."""
    cans = log.cans()
    columns = min(3, len(cans))
    lines = -(-len(cans) // columns)
    figure, axes = plt.subplots(lines, columns, figsize=(4.6 * columns, 4.6 * lines + 0.6), layout="constrained")
    axes = np.atleast_1d(axes).ravel()
    x, y, paper = log["base_x"], log["base_y"], log["paper_state"]
    pending = []
    for axis, (can, rows) in zip(axes, cans):
        t = log["t"][rows]
        for start, end, number in state_spans(t, paper[rows]):
            a = rows.start + int(np.searchsorted(t, start))
            b = rows.start + int(np.searchsorted(t, end)) + 1
            axis.plot(x[a:b], y[a:b], color=STATE_COLOURS.get(number, "k"), lw=1.6)
        marks = [k for k in transitions_in(log, rows) if np.isfinite(x[k]) and np.isfinite(y[k])]
        colours = [STATE_COLOURS.get(int(paper[k]), "k") for k in marks]
        axis.scatter(x[marks], y[marks], s=16, c=colours, edgecolors="k", linewidths=0.5, zorder=3)
        axis.set_aspect("equal", adjustable="datalim")
        axis.margins(0.25)
        axis.set_title(f"can {can + 1}", fontsize=10)
        axis.set_xlabel("base x [m]")
        axis.set_ylabel("base y [m]")
        texts = [f"{int(paper[k])} {log.phase_name(log['phase'][k])}" for k in marks]
        pending.append((axis, [(x[k], y[k]) for k in marks], texts, colours))
    for axis in axes[len(cans) :]:
        axis.set_visible(False)
    figure.legend(handles=state_legend_handles(), loc="outside lower center", ncol=7, fontsize=8)
    figure.canvas.draw()  # the layout settles first, then stays: the labels are placed on it
    figure.set_layout_engine("none")
    labels = [place_labels(axis, points, texts, colours=colours) for axis, points, texts, colours in pending]
    figure.savefig(path, dpi=90)
    plt.close(figure)
    return labels
