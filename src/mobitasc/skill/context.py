"""What a skill's expressions read: the context of one evaluation, the items, the outputs by name.

Names (see docs/skills.md): ``strategy`` and ``knowledge`` (the scenario's settings), ``items``
(the item places), ``item`` and ``previous`` (the current and the previous item: ``index``,
``place``, ``start_time`` and what ``record`` actions stored), ``recorded`` (what ``record_once``
stored), ``start_q`` (the joints when the skill started), ``q`` (now), ``time``; in a state,
``entry`` (the task's outputs where the state began); in a joint move's goals, ``start`` (the
task's outputs at the joints the solve starts from); in a transition, ``y`` (the outputs now),
``force`` (the tared contact force) and ``elapsed``. A skill's parameters are evaluated when an
expression first reads them, in the context of that evaluation.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mobitasc.errors import SkillError
from mobitasc.spatial import wrap_angle
from mobitasc.task.spec import ROTATIONAL


@dataclasses.dataclass
class ItemRecord:
    """What the skill knows and did for one item (the controller's side, no truth)."""

    index: int
    place: object  # the item's entry in the skill's items (a can's place on the stand)
    start_time: float
    release_time: float | None = None  # when the vacuum let go of it
    failure: str | None = None
    values: dict = dataclasses.field(default_factory=dict)  # what record actions stored

    def __getattr__(self, name: str):
        values = self.__dict__.get("values", {})
        if name in values:
            return values[name]
        raise SkillError(f"item {self.__dict__.get('index')}: {name!r} has not been recorded (record: {{{name}: ...}})")


class Recorded:
    def __init__(self, values: dict):
        self._values = values

    def __getattr__(self, name: str):
        if name in self._values:
            return self._values[name]
        raise SkillError(f"recorded.{name} has not been recorded yet (record_once: {{{name}: ...}})")


class Outputs:
    """A task's outputs by name (``entry.z``), by index (``entry[2]``), and ``position`` (x, y, z)."""

    __slots__ = ("names", "values")

    def __init__(self, values: np.ndarray, names: tuple[str, ...]):
        self.values, self.names = values, names

    def __getattr__(self, name: str):
        if name == "position":
            return self.values[:3].copy()
        try:
            return self.values[self.names.index(name)]
        except ValueError:
            raise SkillError(f"{name!r} is not an output of the task; outputs: {', '.join(self.names)}") from None

    def __getitem__(self, index):
        return self.values[index]


class Context(dict):
    """One evaluation's names; the skill's parameters computed when first read."""

    def __init__(self, skill, feedback, result=None):
        super().__init__(
            strategy=skill.strategy,
            knowledge=skill.knowledge,
            items=getattr(skill, "places", None),
            item=getattr(skill, "item", None),
            previous=skill.items[-2] if len(skill.items) > 1 else None,
            recorded=Recorded(skill.recorded),
            start_q=skill.start_q,
            q=None if feedback is None else feedback.q,
            time=None if feedback is None else feedback.time,
            elapsed=None if feedback is None else feedback.time - getattr(skill, "state_start", feedback.time),
            force=skill.sensing.contact_force,
        )
        if result is not None:
            self["y"] = Outputs(result.y, skill.active.spec.outputs)
            self["entry"] = skill.entry
        self._parameters = skill.spec.parameters

    def __missing__(self, name: str):
        if name in self._parameters:
            value = self[name] = self._parameters[name](self)
            return value
        raise KeyError(name)

    def __setattr__(self, name: str, value) -> None:
        if name.startswith("_"):
            super().__setattr__(name, value)
        else:
            self[name] = value


def unwrapped(goal: np.ndarray, start: np.ndarray, outputs: tuple[str, ...]) -> np.ndarray:
    """The goal's angles moved by whole turns to lie within pi of the start (the shortest way)."""
    goal = goal.copy()
    for i, name in enumerate(outputs):
        if name in ROTATIONAL:
            goal[i] = start[i] + wrap_angle(goal[i] - start[i])
    return goal
