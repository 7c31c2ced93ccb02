"""Noise and buffer configuration of the base-pose estimator.

Every key is a float in SI units (radians for angles). Process noise is given as continuous-time
power spectral densities (PSD) of the white noise that drives each block of the model: jerk for the
acceleration, angular acceleration for the yaw rate, and the rates of the two biases. The paper
writes Q = G Q' G' with Q' = diag(q_a, q_ba, q_omega, q_bomega); here Q' holds the same four
parameters as PSDs and Q is its exact integral over the step (see :mod:`mobitasc.estimation.model`).
Measurement noise is a standard deviation per measured component.

Load from YAML (a flat mapping of the keys below) with :meth:`EstimatorConfig.from_yaml`; unknown
keys and out-of-range values raise :class:`ConfigError` naming the key and the allowed range.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import yaml
from mobitasc.errors import EstimatorError


class ConfigError(EstimatorError):
    """A configuration key is unknown or its value is outside its allowed range."""


# key -> (lower bound, upper bound, lower bound included); every bound is also required finite.
_POSITIVE = (0.0, math.inf, False)
_RANGES: dict[str, tuple[float, float, bool]] = {
    "history_s": (0.0, 60.0, False),
    "gate_probability": (0.0, 1.0, False),
    "relock_s": (0.0, 60.0, False),
}


@dataclasses.dataclass(frozen=True)
class EstimatorConfig:
    """Noise parameters, the OOSM history length and the innovation gate."""

    # Process noise PSDs (paper's Q'). The acceleration (yaw rate) is a random walk whose standard
    # deviation grows as sqrt(q t): the defaults let a base reach about 0.5 m/s^2 (0.2 rad/s) of
    # unforeseen change over five seconds, the service-base figures of the robot notes.
    q_a: float = 0.05  # jerk of the world-frame acceleration, m^2/s^5
    q_ba: float = 1e-6  # rate of the accelerometer bias random walk, (m/s^2)^2/s
    q_omega: float = 0.01  # angular acceleration, rad^2/s^3
    q_bomega: float = 1e-8  # rate of the gyro bias random walk, (rad/s)^2/s

    # Measurement noise standard deviations (paper's Q_e, as square roots).
    sigma_accel: float = 0.05  # accelerometer, each axis, m/s^2
    sigma_gyro: float = 0.005  # gyro yaw rate, rad/s
    sigma_wheel_v: float = 0.01  # wheel-encoder body velocity, each axis, m/s
    sigma_wheel_omega: float = 0.01  # wheel-encoder yaw rate, rad/s
    sigma_camera_p: float = 0.005  # camera position, each axis, m
    sigma_camera_psi: float = 0.01  # camera yaw, rad

    # Initial standard deviations around the initial pose (velocity, acceleration, biases start at 0).
    init_sigma_p: float = 0.05  # m
    init_sigma_psi: float = 0.05  # rad
    init_sigma_v: float = 0.05  # m/s
    init_sigma_a: float = 0.1  # m/s^2
    init_sigma_omega: float = 0.05  # rad/s
    init_sigma_ba: float = 0.1  # m/s^2
    init_sigma_bomega: float = 0.01  # rad/s

    # How far back (s) the filter keeps its history: camera frames captured earlier than this before
    # the newest measurement are rejected as too old. Must exceed the largest delay plus one period.
    history_s: float = 1.5
    # Innovation gate: a measurement whose squared Mahalanobis distance exceeds the chi-square
    # quantile of this probability (3 degrees of freedom) is rejected. 1.0 switches gating off.
    gate_probability: float = 0.9999
    # A camera or IMU whose every measurement has failed the gate for this long (s of capture time)
    # is taken to be right and the filter wrong (a drifted pose, a bias jump): the states it informs
    # get back their initial uncertainty plus the last residual squared, and the gate lets it in
    # again. 60 keeps a gated sensor out for good in practice.
    relock_s: float = 1.0

    def __post_init__(self):
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            low, high, low_included = _RANGES.get(field.name, _POSITIVE)
            allowed = f"{'[' if low_included else '('}{low:g}, {high:g}{']' if math.isfinite(high) else ')'}"
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(f"estimator config key {field.name!r} must be a number in {allowed}, got {value!r}")
            ok = math.isfinite(value) and (value >= low if low_included else value > low) and value <= high
            if not ok:
                raise ConfigError(f"estimator config key {field.name!r} must be in {allowed}, got {value!r}")
            object.__setattr__(self, field.name, float(value))

    @classmethod
    def keys(cls) -> tuple[str, ...]:
        return tuple(field.name for field in dataclasses.fields(cls))

    @classmethod
    def from_dict(cls, values: dict) -> EstimatorConfig:
        """A configuration from a mapping of keys to numbers; keys not given keep their defaults."""
        if not isinstance(values, dict):
            raise ConfigError(f"estimator config must be a mapping of keys to numbers, got {type(values).__name__}")
        allowed = cls.keys()
        unknown = [key for key in values if key not in allowed]
        if unknown:
            raise ConfigError(f"unknown estimator config key {unknown[0]!r}; allowed keys: {', '.join(allowed)}")
        return cls(**values)

    @classmethod
    def from_yaml(cls, path: str | pathlib.Path) -> EstimatorConfig:
        """A configuration from a YAML file holding a flat mapping (an empty file gives the defaults)."""
        text = pathlib.Path(path).read_text()
        try:
            values = yaml.safe_load(text)
        except yaml.YAMLError as error:
            raise ConfigError(f"{path}: not valid YAML: {error}") from error
        try:
            return cls.from_dict({} if values is None else values)
        except ConfigError as error:
            raise ConfigError(f"{path}: {error}") from error
