"""Reading a skill: YAML (or the same names as Python data) into a checked :class:`SkillSpec`.

Every mistake that can be seen in the file is an error before anything moves, one line naming the
file, the line, the field and what is allowed (:class:`~mobitasc.errors.SkillError`): unknown keys,
outputs, monitor kinds and actions; transitions to missing states, states no transition reaches,
states with no way out, no final state; expressions that are not allowed or read unknown names;
values of the wrong unit or sign where the file shows them (an angle past 2 pi, a distance past
10 m, a speed past 2 m/s); a force constraint in a state not marked ``contact``. What needs the
robot (frames, joints, objectives, the settings an expression reads) is checked when the skill is
bound (:mod:`mobitasc.skill.bind`).
"""

from __future__ import annotations

import math
import pathlib
from typing import Any

from mobitasc.errors import SkillError
from mobitasc.settings_file import StrictLoader, read_settings
from mobitasc.skill.expressions import ExpressionError, Template, expression_of, is_expression
from mobitasc.skill.monitors import MONITOR_NAMES, MONITORS
from mobitasc.skill.spec import (
    ActionSpec,
    ConstraintSpec,
    JointMoveSpec,
    Leg,
    MonitorSpec,
    ObjectiveSpec,
    SkillSpec,
    StateSpec,
    TaskDef,
    TransitionSpec,
    Value,
    Vector,
    Where,
)
from mobitasc.task.spec import FEATURE_NAMES, ROTATIONAL

SHIPPED = pathlib.Path(__file__).resolve().parent.parent / "skills"
# The names an expression may read, by where it stands (parameters are added per skill).
_ANYWHERE = {"strategy", "knowledge", "item", "previous", "recorded", "start_q", "items", "time"}
NAMES = {
    "setup": _ANYWHERE,
    "state": _ANYWHERE | {"entry", "q"},
    "joint_move": _ANYWHERE | {"start", "q"},
    "transition": _ANYWHERE | {"entry", "q", "y", "force", "elapsed"},
}
CONSTRAINT_KINDS = {
    "velocity": ("velocity",),
    "force": ("force", "M", "D"),
    "impedance": ("reference", "M", "D", "K"),
    "pi": ("reference", "kp", "ki"),
}
ACTIONS = {
    "vacuum": "on or off",
    "tare": "",
    "record": "{name: value}",
    "record_once": "{name: value}",
    "next_item": "",
}
OBJECTIVE_KINDS = ("preferred_posture", "plane_clearance", "manipulability")
MAX_ANGLE, MAX_DISTANCE, MAX_SPEED, MAX_FORCE = 2 * math.pi, 10.0, 2.0, 200.0


class LineLoader(StrictLoader):
    """The strict loader, keeping each mapping's and each key's line."""

    def construct_mapping(self, node, deep=False):
        mapping = Located(super().construct_mapping(node, deep=True))
        mapping.line = node.start_mark.line + 1
        mapping.lines = {
            self.construct_object(key, deep=True): key.start_mark.line + 1
            for key, _ in node.value
            if key.tag != "tag:yaml.org,2002:merge"
        }
        return mapping

    def construct_sequence(self, node, deep=False):
        sequence = LocatedList(super().construct_sequence(node, deep=True))
        sequence.line = node.start_mark.line + 1
        sequence.lines = [item.start_mark.line + 1 for item in node.value]
        return sequence


LineLoader.add_constructor("tag:yaml.org,2002:map", LineLoader.construct_mapping)
LineLoader.add_constructor("tag:yaml.org,2002:seq", LineLoader.construct_sequence)


class Located(dict):
    line = 0
    lines: dict = {}


class LocatedList(list):
    line = 0
    lines: list = []


def skill_path(name_or_path: str | pathlib.Path) -> pathlib.Path:
    """A shipped skill by its name (``pick_and_place``), else the path as given."""
    path = pathlib.Path(name_or_path)
    shipped = SHIPPED / f"{name_or_path}.yaml"
    if path.suffix not in (".yaml", ".yml") and shipped.is_file():
        return shipped
    return path


def shipped_skills() -> list[str]:
    return sorted(path.stem for path in SHIPPED.glob("*.yaml"))


