"""Checks for configuration fields: a bad value raises an error that names the field and its allowed range."""

from __future__ import annotations

import math

import numpy as np

from mobitasc.errors import SimConfigError


def check_range(
    field: str, value: float, low: float = -math.inf, high: float = math.inf
) -> None:
    """Raise ValueError unless ``low <= value <= high`` (TypeError for a value that is not a number)."""
    if not isinstance(value, (int, float, np.floating, np.integer)) or isinstance(
        value, bool
    ):
        raise TypeError(f"{field}: expected a number in [{low}, {high}], got {value!r}")
    if math.isnan(value) or not low <= value <= high:
        raise SimConfigError(
            f"{field}: {value!r} is outside the allowed range [{low}, {high}]"
        )


def check_positive(field: str, value: float, high: float = math.inf) -> None:
    """Raise ValueError unless ``0 < value <= high``."""
    check_range(field, value, 0.0, high)
    if value == 0.0:
        raise SimConfigError(f"{field}: {value!r} is outside the allowed range (0, {high}]")


def check_interval(
    field: str, interval, low: float = -math.inf, high: float = math.inf
) -> None:
    """Raise ValueError unless ``interval`` is a pair ``(a, b)`` with ``low <= a <= b <= high``."""
    if len(interval) != 2:
        raise SimConfigError(
            f"{field}: expected a pair (min, max) within [{low}, {high}], got {interval!r}"
        )
    check_range(f"{field}[0]", interval[0], low, high)
    check_range(f"{field}[1]", interval[1], interval[0], high)
