"""A run's base estimate, again: its estimator settings (``estimator.yaml``) and the tracker over its readings.

``mobitasc run`` writes ``estimator.yaml`` beside its bag: the method, the tracker's refresh period,
its start rule (``catch_up``) and every noise key. :func:`reestimate` runs those through the same
:class:`~mobitasc.estimation.tracker.EstimatorTracker` the controller ran, cycle by cycle: each
control cycle (a time of the run's clock) hands the tracker the readings that had arrived by then,
in arrival order, as the robot delivered them; an estimate is kept whenever the tracker refreshed
it. Fed the run's own readings and cycles, it reproduces the run's ``/odom``.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np
import yaml

from mobitasc.estimation.config import ConfigError, EstimatorConfig
from mobitasc.estimation.filter import BaseState
from mobitasc.estimation.oosm import OOSM_METHODS
from mobitasc.estimation.readings import EstimatorStats, normalize_method
from mobitasc.estimation.tracker import ESTIMATOR_PERIOD, EstimatorTracker
from mobitasc.interface import Feedback, Measurement
from mobitasc.settings_file import read_settings

SETTINGS_FILE = "estimator.yaml"
_KEYS = ("method", "period", "catch_up", "estimator")
_NO_JOINTS = np.empty(0)


@dataclasses.dataclass(frozen=True)
class RunEstimator:
    """What a run's tracker was: method, refresh period (s), start rule and noise configuration."""

    method: str = "replay"
    period: float = ESTIMATOR_PERIOD
    catch_up: bool = True
    config: EstimatorConfig = EstimatorConfig()

    @classmethod
    def of(cls, tracker: EstimatorTracker) -> RunEstimator:
        return cls(normalize_method(tracker.method), float(tracker.period), bool(tracker.catch_up), tracker.config)

    def to_yaml(self) -> str:
        """The ``estimator.yaml`` text; floats in ``repr`` (YAML's own) so they read back bit for bit."""
        document = {
            "method": self.method,
            "period": self.period,
            "catch_up": self.catch_up,
            "estimator": dataclasses.asdict(self.config),
        }
        return (
            "# The run's base estimator: `mobitasc estimate RUN_DIR` runs it again (mobitasc.estimation.rerun).\n"
            + yaml.safe_dump(document, sort_keys=False)
        )

    @classmethod
    def load(cls, path: str | pathlib.Path) -> RunEstimator:
        """From an ``estimator.yaml``; ConfigError naming the file and key for anything else."""
        path = pathlib.Path(path)
        document = read_settings(path, "estimator settings", ConfigError)
        where = f"estimator settings {str(path)!r}"
        if not isinstance(document, dict):
            raise ConfigError(f"{where}: must be a mapping with keys {', '.join(_KEYS)}")
        unknown = [key for key in document if key not in _KEYS]
        if unknown:
            raise ConfigError(f"{where}: unknown key {unknown[0]!r}; allowed keys: {', '.join(_KEYS)}")
        method = document.get("method", cls.method)
        if method not in OOSM_METHODS:
            raise ConfigError(f"{where}: method {method!r} is not one of {', '.join(OOSM_METHODS)}")
        period = document.get("period", cls.period)
        if isinstance(period, bool) or not isinstance(period, (int, float)) or not 0 < period < math.inf:
            raise ConfigError(f"{where}: period {period!r} must be a positive finite number of seconds")
        catch_up = document.get("catch_up", cls.catch_up)
        if not isinstance(catch_up, bool):
            raise ConfigError(f"{where}: catch_up {catch_up!r} must be true or false")
        try:
            config = EstimatorConfig.from_dict(document.get("estimator", {}))
        except ConfigError as error:
            raise ConfigError(f"{where}: estimator: {error}") from None
        return cls(method, float(period), catch_up, config)


def reestimate(
    measurements: list[Measurement],
    cycles: list[float],
    settings: RunEstimator,
    stats: EstimatorStats | None = None,
) -> list[BaseState]:
    """The tracker's estimates over a run: ``measurements`` in arrival order, ``cycles`` the control cycles' times.

    A reading is delivered at the first cycle at or after its arrival (the robot's rule). ``stats``,
    if given, receives the estimator's counters (all zero if it never started).
    """
    tracker = EstimatorTracker(settings.config, settings.method, 0.0, 0.0, settings.period, settings.catch_up)
    states, next_reading = [], 0
    for time in cycles:
        first = next_reading
        while next_reading < len(measurements) and measurements[next_reading].t_arrival <= time:
            next_reading += 1
        tracker.update(Feedback(time, _NO_JOINTS, measurements[first:next_reading]))
        if tracker.refreshed:
            states.append(tracker.state)
    if stats is not None and tracker.estimator is not None:
        for field in dataclasses.fields(EstimatorStats):
            setattr(stats, field.name, getattr(tracker.estimator.stats, field.name))
    return states
