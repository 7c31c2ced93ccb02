"""Base paths with varying velocity, analytic in time: pose, velocity and acceleration at any t.

A path gives the base's planar state in the world frame as a 3x3 array written into ``out``:
row 0 the pose (x, y, psi), row 1 the velocity (vx, vy, wz), row 2 the acceleration
(ax, ay, alpha). Paths are exact functions of time, so the simulated base, the IMU and the truth
log all agree to rounding.

The figure-eight and the random paths start at rest: a time warp ``g(t)`` eases in over
``ramp_time`` after ``start_time`` (its rate rises as (1 - cos)/2 from 0 to 1), so that velocity
and acceleration are continuous.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mobitasc.errors import SimConfigError
from mobitasc.fields import Range, bounded, check_fields
from mobitasc.jit import choose
from mobitasc.sim._kernels import random_path_kernel, warp_kernel
from mobitasc.sim.validate import check_pair


def eased_time(t: float, start: float, ramp: float) -> tuple[float, float, float]:
    """The warp g(t) and its first two derivatives: g's rate rises as (1 - cos)/2 from 0 to 1 over
    ``ramp`` s after ``start``, then stays 1 (g = tau - ramp / 2)."""
    tau = t - start
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= ramp:
        return tau - 0.5 * ramp, 1.0, 0.0
    phase = math.pi * tau / ramp
    g = 0.5 * tau - ramp / (2 * math.pi) * math.sin(phase)
    rate = 0.5 * (1 - math.cos(phase))
    rate_of_rate = 0.5 * math.pi / ramp * math.sin(phase)
    return g, rate, rate_of_rate


def random_path_state(t, start, ramp, offset, terms, shift, out):
    """The sums of sinusoids at warped time g into out (3x3), ``shift`` added to the pose row.

    Per coordinate p(g) = offset + sum A sin(w g + phase); the chain rule through the warp gives
    the velocity p'(g) g' and the acceleration p'(g) g'' + p''(g) g'^2. ``terms`` is (5, 3, n):
    w, phase, A, A w and A w^2 per coordinate.
    """
    g, dg, ddg = _eased_time(t, start, ramp)
    w, phase, amplitude, amplitude_w, amplitude_w2 = terms
    argument = w * g + phase
    sine = np.sin(argument)
    rate = np.sum(amplitude_w * np.cos(argument), axis=1)  # dp/dg
    curvature = np.sum(amplitude_w2 * sine, axis=1)  # -d2p/dg2
    out[0] = offset + np.sum(amplitude * sine, axis=1) + shift
    out[1] = rate * dg
    out[2] = rate * ddg - curvature * (dg * dg)
    return out


_eased_time = choose(warp_kernel, eased_time)
_random_path_state = choose(random_path_kernel, random_path_state)


class BasePath:
    """Planar base motion in the world frame, analytic in time."""

    def state(self, t: float, out: np.ndarray) -> np.ndarray:
        """Write (pose, velocity, acceleration) at time t into ``out`` (3x3) and return it."""
        raise NotImplementedError

    def shifted_state(self, t: float, shift: np.ndarray, out: np.ndarray) -> np.ndarray:
        """:meth:`state` with ``shift`` (x, y, psi) added to the pose: the base drive's start offset."""
        self.state(t, out)
        out[0] += shift
        return out


def path_extremes(path: BasePath, t_end: float, dt: float = 0.005) -> tuple[float, float, float, float]:
    """Largest linear speed, linear acceleration, yaw rate and yaw acceleration on [0, t_end] (sampled)."""
    out = np.empty((3, 3))
    peaks = np.zeros(4)
    for t in np.arange(0.0, t_end + dt, dt):
        path.state(float(t), out)
        np.maximum(
            peaks,
            (
                math.hypot(*out[1, :2]),
                math.hypot(*out[2, :2]),
                abs(out[1, 2]),
                abs(out[2, 2]),
            ),
            out=peaks,
        )
    return tuple(float(p) for p in peaks)


