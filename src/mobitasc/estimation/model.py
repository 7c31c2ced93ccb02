"""The 11-state planar base model of the paper (Sec. III-D, Table I).

State x = (p (2), v (2), a (2), b_a (2), psi, omega, b_omega): world-frame position, velocity and
acceleration, accelerometer bias, yaw, yaw rate and gyro bias (SI units, radians).

Dynamics: constant acceleration for the translation, constant yaw rate for the rotation, biases as
random walks (the paper's F). The continuous model is dx = A x dt + G dw with white noise w of PSD
Q' = diag(q_a I2, q_ba I2, q_omega, q_bomega) entering the jerk, the bias rates, the angular
acceleration and the gyro-bias rate. Over an interval dt:

    F(dt) = exp(A dt) = I + A dt + A^2 dt^2 / 2                 (A is nilpotent)
    Q(dt) = int_0^dt exp(A s) G Q' G' exp(A s)' ds              (exact, closed form below)

This exact discretization satisfies Q(t1 + t2) = F(t2) Q(t1) F(t2)' + Q(t2) and F(-dt) = F(dt)^-1,
which the out-of-sequence methods rely on. (The paper's discrete G Q' G' with G = (T^3/6, T^2/2, T)
does not split over sub-intervals.)

Measurements, each three components, z = h(x) + e:

    imu    (ax, ay, wz):  R(psi)' a + b_a,  omega + b_omega
    wheel  (vx, vy, wz):  R(psi)' v,        omega
    camera (x, y, psi):   p,                psi              (yaw residual wrapped to [-pi, pi))

The residual functions fill a preallocated 11x3 transposed Jacobian (H') in place: the EKF runs
them every step and must not allocate.
"""

from __future__ import annotations

import math

import numpy as np

from mobitasc.estimation.config import EstimatorConfig
from mobitasc.jit import choose, compiled
from mobitasc.spatial import wrap_angle

N_STATES = 11
# State slices and indices.
P, V, A, BA = slice(0, 2), slice(2, 4), slice(4, 6), slice(6, 8)
PSI, OMEGA, BOMEGA = 8, 9, 10

# Sensor codes, in the order the model's tables are indexed.
IMU, WHEEL, CAMERA = 0, 1, 2
SENSOR_CODES = {"imu": IMU, "wheel": WHEEL, "camera": CAMERA}
SENSOR_NAMES = ("imu", "wheel", "camera")

TWO_PI = 2.0 * math.pi


def _transition_stack() -> np.ndarray:
    """(3, 121): F(dt) = [1, dt, dt^2] @ stack, flattened row-major."""
    stack = np.zeros((3, N_STATES, N_STATES))
    stack[0] = np.eye(N_STATES)
    for axis in range(2):
        stack[1, axis, 2 + axis] = 1.0  # p += v dt
        stack[1, 2 + axis, 4 + axis] = 1.0  # v += a dt
        stack[2, axis, 4 + axis] = 0.5  # p += a dt^2 / 2
    stack[1, PSI, OMEGA] = 1.0  # psi += omega dt
    return stack.reshape(3, -1)


def _noise_stack(config: EstimatorConfig) -> np.ndarray:
    """(5, 121): Q(dt) = [dt, dt^2, dt^3, dt^4, dt^5] @ stack, flattened row-major."""
    stack = np.zeros((5, N_STATES, N_STATES))

    def put(i, j, power, coefficient):
        stack[power - 1, i, j] = stack[power - 1, j, i] = coefficient

    qa, qba, qw, qbw = config.q_a, config.q_ba, config.q_omega, config.q_bomega
    for axis in range(2):
        p, v, a, b = axis, 2 + axis, 4 + axis, 6 + axis
        # White jerk through a triple integrator.
        put(p, p, 5, qa / 20.0)
        put(p, v, 4, qa / 8.0)
        put(p, a, 3, qa / 6.0)
        put(v, v, 3, qa / 3.0)
        put(v, a, 2, qa / 2.0)
        put(a, a, 1, qa)
        put(b, b, 1, qba)
    # White angular acceleration through a double integrator.
    put(PSI, PSI, 3, qw / 3.0)
    put(PSI, OMEGA, 2, qw / 2.0)
    put(OMEGA, OMEGA, 1, qw)
    put(BOMEGA, BOMEGA, 1, qbw)
    return stack.reshape(5, -1)


def transition_matrix(dt: float, stack: np.ndarray, out: np.ndarray) -> None:
    """F(dt) = F_0 + dt F_1 + dt^2 F_2 into ``out`` (n x n), the F_p being ``stack``'s rows."""
    n = out.shape[0]
    out[:] = (stack[0] + dt * stack[1] + dt * dt * stack[2]).reshape(n, n)


