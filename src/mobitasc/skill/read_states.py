"""Reading a skill's states: constraints, moves, joint moves, actions, transitions and their monitors."""

from __future__ import annotations

from mobitasc.skill.expressions import ExpressionError, Template
from mobitasc.skill.monitors import MONITOR_NAMES, MONITORS
from mobitasc.skill.read_values import ACTIONS, CONSTRAINT_KINDS, ValueReader
from mobitasc.skill.spec import (
    ActionSpec,
    ConstraintSpec,
    JointMoveSpec,
    Leg,
    MonitorSpec,
    StateSpec,
    TransitionSpec,
    Value,
    Where,
)
from mobitasc.task.spec import FEATURE_NAMES, ROTATIONAL


class StateReader(ValueReader):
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
        return self.value(node[key], f"{field}.{key}", self.where(node, key), "state", unit) if key in node else None

    def joint_move(self, state: str, node, where: Where, tasks) -> JointMoveSpec:
        field = f"{state}.joint_move"
        self.mapping(
            node,
            field,
            where,
            ("task", "start", "goals", "time", "gain", "tolerance", "settle", "posture_goal"),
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
        posture_goal = node.get("posture_goal")
        if posture_goal is not None:
            at = self.where(node, "posture_goal")
            if type(posture_goal) is not int or not 0 <= posture_goal < len(vectors):
                self.fail(
                    at, f"{field}.posture_goal", f"{posture_goal!r}; allowed: a goal's index, 0 to {len(vectors) - 1}"
                )
            if not any(objective.kind == "preferred_posture" for objective in tasks[node["task"]].objectives):
                self.fail(
                    at, f"{field}.posture_goal", f"tasks.{node['task']} has no preferred_posture objective to set"
                )
        return JointMoveSpec(
            node["task"],
            self.vector(node["start"], f"{field}.start", self.where(node, "start"), "joint_move"),
            vectors,
            self.value(node["time"], f"{field}.time", self.where(node, "time"), "state", "s"),
            float(node.get("gain", 5.0)),
            float(node.get("tolerance", 0.01)),
            self.value(node["settle"], f"{field}.settle", self.where(node, "settle"), "state", "s")
            if "settle" in node
            else None,
            posture_goal,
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
            if node in MONITORS and MONITORS[node].keys:
                self.fail(where, f"{field}.{node}", f"needs its settings: {', '.join(MONITORS[node].keys)}")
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
