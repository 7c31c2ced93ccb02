"""Reading a skill's values: numbers, vectors and ``${...}`` expressions, with their file and line.

:class:`ValueReader` holds what every part of the reader needs: where a node was written, the
one-line error naming it, mappings checked for their keys, and values checked for their unit where
the file shows one. Which names an expression may read depends on where it stands (NAMES).
"""

from __future__ import annotations

import math

from mobitasc.errors import SkillError
from mobitasc.skill.expressions import ExpressionError, expression_of, is_expression
from mobitasc.skill.spec import Value, Vector, Where
from mobitasc.skill.yaml_lines import Located, LocatedList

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


class ValueReader:
    def __init__(self, file: str):
        self.file = file
        self.parameters: set[str] = set()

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
        return Value(raw, expression, where)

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

    def setting(self, raw, field: str, where: Where) -> Value | Vector:
        """An objective's setting: a vector, a number or expression, or a name (a frame, checked when bound)."""
        if isinstance(raw, list):
            return self.vector(raw, field, where, "setup")
        if isinstance(raw, str) and not is_expression(raw):
            return Value(raw, None)
        value = self.value(raw, field, where, "setup")
        return Vector(None, value) if field.endswith(".posture") else value
