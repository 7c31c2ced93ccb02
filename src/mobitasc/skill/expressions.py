"""Expressions in skill files: ``${strategy.force_reference_z}``, ``${entry.z + 0.02}``, ``${a if c else b}``.

An expression is a small piece of Python arithmetic, checked once when the file is read (only the
node kinds below, only known names and functions) and compiled then, so that running it costs one
``eval`` of a code object. It is evaluated with Python's own float arithmetic, in the order it is
written: a skill that spells out what code computed gets the same bits.

Allowed: numbers, names, attributes (``strategy.lift_time``), indexing by a number or an expression
(``item.place[2]``), lists (vectors), + - * / ** %, unary -, comparisons, ``and``/``or``/``not``,
``a if c else b`` and the functions in FUNCTIONS. A scalar of a skill file is an expression when it
is ``${...}`` whole; a string with ``${...}`` inside (a failure message) is a template, each part
optionally formatted as ``${value:.3f}``.
"""

from __future__ import annotations

import ast
import math
import re
from collections.abc import Callable, Iterable
from typing import Any

FUNCTIONS: dict[str, Callable] = {
    "min": min,
    "max": max,
    "abs": abs,
    "sqrt": math.sqrt,
    "sin": math.sin,
    "cos": math.cos,
    "atan2": math.atan2,
    "hypot": math.hypot,
    "radians": math.radians,
    "len": len,
}
CONSTANTS = {"pi": math.pi}
_NODES = (
    ast.Expression,
    ast.BinOp,
    ast.UnaryOp,
    ast.BoolOp,
    ast.Compare,
    ast.IfExp,
    ast.Call,
    ast.Name,
    ast.Load,
    ast.Attribute,
    ast.Subscript,
    ast.Constant,
    ast.List,
    ast.Tuple,
    ast.operator,
    ast.unaryop,
    ast.boolop,
    ast.cmpop,
)
WHOLE = re.compile(r"^\$\{(.*)\}$", re.S)
PART = re.compile(r"\$\{([^{}]*)\}")


class ExpressionError(ValueError):
    """An expression that is not allowed; the message says why (the reader adds file and line)."""


class Expression:
    """A checked, compiled expression; ``roots`` are the top-level names it reads."""

    def __init__(self, text: str, names: Iterable[str]):
        self.text = text.strip()
        try:
            tree = ast.parse(self.text, mode="eval")
        except SyntaxError as error:
            raise ExpressionError(f"${{{self.text}}} is not an expression: {error.msg}") from None
        known = set(names) | set(FUNCTIONS) | set(CONSTANTS)
        self.roots: set[str] = set()
        self.attributes: set[tuple[str, str]] = set()  # (root, attribute) pairs, checked when bound
        for node in ast.walk(tree):
            if not isinstance(node, _NODES):
                raise ExpressionError(f"${{{self.text}}}: {type(node).__name__} is not allowed in an expression")
            if isinstance(node, ast.Constant) and not isinstance(node.value, (int, float, bool)):
                raise ExpressionError(f"${{{self.text}}}: only numbers may be written as constants")
            if isinstance(node, ast.Call) and not (isinstance(node.func, ast.Name) and node.func.id in FUNCTIONS):
                raise ExpressionError(
                    f"${{{self.text}}}: only these functions may be called: {', '.join(sorted(FUNCTIONS))}"
                )
            if isinstance(node, ast.Call) and node.keywords:
                raise ExpressionError(f"${{{self.text}}}: functions take no keyword arguments")
            if isinstance(node, ast.Name):
                if node.id not in known:
                    raise ExpressionError(
                        f"${{{self.text}}}: unknown name {node.id!r}; allowed: {', '.join(sorted(known))}"
                    )
                if node.id not in FUNCTIONS and node.id not in CONSTANTS:
                    self.roots.add(node.id)
            if isinstance(node, ast.Attribute):
                if node.attr.startswith("_"):
                    raise ExpressionError(f"${{{self.text}}}: {node.attr!r} is not a setting")
                if isinstance(node.value, ast.Name):
                    self.attributes.add((node.value.id, node.attr))
            if isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Slice):
                raise ExpressionError(f"${{{self.text}}}: slices are not allowed; index one element")
        self._code = compile(tree, f"${{{self.text}}}", "eval")
        self._globals = {"__builtins__": {}, **FUNCTIONS, **CONSTANTS}

    def __call__(self, context: dict[str, Any]) -> Any:
        return eval(self._code, self._globals, context)

    def __repr__(self) -> str:
        return f"${{{self.text}}}"


class Template:
    """A string with ``${expression}`` or ``${expression:format}`` parts, e.g. a failure message."""

    def __init__(self, text: str, names: Iterable[str]):
        self.text = text
        self.parts: list[str | tuple[Expression, str]] = []
        at = 0
        for match in PART.finditer(text):
            self.parts.append(text[at : match.start()])
            body, _, spec = match.group(1).partition(":")
            self.parts.append((Expression(body, names), spec))
            at = match.end()
        self.parts.append(text[at:])

    @property
    def expressions(self) -> list[Expression]:
        return [part[0] for part in self.parts if isinstance(part, tuple)]

    def __call__(self, context: dict[str, Any]) -> str:
        return "".join(
            part if isinstance(part, str) else format(part[0](context), part[1]) if part[1] else str(part[0](context))
            for part in self.parts
        )


def is_expression(value: Any) -> bool:
    return isinstance(value, str) and WHOLE.match(value.strip()) is not None


def expression_of(value: Any, names: Iterable[str]) -> Expression | None:
    """The expression a ``${...}`` scalar holds, or None for a plain value."""
    match = WHOLE.match(value.strip()) if isinstance(value, str) else None
    return None if match is None else Expression(match.group(1), names)
