"""Configuration fields that state their allowed range once, in the field itself.

A configuration dataclass declares each number with :func:`bounded` (its default, range, unit
and a one-line description) and calls :func:`check_fields` in ``__post_init__``; the error for a
bad value, the printed configuration (``mobitasc run --print-config``) and the documentation all
read the same metadata.

    @dataclasses.dataclass(frozen=True)
    class ArmConfig:
        speed: float = bounded(0.1, 0.0, 1.0, "m/s", "how fast the arm moves", low_open=True)

        def __post_init__(self):
            check_fields(self, "arm", SimConfigError)
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import typing


@dataclasses.dataclass(frozen=True)
class Range:
    """The values a number may take: [low, high], either end open, optionally whole numbers only."""

    low: float = -math.inf
    high: float = math.inf
    unit: str = ""
    low_open: bool = False
    high_open: bool = False
    integer: bool = False

    def allowed(self) -> str:
        kind = "a whole number" if self.integer else "a number"
        low = f"{'(' if self.low_open else '['}{self.low:.12g}"
        high = f"{self.high:.12g}{')' if self.high_open or math.isinf(self.high) else ']'}"
        return f"{kind} in {low}, {high}{' ' + self.unit if self.unit else ''}"

    def contains(self, value) -> bool:
        if isinstance(value, bool) or not isinstance(value, numbers.Real):
            return False
        if self.integer and not float(value).is_integer():
            return False
        value = float(value)
        if math.isnan(value) or (math.isinf(value) and not (math.isinf(self.low) or math.isinf(self.high))):
            return False
        above = value > self.low if self.low_open else value >= self.low
        below = value < self.high if self.high_open else value <= self.high
        return above and below


def bounded(
    default,
    low: float = -math.inf,
    high: float = math.inf,
    unit: str = "",
    doc: str = "",
    *,
    low_open: bool = False,
    high_open: bool = False,
    integer: bool = False,
):
    """A dataclass field holding a number (or a tuple of numbers, each checked) within a range."""
    metadata = {"range": Range(low, high, unit, low_open, high_open, integer), "doc": doc}
    if isinstance(default, (list, dict, set)):
        raise TypeError("bounded: a mutable default needs default_factory; use a tuple")
    return dataclasses.field(default=default, metadata=metadata)


def described(default=dataclasses.MISSING, doc: str = "", *, default_factory=dataclasses.MISSING):
    """A dataclass field with a one-line description and no range (names, choices, sections)."""
    return dataclasses.field(default=default, default_factory=default_factory, metadata={"doc": doc})


def check_fields(instance, prefix: str, error: type[Exception]) -> None:
    """Raise ``error`` naming the key (``prefix.field``, ``[i]`` for a tuple's element) and the allowed
    values for the first field of ``instance`` outside its :func:`bounded` range."""
    for field in dataclasses.fields(instance):
        allowed: Range | None = field.metadata.get("range")
        if allowed is None:
            continue
        key = f"{prefix}.{field.name}" if prefix else field.name
        value = getattr(instance, field.name)
        if isinstance(value, (tuple, list)):
            for index, element in enumerate(value):
                if not allowed.contains(element):
                    raise error(f"{key}[{index}]: {element!r} is not allowed; expected {allowed.allowed()}")
        elif not allowed.contains(value):
            raise error(f"{key}: {value!r} is not allowed; expected {allowed.allowed()}")


def describe(instance, prefix: str = "") -> list[tuple[str, typing.Any, str]]:
    """(key, value, "range; description") of every field, nested dataclasses flattened, in order."""
    rows = []
    for field in dataclasses.fields(instance):
        key = f"{prefix}.{field.name}" if prefix else field.name
        value = getattr(instance, field.name)
        if dataclasses.is_dataclass(value) and not isinstance(value, type):
            rows += describe(value, key)
            continue
        allowed: Range | None = field.metadata.get("range")
        notes = [allowed.allowed()] if allowed else []
        if field.metadata.get("doc"):
            notes.append(field.metadata["doc"])
        rows.append((key, value, "; ".join(notes)))
    return rows
