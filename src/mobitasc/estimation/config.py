"""Noise and buffer configuration of the base-pose estimator.

Every key is a float in SI units (radians for angles). Process noise is given as continuous-time
power spectral densities (PSD) of the white noise that drives each block of the model: jerk for the
acceleration, angular acceleration for the yaw rate, and the rates of the two biases. The paper
writes Q = G Q' G' with Q' = diag(q_a, q_ba, q_omega, q_bomega); here Q' holds the same four
parameters as PSDs and Q is its exact integral over the step (see :mod:`mobitasc.estimation.model`).
Measurement noise is a standard deviation per measured component.

The defaults are one set for service bases up to 1.5 m/s and 1 rad/s that also serves the simulated
robot (mobitasc.sim.sensors), whose sensors are quieter than these noises say. That is deliberate:
the wheels' real error is a scale error of a few per mille and, on a real floor, slip, both
correlated in time, and a sigma near the encoders' own scatter (the simulator's 1 mm/s) makes the
filter follow that bias between camera frames; on in-motion logs with the simulator's noise
(docs/results.md) these defaults beat the simulator-matched values by a factor of two in replay's
RMS error and place every can of the default episodes.

Load from YAML (a flat mapping of the keys below) with :meth:`EstimatorConfig.from_yaml`; unknown
keys and out-of-range values raise :class:`ConfigError` naming the key and the allowed range.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

from mobitasc.errors import EstimatorError
from mobitasc.fields import bounded, check_fields
from mobitasc.settings_file import read_settings


class ConfigError(EstimatorError):
    """A configuration key is unknown or its value is outside its allowed range."""


def _positive(default: float, unit: str, doc: str):
    """A finite value above zero (inf is not allowed: every noise is finite)."""
    return bounded(default, 0.0, math.inf, unit, doc, low_open=True, high_open=True)


def _duration(default: float, doc: str):
    return bounded(default, 0.0, 60.0, "s", doc, low_open=True)


@dataclasses.dataclass(frozen=True)
class EstimatorConfig:
    """Noise parameters, the OOSM history length and the innovation gate."""

    # Process noise PSDs (paper's Q'). The acceleration (yaw rate) is a random walk whose standard
    # deviation grows as sqrt(q t): the defaults let a base reach about 0.5 m/s^2 (0.2 rad/s) of
    # unforeseen change over five seconds, the service-base figures of the robot notes.
    q_a: float = _positive(0.05, "m^2/s^5", "PSD of the jerk of the world-frame acceleration")
    q_ba: float = _positive(1e-6, "(m/s^2)^2/s", "PSD of the accelerometer bias random walk's rate")
    q_omega: float = _positive(0.01, "rad^2/s^3", "PSD of the angular acceleration")
    q_bomega: float = _positive(1e-8, "(rad/s)^2/s", "PSD of the gyro bias random walk's rate")

    # Measurement noise standard deviations (paper's Q_e, as square roots). The simulated sensors
    # read 0.02 m/s^2, 0.002 rad/s, about 1 mm/s and 2 mrad/s (four quantized wheels, plus a
    # 0.2 % scale error), 4 mm and 6 mrad (noise plus calibration offset): see above.
    sigma_accel: float = _positive(0.05, "m/s^2", "accelerometer noise, each axis")
    sigma_gyro: float = _positive(0.005, "rad/s", "gyro yaw-rate noise")
    sigma_wheel_v: float = _positive(0.01, "m/s", "wheel-encoder body velocity noise, each axis")
    sigma_wheel_omega: float = _positive(0.01, "rad/s", "wheel-encoder yaw-rate noise")
    sigma_camera_p: float = _positive(0.005, "m", "camera position noise, each axis")
    sigma_camera_psi: float = _positive(0.01, "rad", "camera yaw noise")

    # Initial standard deviations of an estimator started from a given pose (velocity,
    # acceleration and biases at 0). The measured start (mobitasc.estimation.start) takes the
    # sensors' own noise for what it measures and these for the rest (the biases).
    init_sigma_p: float = _positive(0.05, "m", "initial position uncertainty")
    init_sigma_psi: float = _positive(0.05, "rad", "initial yaw uncertainty")
    init_sigma_v: float = _positive(0.05, "m/s", "initial velocity uncertainty")
    init_sigma_a: float = _positive(0.1, "m/s^2", "initial acceleration uncertainty")
    init_sigma_omega: float = _positive(0.05, "rad/s", "initial yaw-rate uncertainty")
    init_sigma_ba: float = _positive(0.1, "m/s^2", "initial accelerometer bias uncertainty")
    init_sigma_bomega: float = _positive(0.01, "rad/s", "initial gyro bias uncertainty")

    # Camera frames captured earlier than history_s before the newest measurement are rejected as
    # too old: it must exceed the largest delay plus one period.
    history_s: float = _duration(1.5, "how far back the filter keeps its history")
    # The gate rejects a measurement whose squared Mahalanobis distance exceeds the chi-square
    # quantile of this probability (3 degrees of freedom).
    gate_probability: float = bounded(
        0.9999, 0.0, 1.0, "", "innovation gate probability; 1 switches gating off", low_open=True
    )
    # The gate is only as good as the covariance: after a start or a re-anchoring nothing is gated
    # until the position and yaw standard deviations have come below these (once, not each time).
    converged_sigma_p: float = _positive(0.1, "m", "position uncertainty below which the gate applies")
    converged_sigma_psi: float = _positive(0.1, "rad", "yaw uncertainty below which the gate applies")
    # A sensor whose every measurement has failed the gate for relock_s (of capture time) is taken
    # to be right and the filter wrong (a drifted pose, a bias jump, a velocity gone stale): the
    # states it informs get back their initial uncertainty plus the last residual squared, and the
    # gate lets it in again. 60 keeps a gated sensor out for good in practice.
    relock_s: float = _duration(1.0, "how long a sensor fails the gate before the filter re-anchors on it")
    # No measurement for longer than this (a stopped log, a dead link) and the estimate is stale:
    # the filter resets and starts again from what its sensors say (logged, counted).
    max_gap_s: float = _duration(2.0, "the longest silence the filter predicts across")

    def __post_init__(self):
        check_fields(self, "estimator", ConfigError)
        for field in dataclasses.fields(self):
            object.__setattr__(self, field.name, float(getattr(self, field.name)))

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
        values = read_settings(pathlib.Path(path), "estimator config", ConfigError)
        try:
            return cls.from_dict({} if values is None else values)
        except ConfigError as error:
            raise ConfigError(f"{path}: {error}") from error