@dataclasses.dataclass(frozen=True)
class FigureEightConfig:
    """A figure-eight (Lissajous 1:2) around a centre: x = cx + ax sin(th), y = cy + ay sin(2 th).

    The default keeps the plate under the arm's comfortable workspace: +-7 cm by +-5 cm around the
    base's nominal pose, speeds up to about 0.14 m/s and accelerations up to about 0.33 m/s^2.
    """

    center: tuple[float, float] = bounded((0.42, 0.22), -10.0, 10.0, "m", "world (x, y)")
    amplitude: tuple[float, float] = bounded((0.07, 0.05), 0.0, 0.5, "m", "(ax, ay)")
    period: float = bounded(5.0, 1.0, 600.0, "s", "for one figure-eight")
    yaw: float = bounded(0.0, -math.pi, math.pi, "rad", "mean heading")
    yaw_amplitude: float = bounded(0.05, 0.0, 0.5, "rad", "heading swing with the x motion")
    start_time: float = bounded(0.0, 0.0, 3600.0, "s", "the base rests before")
    ramp_time: float = bounded(2.0, 0.0, 60.0, "s", "easing in", low_open=True)
    speed_limit: float = bounded(0.3, 0.0, 0.6, "m/s", "the path is refused above it", low_open=True)
    accel_limit: float = bounded(0.5, 0.0, 2.0, "m/s^2", "the path is refused above it", low_open=True)

    def __post_init__(self):
        check_fields(self, "figure_eight", SimConfigError)


class FigureEight(BasePath):
    def __init__(self, config: FigureEightConfig = FigureEightConfig()):
        self.config = config
        self._omega = 2 * math.pi / config.period
        speed, accel, _, _ = path_extremes(self, config.start_time + config.ramp_time + config.period)
        if speed > config.speed_limit:
            raise SimConfigError(
                f"figure_eight.period: {config.period} s gives {speed:.3f} m/s, above speed_limit "
                f"{config.speed_limit} m/s; lengthen the period or shrink the amplitude"
            )
        if accel > config.accel_limit:
            raise SimConfigError(
                f"figure_eight.period: {config.period} s gives {accel:.3f} m/s^2, above accel_limit "
                f"{config.accel_limit} m/s^2; lengthen the period or shrink the amplitude"
            )

    def state(self, t: float, out: np.ndarray) -> np.ndarray:
        c = self.config
        g, dg, ddg = _eased_time(t, c.start_time, c.ramp_time)
        w = self._omega
        th, dth, ddth = w * g, w * dg, w * ddg
        s1, c1, s2, c2 = math.sin(th), math.cos(th), math.sin(2 * th), math.cos(2 * th)
        ax, ay, apsi = c.amplitude[0], c.amplitude[1], c.yaw_amplitude
        out[0, 0], out[0, 1], out[0, 2] = (
            c.center[0] + ax * s1,
            c.center[1] + ay * s2,
            c.yaw + apsi * s1,
        )
        out[1, 0], out[1, 1], out[1, 2] = (
            ax * c1 * dth,
            2 * ay * c2 * dth,
            apsi * c1 * dth,
        )
        out[2, 0] = ax * (c1 * ddth - s1 * dth * dth)
        out[2, 1] = 2 * ay * (c2 * ddth - 2 * s2 * dth * dth)
        out[2, 2] = apsi * (c1 * ddth - s1 * dth * dth)
        return out


