"""A skill, as specified: its tasks, states, transitions, monitors, actions and moves (what a file says).

These are plain records; :mod:`mobitasc.skill.reader` builds them from YAML (or Python data with the
same names) and checks them, :mod:`mobitasc.skill.runtime` runs them. Every record keeps ``where``,
the file and line it came from, for the errors that only show when the skill is bound to a robot.
Values are :class:`Value`: a number, a vector or a compiled ``${...}`` expression.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from mobitasc.skill.expressions import Expression, Template


@dataclasses.dataclass(frozen=True)
class Where:
    file: str
    line: int

    def __str__(self) -> str:
        return f"{self.file}:{self.line}" if self.line else self.file  # data built in Python has no lines


class Value:
    """A setting of a skill: a constant, or an expression evaluated in the context it is used in."""

    def __init__(self, raw: Any, expression: Expression | None, where: Where | None = None):
        self.raw, self.expression, self.where = raw, expression, where  # where: the line it was written on

    def __call__(self, context) -> Any:
        return self.raw if self.expression is None else self.expression(context)

    @property
    def roots(self) -> set[str]:
        return set() if self.expression is None else self.expression.roots

    def __repr__(self) -> str:
        return repr(self.expression if self.expression is not None else self.raw)


class Vector:
    """A vector written element by element (``[x, ${...}, 0.0]``) or as one expression."""

    def __init__(self, elements: list[Value] | None, whole: Value | None):
        self.elements, self.whole = elements, whole

    def __call__(self, context) -> list[float]:
        if self.whole is not None:
            return [float(v) for v in self.whole(context)]
        return [float(element(context)) for element in self.elements]

    @property
    def roots(self) -> set[str]:
        parts = [self.whole] if self.whole is not None else self.elements
        return set().union(*(part.roots for part in parts))


@dataclasses.dataclass
class ObjectiveSpec:
    kind: str  # a key of mobitasc.skill.bind.OBJECTIVES
    settings: dict[str, Value | Vector]
    when: Value | None
    where: Where


@dataclasses.dataclass
class TaskDef:
    """Which chain a state runs: iTaSC's frames, the joints, the outputs, the solver, the null space."""

    name: str
    o1: str
    f1: str
    o2: str
    f2: str
    controlled: tuple[str, ...] | str  # joint names, or a group of the robot ("arm", "base")
    uncertain: tuple[str, ...] | str
    outputs: tuple[str, ...]
    solver: str
    objectives: list[ObjectiveSpec]
    where: Where


@dataclasses.dataclass
class ConstraintSpec:
    """One output's constraint controller in a state: hold (the skill's hold controller where the
    state began), velocity, force, impedance or pi, with its settings."""

    output: str  # a task output, or "all"
    kind: str
    settings: dict[str, Value]
    where: Where


@dataclasses.dataclass
class Leg:
    """One leg of a Cartesian move: to ``to`` (six outputs, or some of them, the rest staying where the
    state began), over ``time`` s or at ``speed`` m/s (at least ``min_time`` s)."""

    to: Vector | dict[str, Value]
    time: Value | None
    speed: Value | None
    min_time: Value | None
    tolerance: float  # m: the leg ends once done and the positions are this close to its goal
    where: Where


@dataclasses.dataclass
class JointMoveSpec:
    """A joint-space move (the robot's own position control) to joints solved on the model: each goal
    of ``task``'s outputs solved in turn, the first from ``start``, each next from the last solution.
    ``settle``: how long (s, on the model) each solve goes on once the outputs reach the goal, so that
    the task's null-space objectives settle the redundancy. ``posture_goal``: the goal whose solved
    joints become the preferred posture of ``task``: for the move's later goals, and for its live
    controller from this move on (None: the posture stays as the task set it)."""

    task: str
    start: Vector
    goals: list[Vector]
    time: Value
    gain: float  # 1/s: the position feedback on the joint trajectory
    tolerance: float  # rad: reached once done and every joint this close to its goal
    settle: Value | None
    posture_goal: int | None
    where: Where


@dataclasses.dataclass
class ActionSpec:
    kind: str  # vacuum, tare, record, record_once, next_item
    settings: dict[str, Value]
    where: Where


@dataclasses.dataclass
class MonitorSpec:
    kind: str  # a key of mobitasc.skill.monitors.MONITORS, or all / any / not
    settings: dict[str, Any]
    children: list[MonitorSpec]
    where: Where


@dataclasses.dataclass
class TransitionSpec:
    when: MonitorSpec
    to: str | None  # the next state; None: ``fail``
    fail: Template | None  # the safe hold, with this reason
    do: list[ActionSpec]
    where: Where


@dataclasses.dataclass
class StateSpec:
    name: str
    number: int  # the paper's state number (Fig. 5) shown in logs and figures
    task: str | None  # None in a joint-space move
    constraints: list[ConstraintSpec]
    move: list[Leg]
    joint_move: JointMoveSpec | None
    on_entry: list[ActionSpec]
    on_exit: list[ActionSpec]
    transitions: list[TransitionSpec]
    holding: bool  # the item must stay held (safety: lost can)
    needs_base: bool  # the task acts on the base estimate (safety: pose uncertainty)
    contact: bool  # in contact: the F/T tare is frozen and the force on f2 goes to the task
    final: bool
    outcome: str | None  # a final state's outcome
    where: Where


@dataclasses.dataclass
class SkillSpec:
    name: str
    file: str
    description: str
    items: Value  # the list of item places the skill works through (e.g. the cans on the stand)
    parameters: dict[str, Value]
    hold: dict[str, ConstraintSpec]  # "position" and "angle": how a state holds an output
    tasks: dict[str, TaskDef]
    states: dict[str, StateSpec]
    initial: str
    safe_hold: StateSpec
    expect: dict[str, Any]
    where: Where