def _transition_loops(dt, stack, out):
    """transition_matrix entry by entry; each entry has one nonzero term at most, so the sum is exact in any order."""
    n = out.shape[0]
    d2 = dt * dt
    for i in range(n):
        for j in range(n):
            k = i * n + j
            out[i, j] = stack[0, k] + dt * stack[1, k] + d2 * stack[2, k]


def noise_matrix(dt: float, stack: np.ndarray, out: np.ndarray) -> None:
    """Q(dt) = dt Q_1 + dt^2 Q_2 + ... + dt^5 Q_5 into ``out`` (n x n), the Q_p being ``stack``'s rows."""
    n = out.shape[0]
    d2 = dt * dt
    powers = np.array([dt, d2, d2 * dt, d2 * d2, d2 * d2 * dt])  # the products the kernel forms
    out[:] = (powers @ stack).reshape(n, n)


def _noise_loops(dt, stack, out):
    """noise_matrix entry by entry, for the five powers of :func:`_noise_stack`."""
    n = out.shape[0]
    d2 = dt * dt
    d3, d4 = d2 * dt, d2 * d2
    d5 = d4 * dt
    for i in range(n):
        for j in range(n):
            k = i * n + j
            out[i, j] = dt * stack[0, k] + d2 * stack[1, k] + d3 * stack[2, k] + d4 * stack[3, k] + d5 * stack[4, k]


transition_kernel = compiled(_transition_loops)
noise_kernel = compiled(_noise_loops)
_transition = choose(transition_kernel, transition_matrix)
_noise = choose(noise_kernel, noise_matrix)

_F_STACK = _transition_stack()


class Discretization:
    """F(dt) and Q(dt) for any interval, computed into preallocated arrays (compiled, no allocation)."""

    def __init__(self, config: EstimatorConfig):
        self.transition_stack = _F_STACK  # F(dt) and Q(dt) as polynomials in dt, for the kernels
        self.noise_stack = _noise_stack(config)

    def transition(self, dt: float, out: np.ndarray) -> np.ndarray:
        """F(dt) into ``out`` (11x11, C-contiguous); dt may be negative (F(-dt) = F(dt)^-1)."""
        _transition(dt, _F_STACK, out)
        return out

    def noise(self, dt: float, out: np.ndarray) -> np.ndarray:
        """Q(dt) into ``out`` (11x11, C-contiguous), for dt >= 0."""
        _noise(dt, self.noise_stack, out)
        return out


def continuous_model(config: EstimatorConfig) -> tuple[np.ndarray, np.ndarray]:
    """(A, G Q' G'): the continuous-time generator and noise intensity the discretization integrates."""
    a = _F_STACK[1].reshape(N_STATES, N_STATES).copy()
    intensity = np.zeros((N_STATES, N_STATES))
    for axis in range(2):
        intensity[4 + axis, 4 + axis] = config.q_a
        intensity[6 + axis, 6 + axis] = config.q_ba
    intensity[OMEGA, OMEGA] = config.q_omega
    intensity[BOMEGA, BOMEGA] = config.q_bomega
    return a, intensity


def measurement_noise(config: EstimatorConfig) -> np.ndarray:
    """(3, 3): the measurement-noise variances per sensor code, one row per sensor."""
    return np.array(
        [
            [config.sigma_accel**2, config.sigma_accel**2, config.sigma_gyro**2],
            [config.sigma_wheel_v**2, config.sigma_wheel_v**2, config.sigma_wheel_omega**2],
            [config.sigma_camera_p**2, config.sigma_camera_p**2, config.sigma_camera_psi**2],
        ]
    )


def initial_covariance(config: EstimatorConfig) -> np.ndarray:
    """The estimator's initial covariance: diagonal, from the config's ``init_sigma_*`` keys."""
    c = config
    sigmas = [c.init_sigma_p] * 2 + [c.init_sigma_v] * 2 + [c.init_sigma_a] * 2 + [c.init_sigma_ba] * 2
    sigmas += [c.init_sigma_psi, c.init_sigma_omega, c.init_sigma_bomega]
    return np.diag(np.square(sigmas))


def measure(code: int, x: np.ndarray) -> np.ndarray:
    """h(x) for a sensor code: the noise-free measurement of state x."""
    c, s = math.cos(x[PSI]), math.sin(x[PSI])
    if code == IMU:
        ax, ay = x[4], x[5]
        return np.array([c * ax + s * ay + x[6], -s * ax + c * ay + x[7], x[OMEGA] + x[BOMEGA]])
    if code == WHEEL:
        vx, vy = x[2], x[3]
        return np.array([c * vx + s * vy, -s * vx + c * vy, x[OMEGA]])
    if code == CAMERA:
        return np.array([x[0], x[1], wrap_angle(x[PSI])])
    raise ValueError(f"unknown sensor code {code!r} (allowed: 0 imu, 1 wheel, 2 camera)")


