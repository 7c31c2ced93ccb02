"""Binding a skill to a robot: its tasks as task controllers, and the checks that need the robot.

What the file alone cannot tell is checked here, before anything moves, each error naming the
skill file and the line of the task or setting at fault: frames and joints the robot lacks, joint
groups, objectives that cannot be built, and every ``strategy.NAME`` or ``knowledge.NAME`` an
expression reads. A task becomes a :class:`~mobitasc.task.TaskController`; the skill runtime builds
each task twice, the live controller and one for solving joint goals on the model, so that solving
leaves the live controller's state as it was.
"""

from __future__ import annotations

import dataclasses

from mobitasc.errors import MobitascError, SkillError
from mobitasc.robots import ARM_JOINTS, BASE_JOINTS
from mobitasc.skill.spec import SkillSpec, TaskDef, Value, Vector
from mobitasc.task import ImpedanceConstraint, PIConstraint, TaskController, TaskSpec
from mobitasc.task.objectives import Manipulability, PlaneClearance, PreferredPosture

GROUPS = {"arm": ARM_JOINTS, "base": BASE_JOINTS}
OBJECTIVES = {
    "preferred_posture": PreferredPosture,
    "plane_clearance": PlaneClearance,
    "manipulability": Manipulability,
}


def joints_of(names: tuple[str, ...] | str, task: TaskDef, field: str) -> tuple[str, ...]:
    if isinstance(names, str):
        if names not in GROUPS:
            raise SkillError(
                f"{task.where}: tasks.{task.name}.{field}: {names!r}; groups: {', '.join(GROUPS)}, or a list of joints"
            )
        return GROUPS[names]
    return tuple(names)


def task_spec(task: TaskDef, robot) -> TaskSpec:
    try:
        return TaskSpec(
            robot,
            o1=task.o1,
            f1=task.f1,
            o2=task.o2,
            f2=task.f2,
            controlled_joints=joints_of(task.controlled, task, "controlled"),
            uncertain_joints=joints_of(task.uncertain, task, "uncertain"),
            outputs=task.outputs,
        )
    except SkillError:
        raise
    except MobitascError as error:
        raise SkillError(f"{task.where}: tasks.{task.name}: {error}") from None


def build_controller(task: TaskDef, robot, context) -> TaskController:
    """The task's controller with its objectives, their settings evaluated in ``context``."""
    controller = TaskController(task_spec(task, robot), solver=task.solver)
    for objective in task.objectives:
        if objective.when is not None and not objective.when(context):
            continue
        settings = {key: value(context) for key, value in objective.settings.items()}
        try:
            controller.add_objective(OBJECTIVES[objective.kind](controller.chain, **settings))
        except (MobitascError, TypeError) as error:
            raise SkillError(f"{objective.where}: tasks.{task.name}.objectives.{objective.kind}: {error}") from None
    return controller


def hold_controller(hold: dict, context) -> tuple[dict, dict]:
    """The skill's hold settings (position: impedance, angle: pi) evaluated once."""
    return tuple({key: value(context) for key, value in hold[part].settings.items()} for part in ("position", "angle"))


def hold_constraint(settings: tuple[dict, dict], angle: bool, reference: float):
    """The constraint that holds one output at ``reference``."""
    if angle:
        return PIConstraint(kp=settings[1]["kp"], ki=settings[1]["ki"], reference=reference)
    position = settings[0]
    return ImpedanceConstraint(
        M=position["M"], D=position["D"], K=position["K"], reference=reference, reference_rate=0.0
    )


def check_settings(spec: SkillSpec, strategy, knowledge) -> None:
    """Every strategy.NAME and knowledge.NAME an expression of the skill reads exists."""
    known = {
        "strategy": {field.name for field in dataclasses.fields(strategy)},
        "knowledge": {field.name for field in dataclasses.fields(knowledge)}
        | {name for name in dir(type(knowledge)) if isinstance(getattr(type(knowledge), name), property)},
    }
    for expression, where in spec_expressions(spec):
        for root, attribute in expression.attributes:
            if root in known and attribute not in known[root]:
                raise SkillError(
                    f"{where}: ${{{expression.text}}}: {root}.{attribute} is not a setting; "
                    f"{root} has {', '.join(sorted(known[root]))}"
                )


def check_constraints(spec: SkillSpec, context, hold: tuple[dict, dict]) -> None:
    """Each constraint whose settings the strategy and knowledge alone give, built now: its
    controller's own checks (M, D, K, gains) and the sign of a z force, before anything moves.

    The force of a force constraint is the environment's on f2 along the output: pressing onto a
    surface below f2 is a positive z force, so a negative one would pull the contact apart."""
    from mobitasc.skill.runtime import constraint_of  # the runtime builds them the same way

    for state in (*spec.states.values(), spec.safe_hold):
        for constraint in state.constraints:
            where = f"{constraint.where}: {state.name}.constraints.{constraint.output}"
            try:
                values = {key: value(context) for key, value in constraint.settings.items()}
            except (MobitascError, KeyError, TypeError, AttributeError, IndexError):
                continue  # it reads where the state begins or what an item recorded: checked when it runs
            if constraint.kind == "force" and constraint.output == "z" and values["force"] < 0:
                raise SkillError(
                    f"{where}.force: {values['force']!r} N pulls f2 off the surface; a force constraint's "
                    "force is the environment's on f2, positive when pressing down onto it"
                )
            try:
                constraint_of(constraint, values, constraint.output, 0.0, hold)
            except MobitascError as error:
                raise SkillError(f"{where}: {error}") from None


def spec_expressions(spec: SkillSpec):
    """Every (expression, where) of a skill."""

    def values(thing, where):
        if isinstance(thing, Value):
            if thing.expression is not None:
                yield thing.expression, thing.where or where
        elif isinstance(thing, Vector):
            for part in [thing.whole] if thing.whole is not None else thing.elements:
                yield from values(part, where)
        elif isinstance(thing, dict):
            for item in thing.values():
                yield from values(item, where)
        elif isinstance(thing, (list, tuple)):
            for item in thing:
                yield from values(item, where)
        elif dataclasses.is_dataclass(thing):
            at = getattr(thing, "where", where)
            for field in dataclasses.fields(thing):
                if field.name != "where":
                    yield from values(getattr(thing, field.name), at)
        elif hasattr(thing, "expressions"):  # a Template
            for expression in thing.expressions:
                yield expression, where

    yield from values(
        [spec.items, spec.parameters, spec.hold, spec.tasks, spec.states, spec.safe_hold, spec.expect], spec.where
    )
