"""The base's sensors and the F/T sensor: each with its own rate, noise, bias and delay.

Every reading is time-stamped at capture (``t_capture``, the physics step at which it was taken)
and becomes available to the controller at ``t_arrival`` = capture + the sensor's delay. The world
calls :meth:`sample` only when a sensor is due (``next_time``), so sensors cost nothing between
their samples. Randomness comes from a generator handed to :meth:`reset`, one per sensor, so the
same seed gives the same readings bit for bit. The IMU, the wheel encoders and the F/T sensor take
their normal draws from the generator in blocks (:class:`_DrawBlock`): the same numbers in the same
order, without a generator call per reading.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mobitasc.errors import SimConfigError
from mobitasc.fields import bounded, check_fields
from mobitasc.interface import Measurement
from mobitasc.jit import choose
from mobitasc.sim._kernels import encoder_kernel, ft_kernel, imu_kernel, imu_true_kernel, plate_wrench_kernel
from mobitasc.sim.base_drive import WheelKinematics
from mobitasc.sim.validate import check_pair


def imu_true(state, mount, out):
    """(ax, ay, wz) of the IMU at ``mount`` (base frame) for the base state (rows pose, velocity,
    acceleration), into out: a_point = a_origin + alpha z x r - w^2 r (planar rigid body, r the
    mount in the world's axes), turned into the base frame."""
    psi, w, alpha = state[0, 2], state[1, 2], state[2, 2]
    c, s = math.cos(psi), math.sin(psi)
    rotation = np.array([[c, -s], [s, c]])
    r = rotation @ mount
    z_cross_r = np.array([-r[1], r[0]])
    acceleration = state[2, :2] + alpha * z_cross_r - w * w * r
    out[:2] = rotation.T @ acceleration
    out[2] = w
    return out


def imu_reading(state, mount, bias, params, draws, row):
    """An IMU reading: true values + bias + noise * draws[row, :3]; then the bias walks by walk *
    draws[row, 3:] (``bias`` updated). params rows: noise, walk."""
    noise, walk = params
    values = _imu_true(state, mount, np.empty(3)) + bias + noise * draws[row, :3]
    bias += walk * draws[row, 3:]
    return values


def _quantized(value, step):
    """value rounded to a multiple of step (half to even), where step > 0; else value."""
    return np.where(step > 0.0, np.rint(value / np.where(step > 0.0, step, 1.0)) * step, value)


def ft_reading(wrench, params, draws, row):
    """An F/T reading: wrench + offset + noise * draws[row], rounded to ``step`` per axis (0: not
    rounded). params rows: offset, noise, step."""
    offset, noise, step = params
    return _quantized(wrench + offset + noise * draws[row], step)


def plate_wrench(cfrc, com, origin, rot_t, out):
    """The wrench the plate puts on the sensor into out (6), in the frame whose transposed rotation is rot_t.

    cfrc: the plate's cfrc_int row (torque about the subtree's centre of mass ``com``, then force),
    what the parent exerts on the plate; the sensor feels the opposite: f = -f_c and, about the
    sensor origin o, tau_o = -(tau_c + (c - o) x f_c); both rotated into the sensor frame.
    """
    torque_c, force_c = cfrc[:3], cfrc[3:]
    out[:3] = rot_t @ -force_c
    out[3:] = rot_t @ -(torque_c + np.cross(com - origin, force_c))
    return out


def encoder_reading(v, direction, steer, radii, settings, pinv, draws, row):
    """A wheel encoder reading: the least-squares body twist from noisy, quantized wheel speeds and steering angles.

    v: (n, 2) wheel contact velocities, direction: their angles. As WheelKinematics.wheel_states,
    each wheel steers the short way to the angle nearest its previous one (``steer``, updated),
    reversing its speed rather than turning beyond 90 degrees; a wheel at rest keeps its angle.
    True speeds come from the true ``radii``; the base computer assumes the nominal radius.
    draws[row]: the speeds' noise, then the angles'; settings: nominal radius, speed noise and
    step, steer noise and step (step 0: not quantized).
    """
    radius, speed_noise, speed_step, steer_noise, steer_step = settings
    n = steer.size
    speed = np.hypot(v[:, 0], v[:, 1]) / radius
    angle = np.where(speed > 1e-12, direction, steer)
    steer[:] = steer + np.remainder(angle - steer + 0.5 * np.pi, np.pi) - 0.5 * np.pi
    speed = np.where(np.cos(steer - angle) >= 0.0, speed, -speed) * (radius / radii)
    measured_speed = _quantized(speed + speed_noise * draws[row, :n], speed_step)
    measured_angle = _quantized(steer + steer_noise * draws[row, n:], steer_step)
    velocities = np.empty(2 * n)
    velocities[0::2] = measured_speed * radius * np.cos(measured_angle)
    velocities[1::2] = measured_speed * radius * np.sin(measured_angle)
    return pinv @ velocities


_imu_true = choose(imu_true_kernel, imu_true)
_imu_reading = choose(imu_kernel, imu_reading)
_ft_reading = choose(ft_kernel, ft_reading)
_encoder_reading = choose(encoder_kernel, encoder_reading)
plate_wrench_step = choose(plate_wrench_kernel, plate_wrench)


@dataclasses.dataclass(frozen=True)
class ImuConfig:
    """6-DOF IMU aligned with the base; the controller gets (ax, ay) body-frame and the yaw rate."""

    rate: float = bounded(100.0, 1.0, 1000.0, "Hz", "samples per second")
    delay: float = bounded(0.002, 0.0, 0.5, "s", "capture to arrival")
    accel_noise: float = bounded(0.02, 0.0, 5.0, "m/s^2", "white noise std per sample")
    gyro_noise: float = bounded(0.002, 0.0, 1.0, "rad/s", "white noise std per sample")
    accel_bias: float = bounded(0.05, 0.0, 5.0, "m/s^2", "std of the initial bias")
    gyro_bias: float = bounded(0.005, 0.0, 1.0, "rad/s", "std of the initial bias")
    accel_bias_walk: float = bounded(0.002, 0.0, 1.0, "m/s^2/sqrt(s)", "random-walk density of the bias")
    gyro_bias_walk: float = bounded(0.0002, 0.0, 0.1, "rad/s/sqrt(s)", "random-walk density of the bias")

    def __post_init__(self):
        check_fields(self, "imu", SimConfigError)


@dataclasses.dataclass(frozen=True)
class WheelEncoderConfig:
    """Wheel drive and steering encoders; the base computer turns them into a body twist."""

    rate: float = bounded(20.0, 1.0, 1000.0, "Hz", "samples per second")
    delay: float = bounded(0.01, 0.0, 0.5, "s", "capture to arrival")
    speed_noise: float = bounded(0.01, 0.0, 1.0, "rad/s", "wheel speed noise std")
    steer_noise: float = bounded(0.002, 0.0, 0.2, "rad", "steering angle noise std")
    # Up to 2**24: absolute encoders reach 23-24 bits; interpolated incremental ones, millions of counts.
    counts_per_rev: int = bounded(
        8192, 0, 2**24, "", "drive encoder counts per wheel revolution (0: no quantization)", integer=True
    )
    steer_counts_per_rev: int = bounded(
        16384, 0, 2**24, "", "steering encoder counts per revolution (0: no quantization)", integer=True
    )
    radius_error: float = bounded(
        0.002, 0.0, 0.1, "", "relative std of each wheel's true radius against the nominal (a scale bias)"
    )

    def __post_init__(self):
        check_fields(self, "wheel", SimConfigError)


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """Roof camera tracking the base marker: slow, late, sometimes missing."""

    rate: float = bounded(3.0, 0.5, 25.0, "Hz", "nominal frame rate")
    period_jitter: float = bounded(0.01, 0.0, 0.1, "s", "std of each frame period")
    delay_range: tuple[float, float] = bounded((0.1, 0.4), 0.0, 2.0, "s", "processing delay bounds (min, max)")
    delay_jitter: float = bounded(0.03, 0.0, 0.5, "s", "std of the per-frame delay around the episode's delay")
    dropout: float = bounded(0.05, 0.0, 0.9, "", "probability that a frame is lost")
    position_noise: float = bounded(0.003, 0.0, 0.1, "m", "std")
    yaw_noise: float = bounded(0.005, 0.0, 0.2, "rad", "std")
    position_bias: float = bounded(0.002, 0.0, 0.1, "m", "std of the episode's calibration offset per axis")
    yaw_bias: float = bounded(0.002, 0.0, 0.1, "rad", "std of the episode's yaw offset")

    def __post_init__(self):
        check_fields(self, "camera", SimConfigError)
        check_pair("camera.delay_range", self.delay_range)
        if self.period_jitter >= 0.5 / self.rate:
            raise SimConfigError(
                f"camera.period_jitter: {self.period_jitter} must stay below half the frame period, {0.5 / self.rate}"
            )


@dataclasses.dataclass(frozen=True)
class FtConfig:
    """ATI Mini40-like 6-axis force/torque sensor under the plate, read at the control rate."""

    delay: float = bounded(0.0, 0.0, 0.1, "s", "capture to arrival")
    force_noise: float = bounded(0.02, 0.0, 5.0, "N", "std per axis")
    torque_noise: float = bounded(0.0005, 0.0, 1.0, "N m", "std per axis")
    force_offset: float = bounded(0.3, 0.0, 20.0, "N", "std of the episode's offset per axis (to be tared)")
    torque_offset: float = bounded(0.005, 0.0, 2.0, "N m", "std of the episode's offset per axis")
    force_resolution: float = bounded(0.005, 0.0, 1.0, "N", "quantization step (1/200 N), 0 for none")
    torque_resolution: float = bounded(0.000125, 0.0, 0.1, "N m", "quantization step (1/8000 N m), 0 for none")

    def __post_init__(self):
        check_fields(self, "ft", SimConfigError)


class _DrawBlock:
    """Rows of ``width`` standard normal draws, taken from the generator ``rows`` at a time.

    The generator fills an array in order, so row k holds the draws that the k-th call of
    ``rng.standard_normal(width)`` would have given.
    """

    def __init__(self, rng: np.random.Generator, width: int, rows: int = 1024):
        self.rng, self.width, self.rows = rng, width, rows
        self.draws = np.empty((0, width))
        self.row = 0

    def next_row(self) -> int:
        """The index in ``draws`` of the next row (a new block drawn when this one is used up)."""
        if self.row == len(self.draws):
            self.draws = self.rng.standard_normal((self.rows, self.width))
            self.row = 0
        self.row += 1
        return self.row - 1


class Imu:
    """Accelerometer from the true acceleration of its mounting point; gyro from the yaw rate."""

    def __init__(self, config: ImuConfig, mount_xy):
        self.config = config
        self.mount = np.array(mount_xy, float)  # IMU position in the base frame, m (x, y)
        self.period = 1.0 / config.rate
        self.bias = np.zeros(3)  # (ax, ay, wz) bias now
        self.next_time = 0.0

    def reset(self, rng: np.random.Generator) -> None:
        c = self.config
        self.rng = rng
        self.bias[:] = rng.standard_normal(3) * (
            c.accel_bias,
            c.accel_bias,
            c.gyro_bias,
        )
        # Rows noise, bias walk per sample (one array for the kernel); a sample's six draws are its
        # noise, then its bias walk.
        self._params = np.array(
            [
                [c.accel_noise, c.accel_noise, c.gyro_noise],
                np.array([c.accel_bias_walk, c.accel_bias_walk, c.gyro_bias_walk]) * math.sqrt(self.period),
            ]
        )
        self._draws = _DrawBlock(rng, 6)
        self.next_time = 0.0
        self._count = 0

    def true_values(self, state: np.ndarray) -> np.ndarray:
        """(ax, ay, wz) without noise and bias: the mounting point's acceleration in the base frame."""
        return _imu_true(state, self.mount, np.empty(3))

    def sample(self, t: float, state: np.ndarray) -> Measurement:
        draws = self._draws
        row = draws.next_row()
        # The bias walks between samples: the reading uses the bias at capture (one kernel call).
        values = _imu_reading(state, self.mount, self.bias, self._params, draws.draws, row)
        self._count += 1
        self.next_time = self._count * self.period
        return Measurement("imu", t, t + self.config.delay, values)


class WheelEncoder:
    """Wheel speeds and steering angles (quantized, noisy) turned into a twist by least squares."""

    def __init__(self, config: WheelEncoderConfig, kinematics: WheelKinematics):
        self.config = config
        self.kinematics = kinematics
        self.period = 1.0 / config.rate
        n = len(kinematics.positions)
        self.steer = np.zeros(n)  # true steering angles now
        self.radii = np.full(n, kinematics.radius)  # true wheel radii
        c = config
        speed_step = 2 * math.pi / c.counts_per_rev * c.rate if c.counts_per_rev else 0.0
        steer_step = 2 * math.pi / c.steer_counts_per_rev if c.steer_counts_per_rev else 0.0
        # For the kernel: the nominal radius, then each noise and its quantization step (0: none).
        self._settings = np.array([kinematics.radius, c.speed_noise, speed_step, c.steer_noise, steer_step])
        self.next_time = 0.0

    def reset(self, rng: np.random.Generator) -> None:
        self.rng = rng
        n = len(self.steer)
        self.steer[:] = 0.0
        self.radii[:] = self.kinematics.radius * (1.0 + self.config.radius_error * rng.standard_normal(n))
        # A sample's draws: the speeds' noise, then the steering angles'.
        self._draws = _DrawBlock(rng, 2 * n)
        self.next_time = 0.0
        self._count = 0

    def sample(self, t: float, twist: np.ndarray) -> Measurement:
        kinematics, draws = self.kinematics, self._draws
        # WheelKinematics.wheel_states, the encoders' noise and counts and twist_from_wheels in one
        # kernel; the contact velocities' directions before it, by numpy's arctan2 (not libm's).
        # True wheel speeds come from the true radii; the base computer assumes the nominal one.
        v = kinematics.contact_velocities(twist)
        direction = np.arctan2(v[:, 1], v[:, 0])
        row = draws.next_row()
        values = _encoder_reading(
            v, direction, self.steer, self.radii, self._settings, kinematics.pinv, draws.draws, row
        )
        self._count += 1
        self.next_time = self._count * self.period
        return Measurement("wheel", t, t + self.config.delay, values)


class Camera:
    """Marker pose (x, y, psi) in the world, with the episode's delay, per-frame jitter and dropouts."""

    def __init__(self, config: CameraConfig, marker_xy):
        self.config = config
        self.marker = np.array(marker_xy, float)  # marker position in the base frame, m (x, y)
        self.period = 1.0 / config.rate
        self.bias = np.zeros(3)
        self.delay = 0.0
        self.next_time = 0.0

    def reset(self, rng: np.random.Generator) -> None:
        c = self.config
        self.rng = rng
        self.delay = float(rng.uniform(*c.delay_range))  # this episode's processing delay
        self.bias[:] = rng.standard_normal(3) * (
            c.position_bias,
            c.position_bias,
            c.yaw_bias,
        )
        self._noise = np.array([c.position_noise, c.position_noise, c.yaw_noise])
        self._last_arrival = -math.inf
        self.next_time = float(rng.uniform(0.0, self.period))  # frames are not in phase with the robot clock
        self.dropped = 0

    def true_values(self, state: np.ndarray) -> np.ndarray:
        psi = state[0, 2]
        c, s = math.cos(psi), math.sin(psi)
        return np.array(
            [
                state[0, 0] + c * self.marker[0] - s * self.marker[1],
                state[0, 1] + s * self.marker[0] + c * self.marker[1],
                psi,
            ]
        )

    def sample(self, t: float, state: np.ndarray) -> Measurement | None:
        """A frame captured at t, or None when it is lost."""
        c, rng = self.config, self.rng
        # Draw everything each frame, lost or not, so that a dropout does not shift later draws.
        noise = self._noise * rng.standard_normal(3)
        jitter = c.delay_jitter * rng.standard_normal()
        lost = rng.random() < c.dropout
        self.next_time += self.period + c.period_jitter * rng.standard_normal()
        if lost:
            self.dropped += 1
            return None
        delay = min(max(self.delay + jitter, c.delay_range[0]), c.delay_range[1])
        # The vision pipeline processes frames in order: a frame never overtakes the previous one.
        arrival = max(t + delay, self._last_arrival)
        self._last_arrival = arrival
        return Measurement("camera", t, arrival, self.true_values(state) + self.bias + noise)


class ForceTorque:
    """Adds the episode's offset, noise and quantization to the true plate wrench."""

    def __init__(self, config: FtConfig):
        self.config = config
        # Rows offset, noise, resolution (one array for the kernel); offset is the first.
        self._params = np.zeros((3, 6))
        self.offset = self._params[0]

    def reset(self, rng: np.random.Generator) -> None:
        c = self.config
        self.rng = rng
        self.offset[:] = rng.standard_normal(6) * np.repeat((c.force_offset, c.torque_offset), 3)
        self._params[1] = np.repeat((c.force_noise, c.torque_noise), 3)
        self._params[2] = np.repeat((c.force_resolution, c.torque_resolution), 3)
        self._draws = _DrawBlock(rng, 6)

    def sample(self, t: float, wrench: np.ndarray) -> Measurement:
        # Read every control period: the offset, noise and rounding in one kernel call.
        draws = self._draws
        row = draws.next_row()
        values = _ft_reading(wrench, self._params, draws.draws, row)
        return Measurement("ft", t, t + self.config.delay, values)