@dataclasses.dataclass(frozen=True)
class RandomPathConfig:
    """A seeded random smooth path: sums of sinusoids in x, y and yaw, scaled under the limits.

    Frequencies are drawn in ``frequency_range``, phases uniformly, amplitudes with random weights;
    the amplitudes are then scaled so that bounds on the position excursion, speed and acceleration
    (sums of |A| w^k, which hold for every t) stay within the configured values.
    """

    center: tuple[float, float] = bounded((0.42, 0.22), -10.0, 10.0, "m", "world (x, y), where the path starts")
    radius: float = bounded(0.07, 0.0, 0.5, "m", "largest excursion from the centre per axis", low_open=True)
    yaw: float = bounded(0.0, -math.pi, math.pi, "rad", "starting heading")
    yaw_amplitude: float = bounded(0.05, 0.0, 0.5, "rad", "largest yaw excursion")
    terms: int = bounded(4, 1, 12, "", "sinusoids per coordinate")
    frequency_range: tuple[float, float] = bounded(
        (0.1, 0.5), 0.0, 2.0, "Hz", "(min, max) of the drawn frequencies", low_open=True
    )
    start_time: float = bounded(0.0, 0.0, 3600.0, "s", "the base rests before")
    ramp_time: float = bounded(2.0, 0.0, 60.0, "s", "easing in", low_open=True)
    speed_limit: float = bounded(0.2, 0.0, 0.6, "m/s", "the amplitudes are scaled under it", low_open=True)
    accel_limit: float = bounded(0.4, 0.0, 2.0, "m/s^2", "the amplitudes are scaled under it", low_open=True)
    yaw_rate_limit: float = bounded(0.3, 0.0, 0.5, "rad/s", "the yaw amplitudes are scaled under it", low_open=True)

    def __post_init__(self):
        check_fields(self, "random_path", SimConfigError)
        check_pair("random_path.frequency_range", self.frequency_range)


class RandomSmoothPath(BasePath):
    def __init__(self, config: RandomPathConfig, rng: np.random.Generator):
        self.config = config
        n = config.terms
        self._w = 2 * math.pi * rng.uniform(*config.frequency_range, size=(3, n))
        self._phase = rng.uniform(0.0, 2 * math.pi, size=(3, n))
        weights = rng.uniform(0.2, 1.0, size=(3, n))
        weights /= weights.sum(axis=1, keepdims=True)
        # Each coordinate is A sum_i wt_i (sin(w_i g + phi_i) - sin(phi_i)): its excursion is at most 2 A.
        amplitude = np.array([0.5 * config.radius, 0.5 * config.radius, 0.5 * config.yaw_amplitude])[:, None] * weights
        # g' <= 1 and g'' <= pi / (2 ramp): bounds of speed and acceleration for every t.
        ddg_max = math.pi / (2 * config.ramp_time)
        speed = np.sum(amplitude * self._w, axis=1)
        accel = np.sum(amplitude * (self._w**2 + self._w * ddg_max), axis=1)
        scale_xy = min(
            1.0,
            config.speed_limit / math.hypot(speed[0], speed[1]),
            config.accel_limit / math.hypot(accel[0], accel[1]),
        )
        scale_yaw = min(1.0, config.yaw_rate_limit / speed[2]) if speed[2] > 0 else 1.0
        amplitude[:2] *= scale_xy
        amplitude[2] *= scale_yaw
        self._amp = amplitude
        self._offset = np.array([config.center[0], config.center[1], config.yaw]) - np.sum(
            amplitude * np.sin(self._phase), axis=1
        )
        # state() runs every physics step on a dozen terms, where numpy's per-call overhead costs
        # several times the arithmetic: one kernel call on (w, phase, A, A w, A w^2) per coordinate.
        aw = amplitude * self._w
        self._terms = np.array([self._w, self._phase, amplitude, aw, aw * self._w])
        self._no_shift = np.zeros(3)

    def state(self, t: float, out: np.ndarray) -> np.ndarray:
        return self.shifted_state(t, self._no_shift, out)

    def shifted_state(self, t: float, shift: np.ndarray, out: np.ndarray) -> np.ndarray:
        c = self.config
        _random_path_state(t, c.start_time, c.ramp_time, self._offset, self._terms, shift, out)
        return out