def load_skill(name_or_path: str | pathlib.Path) -> SkillSpec:
    """Read and check a skill file (a shipped skill by its name); SkillError naming file and line."""
    path = skill_path(name_or_path)
    if not path.exists():
        raise SkillError(
            f"skill {str(name_or_path)!r}: no such file; the shipped skills are {', '.join(shipped_skills())}"
        )
    data = read_settings(path, "skill", SkillError, loader=LineLoader)
    return build_skill(data, str(path))


def build_skill(data: Any, file: str = "<skill>") -> SkillSpec:
    """A checked SkillSpec from YAML data or Python dicts and lists with the same names."""
    return _Reader(file).skill(data)


class _Reader:
    def __init__(self, file: str):
        self.file = file
        self.parameters: set[str] = set()

    # --- helpers ---------------------------------------------------------------------------
    def where(self, node, key=None) -> Where:
        if key is not None and isinstance(node, Located):
            return Where(self.file, node.lines.get(key, node.line))
        if isinstance(key, int) and isinstance(node, LocatedList) and key < len(node.lines):
            return Where(self.file, node.lines[key])
        return Where(self.file, getattr(node, "line", 0))

    def fail(self, where: Where, field: str, message: str):
        raise SkillError(f"{where}: {field}: {message}")

    def mapping(self, node, field: str, where: Where, allowed: tuple[str, ...], required: tuple[str, ...] = ()):
        if not isinstance(node, dict):
            self.fail(where, field, f"{node!r} must be a mapping with keys {', '.join(allowed)}")
        for key in node:
            if key not in allowed:
                self.fail(self.where(node, key), f"{field}.{key}", f"unknown key; allowed: {', '.join(allowed)}")
        for key in required:
            if key not in node:
                self.fail(where, field, f"{key!r} is missing")
        return node

    def names(self, place: str) -> set[str]:
        return NAMES[place] | self.parameters

    def value(self, raw, field: str, where: Where, place: str, unit: str | None = None) -> Value:
        try:
            expression = expression_of(raw, self.names(place))
        except ExpressionError as error:
            self.fail(where, field, str(error))
        if expression is None:
            if isinstance(raw, bool) or not isinstance(raw, (int, float)):
                self.fail(where, field, f"{raw!r} must be a number or a ${{...}} expression")
            self.check_unit(raw, field, where, unit)
        return Value(raw, expression)

    def check_unit(self, number: float, field: str, where: Where, unit: str | None) -> None:
        if not math.isfinite(number):
            self.fail(where, field, f"{number!r} must be finite")
        bound = {"rad": MAX_ANGLE, "m": MAX_DISTANCE, "m/s": MAX_SPEED, "N": MAX_FORCE}.get(unit or "")
        if bound is not None and abs(number) > bound:
            self.fail(where, field, f"{number!r} {unit} is beyond +-{bound:g} {unit}; is it in the wrong unit?")

    def vector(self, raw, field: str, where: Where, place: str, units=None) -> Vector:
        if isinstance(raw, (list, tuple)):
            units = units or [None] * len(raw)
            return Vector(
                [
                    self.value(e, f"{field}[{i}]", self.where(raw, i), place, u)
                    for i, (e, u) in enumerate(zip(raw, units))
                ],
                None,
            )
        value = self.value(raw, field, where, place)
        if value.expression is None:
            self.fail(where, field, f"{raw!r} must be a list or a ${{...}} expression")
        return Vector(None, value)

    # --- the skill ---------------------------------------------------------------------------
    def skill(self, data) -> SkillSpec:
        where = self.where(data)
        top = (
            "skill",
            "description",
            "items",
            "parameters",
            "hold",
            "tasks",
            "initial",
            "safe_hold",
            "states",
            "expect",
        )
        self.mapping(data, "skill file", where, top, ("skill", "tasks", "states", "initial", "hold", "safe_hold"))
        self.parameters = set(data.get("parameters") or {})
        parameters = {
            name: self.value(raw, f"parameters.{name}", self.where(data["parameters"], name), "state")
            for name, raw in (data.get("parameters") or {}).items()
        }
        hold = self.hold(data["hold"], self.where(data, "hold"))
        tasks = {
            name: self.task(name, raw, self.where(data["tasks"], name))
            for name, raw in self.mapping(
                data["tasks"], "tasks", self.where(data, "tasks"), tuple(data["tasks"])
            ).items()
        }
        if not tasks:
            self.fail(self.where(data, "tasks"), "tasks", "a skill needs at least one task")
        states_node = data["states"]
        if not isinstance(states_node, dict) or not states_node:
            self.fail(self.where(data, "states"), "states", "must be a mapping of state names to states")
        states = {
            name: self.state(name, raw, self.where(states_node, name), tasks) for name, raw in states_node.items()
        }
        safe_hold = self.state("safe_hold", data["safe_hold"], self.where(data, "safe_hold"), tasks, safe=True)
        initial = data["initial"]
        if initial not in states:
            self.fail(
                self.where(data, "initial"), "initial", f"{initial!r} is not a state; states: {', '.join(states)}"
            )
        self.check_graph(states, initial)
        items = data.get("items", 1)
        if isinstance(items, int) and not isinstance(items, bool) and items > 0:
            items_value = Value([None] * items, None)
        elif is_expression(items):
            items_value = self.value(items, "items", self.where(data, "items"), "setup")
        else:
            self.fail(
                self.where(data, "items"),
                "items",
                f"{items!r}: a count, or a ${{...}} expression giving the list of item places",
            )
        return SkillSpec(
            name=str(data["skill"]),
            file=self.file,
            description=str(data.get("description", "")),
            items=items_value,
            parameters=parameters,
            hold=hold,
            tasks=tasks,
            states=states,
            initial=initial,
            safe_hold=safe_hold,
            expect=self.expect(data.get("expect") or {}, self.where(data, "expect"), states),
            where=where,
        )

    def hold(self, node, where: Where) -> dict[str, ConstraintSpec]:
        self.mapping(node, "hold", where, ("position", "angle"), ("position", "angle"))
        hold = {}
        for key in ("position", "angle"):
            spec = self.constraint(key, node[key], self.where(node, key), "hold", allow_hold=False)
            if spec.kind not in ("impedance", "pi"):
                self.fail(self.where(node, key), f"hold.{key}", "must be an impedance or pi controller")
            hold[key] = spec
        return hold

    def task(self, name: str, node, where: Where) -> TaskDef:
        keys = ("o1", "f1", "o2", "f2", "controlled", "uncertain", "outputs", "solver", "objectives")
        self.mapping(node, f"tasks.{name}", where, keys, ("f1", "f2", "controlled"))
        outputs = tuple(node.get("outputs", FEATURE_NAMES))
        for output in outputs:
            if output not in FEATURE_NAMES:
                self.fail(
                    self.where(node, "outputs"),
                    f"tasks.{name}.outputs",
                    f"{output!r}; allowed: {', '.join(FEATURE_NAMES)}",
                )
        solver = node.get("solver", "qp")
        if solver not in ("qp", "pseudoinverse"):
            self.fail(self.where(node, "solver"), f"tasks.{name}.solver", f"{solver!r}; allowed: qp, pseudoinverse")
        objectives = []
        for i, raw in enumerate(node.get("objectives") or []):
            at = self.where(node["objectives"], i)
            if not isinstance(raw, dict) or len(raw) != 1:
                self.fail(at, f"tasks.{name}.objectives[{i}]", f"one of {', '.join(OBJECTIVE_KINDS)} with its settings")
            ((kind, settings),) = raw.items()
            if kind not in OBJECTIVE_KINDS:
                self.fail(at, f"tasks.{name}.objectives[{i}]", f"{kind!r}; allowed: {', '.join(OBJECTIVE_KINDS)}")
            settings = dict(settings or {})
            when = settings.pop("when", None)
            objectives.append(
                ObjectiveSpec(
                    kind,
                    {
                        key: self.setting(raw_value, f"tasks.{name}.objectives[{i}].{kind}.{key}", at)
                        for key, raw_value in settings.items()
                    },
                    None if when is None else self.value(when, f"tasks.{name}.objectives[{i}].when", at, "setup"),
                    at,
                )
            )
        joints = {}
        for key in ("controlled", "uncertain"):
            raw = node.get(key, ())
            joints[key] = raw if isinstance(raw, str) else tuple(raw)
        return TaskDef(
            name,
            node.get("o1", node["f1"]),
            node["f1"],
            node.get("o2", node["f2"]),
            node["f2"],
            joints["controlled"],
            joints["uncertain"],
            outputs,
            solver,
            objectives,
            where,
        )

    def setting(self, raw, field: str, where: Where) -> Value | Vector:
        """An objective's setting: a vector, a number or expression, or a name (a frame, checked when bound)."""
        if isinstance(raw, list):
            return self.vector(raw, field, where, "setup")
        if isinstance(raw, str) and not is_expression(raw):
            return Value(raw, None)
        value = self.value(raw, field, where, "setup")
        return Vector(None, value) if field.endswith(".posture") else value

    def constraint(self, output: str, node, where: Where, field: str, allow_hold: bool = True) -> ConstraintSpec:
        if node == "hold" and allow_hold:
            return ConstraintSpec(output, "hold", {}, where)
        allowed = ", ".join((["hold"] if allow_hold else []) + [f"{{{k}: ...}}" for k in CONSTRAINT_KINDS])
        if not isinstance(node, dict):
            self.fail(where, field, f"{node!r}; allowed: {allowed}")
        kinds = [k for k in node if k in CONSTRAINT_KINDS]
        if len(kinds) != 1:
            self.fail(where, field, f"name one controller; allowed: {allowed}")
        kind = kinds[0]
        settings = dict(node)
        if isinstance(settings[kind], dict):  # {impedance: {reference: ..., M: ...}}
            settings = dict(settings.pop(kind))
        else:
            settings[kind] = settings.pop(kind)
            if kind in ("impedance", "pi"):
                settings["reference"] = settings.pop(kind)
        for key in settings:
            if key not in CONSTRAINT_KINDS[kind]:
                self.fail(
                    where, f"{field}.{key}", f"unknown setting of {kind}; allowed: {', '.join(CONSTRAINT_KINDS[kind])}"
                )
        angle = output in ROTATIONAL
        units = {"velocity": "rad" if angle else "m/s", "force": "N", "reference": "rad" if angle else "m"}
        values = {}
        for key, raw in settings.items():
            if key == "reference" and raw == "entry":
                continue  # where the state began: the constraint's own default
            values[key] = self.value(raw, f"{field}.{key}", where, "state", units.get(key))
        return ConstraintSpec(output, kind, values, where)

    def state(self, name: str, node, where: Where, tasks: dict, safe: bool = False) -> StateSpec:
        keys = (
            ("constraints", "move")
            if safe
            else (
                "number",
                "task",
                "constraints",
                "move",
                "joint_move",
                "on_entry",
                "on_exit",
                "transitions",
                "holding",
                "needs_base",
                "contact",
                "final",
                "outcome",
            )
        )
        self.mapping(node, name, where, keys)
        task = node.get("task")
        if task is not None and task not in tasks:
            self.fail(self.where(node, "task"), f"{name}.task", f"{task!r}; the skill's tasks: {', '.join(tasks)}")
        joint_move = None
        if "joint_move" in node:
            if task is not None:
                self.fail(
                    self.where(node, "task"),
                    f"{name}.task",
                    "a joint-space move runs no task: remove task or joint_move",
                )
            joint_move = self.joint_move(name, node["joint_move"], self.where(node, "joint_move"), tasks)
        elif task is None and not safe:
            self.fail(where, name, "needs a task (the chain it runs) or a joint_move")
        outputs = tasks[task].outputs if task is not None else FEATURE_NAMES
        constraints = []
        for output, raw in (node.get("constraints") or {}).items():
            at = self.where(node["constraints"], output)
            if output != "all" and output not in outputs:
                self.fail(
                    at, f"{name}.constraints.{output}", f"not an output of the task; outputs: all, {', '.join(outputs)}"
                )
            constraints.append(self.constraint(output, raw, at, f"{name}.constraints.{output}", allow_hold=True))
        contact = bool(node.get("contact", False))
        for spec in constraints:
            if spec.kind == "force" and not contact:
                self.fail(
                    spec.where,
                    f"{name}.constraints.{spec.output}",
                    "a force constraint needs contact: true in its state (the F/T reading goes to the task only in contact)",
                )
            if spec.output == "all" and spec.kind != "hold":
                self.fail(spec.where, f"{name}.constraints.all", "only 'hold' may be set on all outputs")
        move = self.move(name, node.get("move"), self.where(node, "move"), outputs) if "move" in node else []
        if move and joint_move is not None:
            self.fail(
                self.where(node, "move"), f"{name}.move", "a state has a Cartesian move or a joint_move, not both"
            )
        transitions = [
            self.transition(name, raw, self.where(node["transitions"], i), outputs, joint_move is not None)
            for i, raw in enumerate(node.get("transitions") or [])
        ]
        number = node.get("number", 0 if safe else None)
        if not isinstance(number, int) or isinstance(number, bool) or not (0 <= number <= 99):
            self.fail(
                self.where(node, "number") if "number" in node else where,
                f"{name}.number",
                "the state's number in logs and figures, an integer 0-99 (0: the safe hold)",
            )
        final = bool(node.get("final", False))
        if final and transitions:
            self.fail(self.where(node, "final"), f"{name}.final", "a final state has no transitions")
        return StateSpec(
            name=name,
            number=number,
            task=task,
            constraints=constraints,
            move=move,
            joint_move=joint_move,
            on_entry=self.actions(name, "on_entry", node.get("on_entry"), self.where(node, "on_entry"), "state"),
            on_exit=self.actions(name, "on_exit", node.get("on_exit"), self.where(node, "on_exit"), "state"),
            transitions=transitions,
            holding=bool(node.get("holding", False)),
            needs_base=bool(node.get("needs_base", False)),
            contact=contact,
            final=final,
            outcome=str(node.get("outcome", "ok")) if final else None,
            where=where,
        )

    def move(self, state: str, node, where: Where, outputs) -> list[Leg]:
        legs = node if isinstance(node, list) else [node]
        result = []
        for i, leg in enumerate(legs):
            at = self.where(legs, i) if isinstance(node, list) else where
            field = f"{state}.move" + (f"[{i}]" if isinstance(node, list) else "")
            self.mapping(leg, field, at, ("to", "time", "speed", "min_time", "tolerance"), ("to",))
            if ("time" in leg) == ("speed" in leg):
                self.fail(at, field, "give the leg a time (s) or a speed (m/s), one of them")
            to = leg["to"]
            if isinstance(to, dict):
                for key in to:
                    if key not in outputs:
                        self.fail(at, f"{field}.to.{key}", f"not an output; outputs: {', '.join(outputs)}")
                goal = {
                    key: self.value(raw, f"{field}.to.{key}", at, "state", "rad" if key in ROTATIONAL else "m")
                    for key, raw in to.items()
                }
            else:
                units = ["rad" if key in ROTATIONAL else "m" for key in outputs]
                goal = self.vector(to, f"{field}.to", at, "state", units)
                if goal.elements is not None and len(goal.elements) != len(outputs):
                    self.fail(
                        at,
                        f"{field}.to",
                        f"{len(goal.elements)} values for the task's {len(outputs)} outputs ({', '.join(outputs)})",
                    )
            result.append(
                Leg(
                    goal,
                    self.optional(leg, "time", field, at, "s"),
                    self.optional(leg, "speed", field, at, "m/s"),
                    self.optional(leg, "min_time", field, at, "s"),
                    float(leg.get("tolerance", 0.005)),
                    at,
                )
            )
        return result

    def optional(self, node, key, field, where, unit):
        return self.value(node[key], f"{field}.{key}", where, "state", unit) if key in node else None

    def joint_move(self, state: str, node, where: Where, tasks) -> JointMoveSpec:
        field = f"{state}.joint_move"
        self.mapping(
            node,
            field,
            where,
            ("task", "start", "goals", "time", "gain", "tolerance"),
            ("task", "start", "goals", "time"),
        )
        if node["task"] not in tasks:
            self.fail(where, f"{field}.task", f"{node['task']!r}; the skill's tasks: {', '.join(tasks)}")
        outputs = tasks[node["task"]].outputs
        goals = node["goals"] if isinstance(node["goals"], list) else [node["goals"]]
        vectors = []
        for i, goal in enumerate(goals):
            vector = self.vector(goal, f"{field}.goals[{i}]", self.where(goals, i), "joint_move")
            if vector.elements is not None and len(vector.elements) != len(outputs):
                self.fail(
                    self.where(goals, i),
                    f"{field}.goals[{i}]",
                    f"{len(vector.elements)} values for the task's {len(outputs)} outputs",
                )
            vectors.append(vector)
        return JointMoveSpec(
            node["task"],
            self.vector(node["start"], f"{field}.start", self.where(node, "start"), "joint_move"),
            vectors,
            self.value(node["time"], f"{field}.time", self.where(node, "time"), "state", "s"),
            float(node.get("gain", 5.0)),
            float(node.get("tolerance", 0.01)),
            where,
        )

    def actions(self, state: str, key: str, node, where: Where, place: str) -> list[ActionSpec]:
        result = []
        for i, raw in enumerate(node or []):
            at = self.where(node, i)
            field = f"{state}.{key}[{i}]"
            kind, settings = (
                (raw, None)
                if isinstance(raw, str)
                else (next(iter(raw)), raw[next(iter(raw))])
                if isinstance(raw, dict) and len(raw) == 1
                else (None, None)
            )
            if kind not in ACTIONS:
                self.fail(at, field, f"{raw!r}; allowed actions: {', '.join(ACTIONS)}")
            values = {}
            if kind == "vacuum":
                if settings not in (True, False, "on", "off"):
                    self.fail(at, field, f"vacuum: {settings!r}; allowed: on, off")
                values["on"] = Value(settings in (True, "on"), None)
            elif kind in ("record", "record_once"):
                if not isinstance(settings, dict) or not settings:
                    self.fail(at, field, f"{kind}: {{name: value, ...}}")
                values = {name: self.value(v, f"{field}.{name}", at, place) for name, v in settings.items()}
            elif settings is not None:
                self.fail(at, field, f"{kind} takes no settings")
            result.append(ActionSpec(kind, values, at))
        return result

    def transition(self, state: str, node, where: Where, outputs, joint_move: bool) -> TransitionSpec:
        field = f"{state}.transitions"
        self.mapping(node, field, where, ("when", "to", "fail", "do"), ("when",))
        if ("to" in node) == ("fail" in node):
            self.fail(where, field, "each transition names its next state under to:, or fail: with a reason")
        fail = None
        if "fail" in node:
            try:
                fail = Template(str(node["fail"]), self.names("transition"))
            except ExpressionError as error:
                self.fail(self.where(node, "fail"), f"{field}.fail", str(error))
        return TransitionSpec(
            self.monitor(node["when"], self.where(node, "when"), f"{field}.when", outputs, joint_move),
            node.get("to"),
            fail,
            self.actions(state, "transitions.do", node.get("do"), self.where(node, "do"), "transition"),
            where,
        )

    def monitor(self, node, where: Where, field: str, outputs, joint_move: bool) -> MonitorSpec:
        if isinstance(node, str):
            node = {node: True}
        if not isinstance(node, dict) or len(node) != 1:
            self.fail(where, field, f"one monitor; allowed: {', '.join(MONITOR_NAMES)}")
        ((kind, settings),) = node.items()
        if kind not in MONITOR_NAMES:
            self.fail(where, field, f"unknown monitor {kind!r}; allowed: {', '.join(MONITOR_NAMES)}")
        if kind in ("all", "any", "not"):
            children = settings if kind != "not" else [settings]
            if not isinstance(children, list) or not children:
                self.fail(where, f"{field}.{kind}", "a list of monitors")
            return MonitorSpec(
                kind, {}, [self.monitor(c, where, f"{field}.{kind}", outputs, joint_move) for c in children], where
            )
        signature = MONITORS[kind]
        if joint_move and signature.outputs:
            self.fail(where, f"{field}.{kind}", "reads the task's outputs, and a joint-space move has none")
        if not signature.keys:  # a flag: holding, move_done, ...
            if not isinstance(settings, bool):
                self.fail(where, f"{field}.{kind}", f"{settings!r}; allowed: true, false")
            return MonitorSpec(kind, {"value": settings}, [], where)
        if not isinstance(settings, dict):
            settings = {signature.keys[0]: settings}
        for key in settings:
            if key not in signature.keys:
                self.fail(where, f"{field}.{kind}.{key}", f"unknown setting; allowed: {', '.join(signature.keys)}")
        for key in signature.required:
            if key not in settings:
                self.fail(where, f"{field}.{kind}", f"{key!r} is missing")
        values = {}
        for key, raw in settings.items():
            if key in ("axis", "output"):
                allowed = ("x", "y", "z") if key == "axis" else outputs
                if raw not in allowed:
                    self.fail(where, f"{field}.{kind}.{key}", f"{raw!r}; allowed: {', '.join(allowed)}")
                values[key] = raw
            elif key == "outputs":
                for output in raw:
                    if output not in outputs:
                        self.fail(where, f"{field}.{kind}.outputs", f"{output!r}; allowed: {', '.join(outputs)}")
                values[key] = tuple(raw)
            elif key == "name":
                values[key] = str(raw)
            else:
                values[key] = self.value(raw, f"{field}.{kind}.{key}", where, "state", signature.units.get(key))
        exclusive = [k for k in signature.one_of if k in values]
        if signature.one_of and len(exclusive) != 1:
            self.fail(where, f"{field}.{kind}", f"give one of {', '.join(signature.one_of)}")
        return MonitorSpec(kind, values, [], where)

    def check_graph(self, states: dict[str, StateSpec], initial: str) -> None:
        for state in states.values():
            for transition in state.transitions:
                if transition.to is not None and transition.to not in states:
                    self.fail(
                        transition.where,
                        f"{state.name}.transitions.to",
                        f"{transition.to!r} is not a state; states: {', '.join(states)}",
                    )
            if not state.final and not state.transitions:
                self.fail(state.where, state.name, "has no transition out and is not final: the skill would stop there")
        if not any(state.final for state in states.values()):
            first = next(iter(states.values()))
            self.fail(first.where, "states", "no state is final: mark where the skill ends with final: true")
        reached, frontier = {initial}, [initial]
        while frontier:
            for transition in states[frontier.pop()].transitions:
                if transition.to is not None and transition.to not in reached:
                    reached.add(transition.to)
                    frontier.append(transition.to)
        for name, state in states.items():
            if name not in reached:
                self.fail(state.where, name, f"no transition reaches this state from {initial!r}")

    def expect(self, node, where: Where, states) -> dict:
        if not node:
            return {}
        self.mapping(node, "expect", where, ("placed", "force"))
        result = {}
        if "placed" in node:
            placed = self.mapping(
                node["placed"], "expect.placed", self.where(node, "placed"), ("x", "y", "tolerance"), ("x", "y")
            )
            for key in ("x", "y"):
                value = placed[key]
                if value not in ("wall", "neighbour") and not (
                    isinstance(value, (int, float)) and 0 <= value <= MAX_DISTANCE
                ):
                    self.fail(
                        self.where(placed, key),
                        f"expect.placed.{key}",
                        f"{value!r}; allowed: wall, neighbour, or a coordinate in f1 (m)",
                    )
            result["placed"] = {"x": placed["x"], "y": placed["y"], "tolerance": float(placed.get("tolerance", 0.015))}
        if "force" in node:
            force = self.mapping(
                node["force"],
                "expect.force",
                self.where(node, "force"),
                ("axis", "reference", "states", "contact_states"),
                ("axis", "reference", "states"),
            )
            if force["axis"] not in ("x", "y", "z"):
                self.fail(self.where(force, "axis"), "expect.force.axis", f"{force['axis']!r}; allowed: x, y, z")
            for key in ("states", "contact_states"):
                for name in force.get(key, force["states"]):
                    if name not in states:
                        self.fail(self.where(force, key), f"expect.force.{key}", f"{name!r} is not a state")
            result["force"] = {
                "axis": force["axis"],
                "reference": self.value(
                    force["reference"], "expect.force.reference", self.where(force, "reference"), "setup", "N"
                ),
                "states": tuple(force["states"]),
                "contact_states": tuple(force.get("contact_states", force["states"])),
            }
        return result
