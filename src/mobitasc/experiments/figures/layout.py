"""What every figure of an episode shares: the log's columns by name, the cans' stretches of it, the
paper states' colours and shading, and labels placed so that none overlaps another."""

from __future__ import annotations

import math

import numpy as np

# The paper's states (Fig. 5) and 0, the safe hold.
STATE_COLOURS = {
    0: "#d62728",
    1: "#7f7f7f",
    2: "#1f77b4",
    3: "#ff7f0e",
    4: "#2ca02c",
    5: "#9467bd",
    6: "#8c564b",
}
STATE_MEANING = {
    0: "safe hold",
    1: "pick",
    2: "to the plate",
    3: "contact z",
    4: "contact y",
    5: "contact x",
    6: "release",
}
FORCE_COLOURS = {"x": "tab:blue", "y": "tab:green", "z": "tab:red"}  # as the paper's Figs. 7 and 8


class EpisodeLog:
    """The log table (one row per control cycle) with its columns by name."""

    def __init__(self, table: np.ndarray, columns, state_names=(), joint_moves=()):
        self.table = table
        self.index = {name: i for i, name in enumerate(columns)}
        self.state_names = tuple(state_names)  # the phase column's names, in its order
        self.joint_moves = frozenset(joint_moves)  # phase indices of joint-space moves (no task output)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.table[:, self.index[name]]

    def has(self, *names: str) -> bool:
        return all(name in self.index for name in names)

    def cans(self) -> list[tuple[int, slice]]:
        """Each can's stretch of rows: from its first cycle up to the next can's (a can's return included)."""
        can = self["can"]
        starts = np.r_[0, np.flatnonzero(np.diff(can)) + 1]
        ends = np.r_[starts[1:], len(can)]
        return [(int(can[a]), slice(int(a), int(b))) for a, b in zip(starts, ends)]

    def phase_name(self, phase: float) -> str:
        k = int(phase)
        return self.state_names[k] if 0 <= k < len(self.state_names) else str(k)

    def in_joint_move(self) -> np.ndarray:
        """Per row: whether the state is a joint-space move (the robot's own control; no task output)."""
        return np.isin(self["phase"].astype(int), list(self.joint_moves))


def state_spans(t: np.ndarray, state: np.ndarray) -> list[tuple[float, float, int]]:
    """(start, end, state) of each stretch of one state."""
    if len(t) == 0:
        return []
    edges = np.flatnonzero(np.diff(state)) + 1
    starts, ends = np.r_[0, edges], np.r_[edges, len(t) - 1]
    return [(float(t[a]), float(t[b]), int(state[a])) for a, b in zip(starts, ends)]


def shade_states(axis, t: np.ndarray, state: np.ndarray, hatch_rows: np.ndarray | None = None) -> None:
    """Tint the background by paper state; ``hatch_rows`` (bool per row): hatch those stretches."""
    for start, end, number in state_spans(t, state):
        axis.axvspan(start, end, color=STATE_COLOURS.get(number, "white"), alpha=0.10, lw=0)
    if hatch_rows is not None:
        for start, end, hatched in state_spans(t, hatch_rows.astype(int)):
            if hatched:
                axis.axvspan(start, end, facecolor="none", edgecolor="0.6", hatch="//", lw=0)


def draw_state_strip(axis, t: np.ndarray, state: np.ndarray) -> None:
    """The paper's state sequence above its plot: the state number over time, as a step line."""
    shade_states(axis, t, state)
    axis.step(t, state, where="post", color="k", lw=1.2)
    axis.set_ylim(-0.5, 6.5)
    axis.set_yticks(range(7))
    axis.set_ylabel("state", fontsize=8)
    axis.tick_params(labelsize=7)
    axis.grid(axis="y", color="0.85", lw=0.5)


def state_legend_handles():
    from matplotlib.patches import Patch

    return [Patch(color=STATE_COLOURS[k], label=f"{k} {STATE_MEANING[k]}") for k in (1, 2, 3, 4, 5, 6, 0)]


def _candidate_offsets() -> list[tuple[float, float]]:
    """Text offsets in points around a point: near it first, then a ladder of lines above and below
    it on either side (labels of points close together stack), then circles farther out (a leader
    line then ties each to its point)."""
    offsets = [
        (7 * math.cos(a), 7 * math.sin(a)) for a in np.linspace(math.pi / 4, 2 * math.pi + math.pi / 4, 8, False)
    ]
    for step in range(1, 16):
        for side in (8, -8):
            offsets += [(side, 10 * step), (side, -10 * step)]
    for radius in (40, 60, 80, 110):
        offsets += [(radius * math.cos(a), radius * math.sin(a)) for a in np.linspace(0, 2 * math.pi, 16, False)]
    return offsets


def text_box(note, renderer):
    """A label's own extent in pixels (an annotation's includes its leader line, which may cross)."""
    from matplotlib.text import Text

    note.update_positions(renderer)  # where the offset puts the text (done by a draw, else)
    return Text.get_window_extent(note, renderer)


def place_labels(axis, points, texts, fontsize: float = 8, colours=None) -> list:
    """Annotate each point with its text where the text overlaps no label placed before it (nor
    leaves the axes), trying offsets ever farther out; returns the annotations."""
    figure = axis.figure
    figure.canvas.draw()
    renderer = figure.canvas.get_renderer()
    frame = axis.get_window_extent(renderer)
    placed, boxes = [], []
    for k, ((x, y), text) in enumerate(zip(points, texts)):
        colour = "k" if colours is None else colours[k]
        choice = None
        for dx, dy in _candidate_offsets():
            far = math.hypot(dx, dy) > 10
            note = axis.annotate(
                text,
                (x, y),
                xytext=(dx, dy),
                textcoords="offset points",
                fontsize=fontsize,
                color=colour,
                ha="left" if dx >= 0 else "right",
                va="bottom" if dy >= 0 else "top",
                arrowprops={"arrowstyle": "-", "color": "0.5", "lw": 0.5} if far else None,
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.8},
            )
            box = text_box(note, renderer)
            inside = frame.x0 <= box.x0 and box.x1 <= frame.x1 and frame.y0 <= box.y0 and box.y1 <= frame.y1
            if inside and not any(box.overlaps(other) for other in boxes):
                choice = note
                break
            note.remove()
        if choice is not None:  # no free place at all: the point keeps its marker, unlabelled
            placed.append(choice)
            boxes.append(text_box(choice, renderer))
    return placed