class PlanarBaseModel:
    """Residuals z - h(x) and Jacobians of the three sensors, written for the EKF's hot path.

    ``residual(code, x, z)`` returns the residual as a list of three floats and the transposed
    Jacobian H' (11x3), which is owned by the model and overwritten by the next call for that sensor.
    Subclass and override :meth:`imu`, :meth:`wheel` or :meth:`camera` to change a sensor's model.
    """

    def __init__(self):
        # One array for the three sensors' H', so that a compiled kernel takes them as one argument.
        self.jacobians = np.zeros((len(SENSOR_NAMES), N_STATES, 3))
        imu, wheel, camera = self.jacobians
        imu[6, 0] = imu[7, 1] = 1.0  # accelerometer bias
        imu[OMEGA, 2] = imu[BOMEGA, 2] = 1.0  # gyro: omega + b_omega
        wheel[OMEGA, 2] = 1.0
        camera[0, 0] = camera[1, 1] = camera[PSI, 2] = 1.0
        self._functions = (self.imu, self.wheel, self.camera)

    def residual(self, code: int, x: np.ndarray, z) -> tuple[list, np.ndarray]:
        jacobian_t = self.jacobians[code]
        return self._functions[code](x, z, jacobian_t), jacobian_t

    @staticmethod
    def _body_frame(x: np.ndarray, first: int, z, jacobian_t: np.ndarray) -> tuple[float, float]:
        """z[:2] - R(psi)' u for u = x[first:first+2]; writes d/du and d/dpsi into H'."""
        # item(): Python floats, whose arithmetic is the same as numpy scalars' but faster.
        psi, ux, uy = x.item(PSI), x.item(first), x.item(first + 1)
        c, s = math.cos(psi), math.sin(psi)
        jacobian_t[first, 0] = c
        jacobian_t[first + 1, 0] = s
        jacobian_t[first, 1] = -s
        jacobian_t[first + 1, 1] = c
        jacobian_t[PSI, 0] = -s * ux + c * uy
        jacobian_t[PSI, 1] = -c * ux - s * uy
        return z[0] - (c * ux + s * uy), z[1] - (c * uy - s * ux)

    def imu(self, x: np.ndarray, z, jacobian_t: np.ndarray) -> list:
        r0, r1 = self._body_frame(x, 4, z, jacobian_t)
        return [r0 - x.item(6), r1 - x.item(7), z[2] - x.item(OMEGA) - x.item(BOMEGA)]

    def wheel(self, x: np.ndarray, z, jacobian_t: np.ndarray) -> list:
        r0, r1 = self._body_frame(x, 2, z, jacobian_t)
        return [r0, r1, z[2] - x.item(OMEGA)]

    def camera(self, x: np.ndarray, z, jacobian_t: np.ndarray) -> list:
        # Wrap the yaw residual: the state's yaw is continuous, the camera's lies in (-pi, pi].
        dpsi = (z[2] - x.item(PSI) + math.pi) % TWO_PI - math.pi
        return [z[0] - x.item(0), z[1] - x.item(1), dpsi]


def paper_residual(code: int, x: np.ndarray, z0: float, z1: float, z2: float, jacobian_t: np.ndarray) -> tuple:
    """:class:`PlanarBaseModel`'s residual of sensor ``code`` as one function: the definition of
    :data:`residual_kernel`. ``jacobian_t`` is the model's H' of that sensor (its constant entries set)."""
    r = _PAPER._functions[code](x, (z0, z1, z2), jacobian_t)
    return r[0], r[1], r[2]


def _residual_loops(code, x, z0, z1, z2, jacobian_t):
    """paper_residual in compiled form: the same formulas, written out per sensor."""
    if code == CAMERA:
        dpsi = (z2 - x[PSI] + math.pi) % TWO_PI - math.pi
        return z0 - x[0], z1 - x[1], dpsi
    first = 4 if code == IMU else 2  # the body-frame acceleration or velocity
    psi, ux, uy = x[PSI], x[first], x[first + 1]
    c, s = math.cos(psi), math.sin(psi)
    jacobian_t[first, 0] = c
    jacobian_t[first + 1, 0] = s
    jacobian_t[first, 1] = -s
    jacobian_t[first + 1, 1] = c
    jacobian_t[PSI, 0] = -s * ux + c * uy
    jacobian_t[PSI, 1] = -c * ux - s * uy
    r0, r1 = z0 - (c * ux + s * uy), z1 - (c * uy - s * ux)
    if code == IMU:
        return r0 - x[6], r1 - x[7], z2 - x[OMEGA] - x[BOMEGA]
    return r0, r1, z2 - x[OMEGA]


_PAPER = PlanarBaseModel()
residual_kernel = compiled(_residual_loops)