class CirclePath(BasePath):
    """Uniform motion on a circle, heading along the tangent (body x forward), yaw unwrapped.

    For rate > 0 (counter-clockwise) the body-frame velocity is (radius * rate, 0) and the
    acceleration points to the centre, (0, radius * rate^2) in the body frame; the yaw rate is rate.
    Used to check the IMU against these analytic values.
    """

    def __init__(
        self,
        center=(0.42, 0.22),
        radius: float = 0.1,
        rate: float = 0.5,
        phase: float = 0.0,
    ):
        for key, value, allowed in (
            ("circle.radius", radius, Range(0.0, 5.0, "m", low_open=True)),
            ("circle.rate", rate, Range(-2.0, 2.0, "rad/s")),
        ):
            if not allowed.contains(value):
                raise SimConfigError(f"{key}: {value!r} is not allowed; expected {allowed.allowed()}")
        self.center, self.radius, self.rate, self.phase = (
            (float(center[0]), float(center[1])),
            radius,
            rate,
            phase,
        )

    def state(self, t: float, out: np.ndarray) -> np.ndarray:
        th = self.phase + self.rate * t
        c, s = math.cos(th), math.sin(th)
        r, w = self.radius, self.rate
        out[0, 0], out[0, 1], out[0, 2] = (
            self.center[0] + r * c,
            self.center[1] + r * s,
            th + math.copysign(0.5 * math.pi, w),
        )
        out[1, 0], out[1, 1], out[1, 2] = -r * w * s, r * w * c, w
        out[2, 0], out[2, 1], out[2, 2] = -r * w * w * c, -r * w * w * s, 0.0
        return out


def _sin2_blend(u: float, duration: float, v0: float, peak: float) -> tuple[float, float, float]:
    """Displacement, velocity and acceleration at u s into a blend of acceleration peak sin^2(pi u / duration).

    The acceleration rises from and returns to zero (finite jerk), and the blend changes the
    velocity by peak * duration / 2.
    """
    phase = 2 * math.pi * u / duration
    return (
        v0 * u + peak * (0.25 * u * u - duration * duration * (1 - math.cos(phase)) / (8 * math.pi**2)),
        v0 + peak * (0.5 * u - duration * math.sin(phase) / (4 * math.pi)),
        peak * math.sin(0.5 * phase) ** 2,
    )


# The farthest a sin^2 turnaround from +v to -v carries past its start, in units of v^2 / accel.
_TURN_OVERSHOOT = 1.0 + 4.0 / math.pi**2


@dataclasses.dataclass(frozen=True)
class ShuttleConfig:
    """Back and forth on a straight line at constant speed, with smooth turnarounds at the ends.

    The base rests at the start of the line until ``start_time``, speeds up to ``speed``, and then
    shuttles: a cruise at constant velocity, a turnaround (acceleration ``accel`` sin^2 shaped, from
    +speed to -speed), the cruise back, and so on. The whole motion stays within ``length`` along
    ``direction`` (centred on ``center``); the heading is constant. Cruises are where estimation
    errors show without the accelerations' own transients (the paper's Fig. 6 reading).

    The default runs diagonally (both world velocities nonzero, as in the paper's Fig. 6) through
    the part of the arm_fixed scene where the left arm holds its TCP over the plate corner with
    joint margins above about 10 degrees, and keeps the base box clear of the pick-up stand
    (y <= 0.27). At 0.1 m/s and 0.4 m/s^2 each cruise lasts 1.7 s and each turnaround 1 s.
    """

    center: tuple[float, float] = bounded((0.47, 0.20), -10.0, 10.0, "m", "world (x, y), the middle of the line")
    direction: float = bounded(0.6, -math.pi, math.pi, "rad", "world angle of the line")
    length: float = bounded(0.24, 0.0, 2.0, "m", "end to end", low_open=True)
    speed: float = bounded(0.1, 0.0, 0.6, "m/s", "cruise speed", low_open=True)
    accel: float = bounded(0.4, 0.0, 2.0, "m/s^2", "peak of the speed-up and the turnarounds", low_open=True)
    yaw: float = bounded(0.0, -math.pi, math.pi, "rad", "constant heading")
    start_time: float = bounded(2.0, 0.0, 3600.0, "s", "the base rests before")

    def __post_init__(self):
        check_fields(self, "shuttle", SimConfigError)
        turn = _TURN_OVERSHOOT * self.speed**2 / self.accel
        if self.length <= 2 * turn:
            raise SimConfigError(
                f"shuttle.length: {self.length} m leaves no cruise: the turnarounds at {self.speed} m/s and "
                f"{self.accel} m/s^2 take {2 * turn:.3f} m; lengthen it, slow down or raise accel"
            )


