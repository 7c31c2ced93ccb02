"""Monitors: the conditions that fire a skill's transitions, checked once a control cycle.

Each kind reads what the cycle gives (:class:`CycleView`): the tared contact force, the task's
outputs now and where the state began, the time in the state, the move, the gripper's vacuum, the
base estimate, posted events. Its thresholds are evaluated once, when the state is entered.

- ``force``: the contact force on an ``axis`` (plate frame, N) ``below`` or ``above`` a value, or
  departing by more than ``changes_by`` from its sliding level, the mean over the first ``window``
  seconds of the state (the friction of a sliding can; nothing fires during the window);
- ``moved``: an ``output`` travelled ``beyond`` a distance from where the state began;
- ``at``: an ``output`` within ``within`` of a ``value``;
- ``still``: the ``outputs`` (default x, y, z) slower than ``speed_below`` for ``for`` seconds;
- ``reached``: the move is done and its goal reached (positions within the leg's tolerance; joints
  within the joint move's); ``move_done``: the move's clock has run out;
- ``after``: more than ``seconds`` in the state; ``event``: ``name`` posted (``Skill.post``);
- ``holding``, ``base_known``, ``items_left``: true or false, as the gripper, the estimator and the
  skill's item list say;
- ``all``, ``any`` (a list), ``not`` (one): combinations.
Stateful kinds (the sliding level, ``still``) are updated every cycle, before any check, so that a
combination that stops early does not starve them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

AXES = {"x": 0, "y": 1, "z": 2}


class Signature(NamedTuple):
    keys: tuple[str, ...] = ()  # none: a flag (true/false)
    required: tuple[str, ...] = ()
    one_of: tuple[str, ...] = ()
    units: dict = {}
    outputs: bool = False  # reads the task's outputs (not in a joint-space move)


MONITORS = {
    "force": Signature(
        ("axis", "below", "above", "changes_by", "window"),
        ("axis",),
        ("below", "above", "changes_by"),
        {"below": "N", "above": "N", "changes_by": "N", "window": "s"},
    ),
    "moved": Signature(("output", "beyond"), ("output", "beyond"), (), {"beyond": "m"}, True),
    "at": Signature(
        ("output", "value", "within"), ("output", "value", "within"), (), {"value": "m", "within": "m"}, True
    ),
    "still": Signature(
        ("speed_below", "for", "outputs"), ("speed_below", "for"), (), {"speed_below": "m/s", "for": "s"}, True
    ),
    "reached": Signature(),
    "move_done": Signature(),
    "after": Signature(("seconds",), ("seconds",), (), {"seconds": "s"}),
    "event": Signature(("name",), ("name",)),
    "holding": Signature(),
    "base_known": Signature(),
    "items_left": Signature(),
}
MONITOR_NAMES = (*MONITORS, "all", "any", "not")


class CycleView:
    """What a cycle gives the monitors; the runtime refreshes it in place each cycle."""

    __slots__ = (
        "base_known",
        "dt",
        "elapsed",
        "entry",
        "events",
        "force",
        "holding",
        "items_left",
        "move_done",
        "reached",
        "y",
    )

    def __init__(self):
        self.elapsed, self.dt = 0.0, 0.0
        self.force = self.y = self.entry = None
        self.holding = self.base_known = self.items_left = self.move_done = self.reached = False
        self.events: set[str] = set()


class ForceBelow:
    def __init__(self, axis: int, value: float):
        self.axis, self.value = axis, value

    def check(self, view: CycleView) -> bool:
        return view.force[self.axis] < self.value


class ForceAbove(ForceBelow):
    def check(self, view: CycleView) -> bool:
        return view.force[self.axis] > self.value


class ForceChangesBy:
    """|F - level| > threshold after the window over which the level (running mean) is taken."""

    def __init__(self, axis: int, threshold: float, window: float):
        self.axis, self.threshold, self.window = axis, threshold, window
        self.level, self.samples = 0.0, 0

    def update(self, view: CycleView) -> None:
        if view.elapsed < self.window:
            self.samples += 1
            self.level += (view.force[self.axis] - self.level) / self.samples

    def check(self, view: CycleView) -> bool:
        return view.elapsed >= self.window and abs(view.force[self.axis] - self.level) > self.threshold


class Moved:
    def __init__(self, output: int, beyond: float):
        self.output, self.beyond = output, beyond

    def check(self, view: CycleView) -> bool:
        return abs(view.y[self.output] - view.entry[self.output]) > self.beyond


class At:
    def __init__(self, output: int, value: float, within: float):
        self.output, self.value, self.within = output, value, within

    def check(self, view: CycleView) -> bool:
        return abs(view.y[self.output] - self.value) <= self.within


class Still:
    """The outputs' speed (finite difference over one cycle, norm) below a bound for a duration."""

    def __init__(self, outputs: list[int], speed: float, duration: float):
        self.outputs, self.speed, self.duration = outputs, speed, duration
        self.previous: np.ndarray | None = None
        self.since = 0.0  # s below the bound, without a break

    def update(self, view: CycleView) -> None:
        now = view.y[self.outputs]
        if self.previous is not None and view.dt > 0:
            slow = math.dist(now, self.previous) / view.dt < self.speed
            self.since = self.since + view.dt if slow else 0.0
        self.previous = now

    def check(self, view: CycleView) -> bool:
        return self.since >= self.duration


