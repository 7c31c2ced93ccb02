"""Reading a skill: YAML (or the same names as Python data) into a checked :class:`SkillSpec`.

Every mistake that can be seen in the file is an error before anything moves, one line naming the
file, the line, the field and what is allowed (:class:`~mobitasc.errors.SkillError`): unknown keys,
outputs, monitor kinds and actions; transitions to missing states, states no transition reaches,
states with no way out, no final state; expressions that are not allowed or read unknown names;
values of the wrong unit or sign where the file shows them (an angle past 2 pi, a distance past
10 m, a speed past 2 m/s); a force constraint in a state not marked ``contact``. What needs the
robot (frames, joints, objectives, the settings an expression reads) is checked when the skill is
bound (:mod:`mobitasc.skill.bind`). The values are read by :mod:`~mobitasc.skill.read_values`, the
states by :mod:`~mobitasc.skill.read_states`.
"""

from __future__ import annotations

import pathlib
from typing import Any

from mobitasc.errors import SkillError
from mobitasc.settings_file import read_settings
from mobitasc.skill.expressions import is_expression
from mobitasc.skill.read_states import StateReader
from mobitasc.skill.read_values import MAX_DISTANCE, OBJECTIVE_KINDS
from mobitasc.skill.spec import ConstraintSpec, ObjectiveSpec, SkillSpec, StateSpec, TaskDef, Value, Where
from mobitasc.skill.yaml_lines import LineLoader
from mobitasc.task.spec import FEATURE_NAMES

SHIPPED = pathlib.Path(__file__).resolve().parent.parent / "skills"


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
    """Read and check a skill file (a shipped skill by its name); SkillError naming file and line.

    A file is read once per process while it stays as it was (its path, modification time and size):
    a campaign's episodes share it, and parsing costs more than a short episode's planning."""
    path = skill_path(name_or_path)
    if not path.exists():
        raise SkillError(
            f"skill {str(name_or_path)!r}: no such file; the shipped skills are {', '.join(shipped_skills())}"
        )
    try:
        info = path.stat()
        key = (str(path.resolve()), info.st_mtime_ns, info.st_size)
    except OSError:
        key = None  # read_settings names the problem
    if key is not None and key in _READ:
        return _READ[key]
    spec = build_skill(read_settings(path, "skill", SkillError, loader=LineLoader), str(path))
    if key is not None:
        _READ[key] = spec
    return spec


_READ: dict[tuple, SkillSpec] = {}


def build_skill(data: Any, file: str = "<skill>") -> SkillSpec:
    """A checked SkillSpec from YAML data or Python dicts and lists with the same names."""
    return _Reader(file).skill(data)


class _Reader(StateReader):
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