class ShuttlePath(BasePath):
    """The :class:`ShuttleConfig` motion; :meth:`cruising` and :meth:`cruises` tell where the velocity is constant."""

    def __init__(self, config: ShuttleConfig = ShuttleConfig()):
        self.config = config
        v, a = config.speed, config.accel
        self.ramp_time = 2 * v / a  # 0 -> v
        self.turn_time = 4 * v / a  # +v -> -v
        # Each cruise runs between the turnaround starts at -+half_cruise along the line.
        self.half_cruise = 0.5 * config.length - _TURN_OVERSHOOT * v * v / a
        self.cruise_time = 2 * self.half_cruise / v
        self.period = 2 * (self.cruise_time + self.turn_time)
        # The speed-up covers v^2 / a and ends where the first cruise begins.
        self._s0 = -self.half_cruise - v * v / a
        # s, when the first cruise begins (and with it the periodic cycle).
        self.cycle_start = config.start_time + self.ramp_time
        self._axis = (math.cos(config.direction), math.sin(config.direction))

    def _along(self, t: float) -> tuple[float, float, float]:
        """Position, velocity and acceleration along the line at time t."""
        c, v, a = self.config, self.config.speed, self.config.accel
        if t <= c.start_time:
            return self._s0, 0.0, 0.0
        if t < self.cycle_start:
            s, ds, dds = _sin2_blend(t - c.start_time, self.ramp_time, 0.0, a)
            return self._s0 + s, ds, dds
        u = math.fmod(t - self.cycle_start, self.period)
        # The cycle: cruise out, turnaround at the far end, cruise back, turnaround at the near end.
        for start, velocity in ((-self.half_cruise, v), (self.half_cruise, -v)):
            if u < self.cruise_time:
                return start + velocity * u, velocity, 0.0
            u -= self.cruise_time
            if u < self.turn_time:
                s, ds, dds = _sin2_blend(u, self.turn_time, velocity, -math.copysign(a, velocity))
                return -start + s, ds, dds
            u -= self.turn_time
        # Reached only when u rounds to the period: the next cycle's start.
        return -self.half_cruise, v, 0.0

    def state(self, t: float, out: np.ndarray) -> np.ndarray:
        s, ds, dds = self._along(t)
        (cx, cy), (ux, uy) = self.config.center, self._axis
        out[0, 0], out[0, 1], out[0, 2] = cx + s * ux, cy + s * uy, self.config.yaw
        out[1, 0], out[1, 1], out[1, 2] = ds * ux, ds * uy, 0.0
        out[2, 0], out[2, 1], out[2, 2] = dds * ux, dds * uy, 0.0
        return out

    def cruising(self, t: float) -> bool:
        """Whether the base moves at constant (nonzero) velocity at time t."""
        if t < self.cycle_start:
            return False
        return math.fmod(t - self.cycle_start, 0.5 * self.period) < self.cruise_time

    def cruises(self, t_end: float) -> list[tuple[float, float]]:
        """The constant-velocity intervals (start, end) that begin before t_end, clipped to it."""
        out, start = [], self.cycle_start
        while start < t_end:
            out.append((start, min(start + self.cruise_time, t_end)))
            start += 0.5 * self.period
        return out


def make_path(config, rng: np.random.Generator) -> BasePath | None:
    """The base path a SimConfig names (None: the base rests); "auto" is the figure-eight in
    arm_fixed and none in arm_on_base. ``rng`` draws the random path."""
    kind = config.path
    if kind == "auto":
        kind = "figure_eight" if config.arrangement == "arm_fixed" else "none"
    if kind == "figure_eight":
        return FigureEight(config.figure_eight)
    if kind == "random":
        return RandomSmoothPath(config.random_path, rng)
    if kind == "shuttle":
        return ShuttlePath(config.shuttle)
    return None
