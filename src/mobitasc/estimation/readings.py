"""What the estimator takes and what it counts: reading checks, rejection reasons, the stats.

A reading is usable when its three values are finite and within ``MAX_READING``; anything else is
rejected with one of ``REJECTION_REASONS`` and counted in :class:`EstimatorStats`, never raised.
"""

from __future__ import annotations

import dataclasses
import math

from mobitasc.estimation.model import SENSOR_CODES
from mobitasc.estimation.oosm import OOSM_METHODS

REJECTION_REASONS = (
    "unknown_sensor", "bad_shape", "non_finite", "out_of_range", "duplicate", "too_old", "gated", "camera_ignored",
    "numerical",
)  # fmt: skip

# No reading of a base on a floor comes near this (m, m/s, m/s^2, rad, rad/s): a larger one is a
# corrupt value, and its square (in a residual, a re-anchored variance) would swamp the covariance.
MAX_READING = 1e6


@dataclasses.dataclass
class EstimatorStats:
    """Counters of accepted and rejected measurements."""

    accepted: dict[str, int] = dataclasses.field(default_factory=lambda: dict.fromkeys(SENSOR_CODES, 0))
    rejected: dict[str, int] = dataclasses.field(default_factory=lambda: dict.fromkeys(REJECTION_REASONS, 0))
    rejected_by_sensor: dict[str, int] = dataclasses.field(default_factory=dict)
    out_of_sequence: int = 0  # accepted measurements that arrived after a later-captured one
    reanchored: dict[str, int] = dataclasses.field(default_factory=dict)  # re-anchorings by sensor (module docstring)
    before_start: int = 0  # readings held for the start and not fused (captured before it, or no catch-up)
    starts: int = 0  # camera frames the filter started from (the first, and one after each reset)
    resets: int = 0  # silences longer than max_gap_s, each followed by a wait for a new start
    last_reset: str | None = None  # what the latest reset was, in words
    last_rejection: str | None = None  # what the latest rejection was, in words

    def total_rejected(self) -> int:
        return sum(self.rejected.values())


def usable_reading(values) -> bool:
    """Whether every value of a reading is finite and within ``MAX_READING``: one the filter can take."""
    return all(abs(v) <= MAX_READING for v in values)  # False for NaN too


def normalize_method(method: str) -> str:
    name = str(method).replace("-", "_")
    if name not in OOSM_METHODS:
        allowed = ", ".join(OOSM_METHODS)
        raise ValueError(f"unknown OOSM method {method!r}; allowed: {allowed} (hyphens may replace underscores)")
    return name


def seconds_after(t, epoch) -> float:
    """t - epoch as a float, subtracted in the stamps' own type: Decimal or Fraction epoch stamps stay exact."""
    try:
        return float(t - epoch)
    except TypeError:  # a float stamp against a Decimal epoch, or the other way round
        return float(t) - float(epoch)


def finite_time(t) -> float:
    if not math.isfinite(t):
        raise ValueError(f"initial_time must be a finite number of seconds, got {t!r}")
    return t


def finite_triple(name: str, values) -> tuple[float, float, float]:
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError) as error:
        raise ValueError(f"{name} must be three finite numbers, got {values!r}") from error
    if len(out) != 3 or not all(math.isfinite(v) for v in out):
        raise ValueError(f"{name} must be three finite numbers, got {values!r}")
    return out