class Flag:
    def __init__(self, attribute: str, value: bool):
        self.attribute, self.value = attribute, value

    def check(self, view: CycleView) -> bool:
        return getattr(view, self.attribute) == self.value


class After:
    def __init__(self, seconds: float):
        self.seconds = seconds

    def check(self, view: CycleView) -> bool:
        return view.elapsed > self.seconds


class Event:
    def __init__(self, name: str):
        self.name = name

    def check(self, view: CycleView) -> bool:
        return self.name in view.events


class All:
    def __init__(self, children):
        self.children = children

    def check(self, view: CycleView) -> bool:
        return all(child.check(view) for child in self.children)


class Any(All):
    def check(self, view: CycleView) -> bool:
        return any(child.check(view) for child in self.children)


class Not:
    def __init__(self, child):
        self.child = child

    def check(self, view: CycleView) -> bool:
        return not self.child.check(view)


FLAGS = {
    "reached": "reached",
    "move_done": "move_done",
    "holding": "holding",
    "base_known": "base_known",
    "items_left": "items_left",
}


def build_monitor(spec, context, output_index, stateful: list):
    """The monitor a MonitorSpec describes, its thresholds evaluated in ``context``; stateful ones
    are appended to ``stateful`` (the runtime updates them each cycle)."""
    kind, settings = spec.kind, spec.settings
    if kind in ("all", "any"):
        return (All if kind == "all" else Any)(
            [build_monitor(c, context, output_index, stateful) for c in spec.children]
        )
    if kind == "not":
        return Not(build_monitor(spec.children[0], context, output_index, stateful))
    if kind in FLAGS:
        return Flag(FLAGS[kind], settings["value"])

    def number(key):
        return float(settings[key](context))

    if kind == "force":
        axis = AXES[settings["axis"]]
        if "below" in settings:
            return ForceBelow(axis, number("below"))
        if "above" in settings:
            return ForceAbove(axis, number("above"))
        monitor = ForceChangesBy(axis, number("changes_by"), number("window") if "window" in settings else 0.3)
    elif kind == "moved":
        return Moved(output_index(settings["output"]), number("beyond"))
    elif kind == "at":
        return At(output_index(settings["output"]), number("value"), number("within"))
    elif kind == "after":
        return After(number("seconds"))
    elif kind == "event":
        return Event(settings["name"])
    else:  # still
        outputs = [output_index(name) for name in settings.get("outputs", ("x", "y", "z"))]
        monitor = Still(outputs, number("speed_below"), number("for"))
    stateful.append(monitor)
    return monitor
