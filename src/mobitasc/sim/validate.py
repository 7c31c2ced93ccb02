"""The one check a range field cannot state itself: a (min, max) pair in order."""

from __future__ import annotations

from mobitasc.errors import SimConfigError


def check_pair(key: str, pair) -> None:
    """Raise SimConfigError unless ``pair`` is (min, max) with min <= max; its elements' range is
    the field's own (mobitasc.fields.bounded, checked by check_fields)."""
    if len(pair) != 2:
        raise SimConfigError(f"{key}: expected a pair (min, max), got {pair!r}")
    if pair[1] < pair[0]:
        raise SimConfigError(
            f"{key}[1]: {pair[1]!r} is not allowed; expected at least {key}[0] = {pair[0]!r} (min, max)"
        )
