"""The omnidirectional base: a holonomic drive under acceleration limits, and its four steered wheels.

The drive owns the base's true planar state (world frame: pose x, y, psi; velocity; acceleration).
It either follows a :class:`~mobitasc.sim.paths.BasePath` exactly, or, once a body twist has been
commanded, tracks the commanded twist through a first-order velocity loop whose acceleration is
clipped to the limits (the state is integrated exactly for a constant acceleration per physics step).
The velocity loop acts in the base frame, like the wheels' own loops.

In MuJoCo the base joints carry a large armature; each physics step the world writes the exact
pose and velocity and applies the generalized force M a + bias on the base joints. The base so
moves as the drive says (contact forces of a few newtons change its acceleration by about 1e-4 of
it, and the next step's write removes any drift), while everything on it (plate, cans, an arm on
top) feels the acceleration: the F/T sensor sees the plate's inertia as on the real base.

Wheels: each of the four wheels at contact point r_i (body frame) moves with v + w x r_i; its drive
speed is |v_i| / R and its steering angle the direction of v_i. The encoder twist is the least-squares
solution of the eight equations v_i = (vx - w ry_i, vy + w rx_i).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mobitasc.errors import SimConfigError
from mobitasc.fields import Range, bounded, check_fields
from mobitasc.sim.paths import BasePath
from mobitasc.sim.validate import check_pair

_WHEEL_XY = Range(-2.0, 2.0, "m")  # a wheel's contact point (x or y) in the body frame


@dataclasses.dataclass(frozen=True)
class BaseDriveConfig:
    """Drive limits and wheel geometry (body frame, origin on the base's vertical axis)."""

    speed_limit: float = bounded(0.6, 0.0, 2.0, "m/s", "commanded linear speed is clipped to it", low_open=True)
    yaw_rate_limit: float = bounded(0.5, 0.0, 3.0, "rad/s", "commanded yaw rate is clipped to it", low_open=True)
    accel_limit: float = bounded(0.5, 0.0, 5.0, "m/s^2", "linear acceleration (norm)", low_open=True)
    yaw_accel_limit: float = bounded(1.0, 0.0, 10.0, "rad/s^2", "yaw acceleration", low_open=True)
    time_constant: float = bounded(0.05, 0.001, 2.0, "s", "of the velocity loop that tracks commanded twists")
    wheel_positions: tuple[tuple[float, float], ...] = (
        (0.22, 0.18),
        (0.22, -0.18),
        (-0.22, 0.18),
        (-0.22, -0.18),
    )
    wheel_radius: float = bounded(0.075, 0.0, 0.5, "m", "nominal wheel radius", low_open=True)

    def __post_init__(self):
        check_fields(self, "base", SimConfigError)
        if len(self.wheel_positions) < 2:
            raise SimConfigError(f"base.wheel_positions: need at least 2 wheels, got {len(self.wheel_positions)}")
        for i, (x, y) in enumerate(self.wheel_positions):
            for axis, value in enumerate((x, y)):
                if not _WHEEL_XY.contains(value):
                    raise SimConfigError(
                        f"base.wheel_positions[{i}][{axis}]: {value!r} is not allowed; expected {_WHEEL_XY.allowed()}"
                    )
        if np.linalg.matrix_rank(wheel_matrix(np.array(self.wheel_positions, float))) < 3:
            raise SimConfigError("base.wheel_positions: the wheels must not all coincide (the twist is not observable)")


@dataclasses.dataclass(frozen=True)
class StartPoseConfig:
    """Where the base starts: offsets drawn per episode (uniform, from its seed) around the nominal start.

    The nominal start is the path's pose at t = 0 (or ``initial_base_pose`` without a path). The
    whole motion is shifted by the drawn offset: x and y in the world frame, and the heading, so
    that the base follows the same path from another start. Zero ranges give the nominal start.
    """

    x_range: tuple[float, float] = bounded((0.0, 0.0), -0.1, 0.1, "m", "(min, max) offset of x")
    y_range: tuple[float, float] = bounded((0.0, 0.0), -0.1, 0.1, "m", "(min, max) offset of y")
    yaw_range: tuple[float, float] = bounded((0.0, 0.0), -0.3, 0.3, "rad", "(min, max) offset of the heading")

    def __post_init__(self):
        check_fields(self, "start_pose", SimConfigError)
        for name in ("x_range", "y_range", "yaw_range"):
            check_pair(f"start_pose.{name}", getattr(self, name))

    def draw(self, rng: np.random.Generator) -> np.ndarray:
        """One episode's offset (x, y, yaw)."""
        return np.array([rng.uniform(*r) for r in (self.x_range, self.y_range, self.yaw_range)])


def wheel_matrix(positions: np.ndarray) -> np.ndarray:
    """A (2n x 3) with A @ (vx, vy, wz) = stacked wheel contact velocities (body frame)."""
    rows = []
    for x, y in positions:
        rows.append((1.0, 0.0, -y))
        rows.append((0.0, 1.0, x))
    return np.array(rows)


class WheelKinematics:
    """Wheel speeds and steering angles of a body twist, and the least-squares twist back."""

    def __init__(self, positions, radius: float):
        self.positions = np.array(positions, float)
        self.radius = radius
        self.matrix = wheel_matrix(self.positions)
        self.pinv = np.linalg.pinv(self.matrix)

    def contact_velocities(self, twist: np.ndarray) -> np.ndarray:
        """(n, 2) body-frame velocities of the wheel contact points."""
        return (self.matrix @ twist).reshape(-1, 2)

    def wheel_states(self, twist: np.ndarray, previous_steer: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Signed wheel speeds (rad/s) and steering angles (rad) for a body twist.

        A steering motor turns the short way: of the two angles that give the contact velocity
        (speed s at angle a, or -s at a + pi) the one nearer the previous angle is used; a wheel
        that stands still keeps its angle.
        """
        v = self.contact_velocities(twist)
        speed = np.hypot(v[:, 0], v[:, 1]) / self.radius
        angle = np.where(speed > 1e-12, np.arctan2(v[:, 1], v[:, 0]), previous_steer)
        # The angle nearest the previous one, modulo pi: turn at most 90 degrees, reverse the wheel instead.
        steer = previous_steer + np.remainder(angle - previous_steer + 0.5 * np.pi, np.pi) - 0.5 * np.pi
        return np.where(np.cos(steer - angle) >= 0.0, speed, -speed), steer

    def twist_from_wheels(
        self,
        speeds: np.ndarray,
        steers: np.ndarray,
        radii: np.ndarray | float | None = None,
    ) -> np.ndarray:
        """Least-squares body twist (vx, vy, wz) from wheel speeds and steering angles."""
        r = self.radius if radii is None else radii
        v = np.empty(2 * len(speeds))
        v[0::2] = speeds * r * np.cos(steers)
        v[1::2] = speeds * r * np.sin(steers)
        return self.pinv @ v


class BaseDrive:
    """The base's true planar motion (world frame), stepped with the physics."""

    def __init__(
        self,
        config: BaseDriveConfig,
        path: BasePath | None,
        initial_pose,
        dt: float,
        start_offset=(0.0, 0.0, 0.0),
    ):
        self.config = config
        self.path = path
        self.dt = dt
        self.initial_pose = np.array(initial_pose, float)
        # Added to the pose of the path (or to initial_pose): see StartPoseConfig.
        self.start_offset = np.array(start_offset, float)
        self.state = np.zeros((3, 3))  # rows: pose, velocity, acceleration (world)
        self.target = np.zeros(3)  # commanded body twist
        self.on_path = path is not None
        self.reset()

    def reset(self) -> None:
        self.state[:] = 0.0
        self.target[:] = 0.0
        self._time = 0.0
        self.on_path = self.path is not None
        if self.on_path:
            self.path.state(0.0, self.state)
            self.state[0] += self.start_offset
        else:
            self.state[0] = self.initial_pose + self.start_offset
        self._path_time = 0.0 if self.on_path else None  # when ``state`` was last read off the path

    def command(self, twist: np.ndarray | None) -> bool:
        """Set the commanded body twist (None: follow the path's twist). Returns False for a non-finite twist (taken as 0)."""
        if twist is None:
            if not self.on_path:
                self.target[:] = 0.0 if self.path is None else self._path_body_twist()
            return True
        twist = np.asarray(twist, float)
        finite = bool(np.all(np.isfinite(twist)))
        self.on_path = False
        c = self.config
        self.target[:] = twist if finite else 0.0
        speed = math.hypot(self.target[0], self.target[1])
        if speed > c.speed_limit:
            self.target[:2] *= c.speed_limit / speed
        self.target[2] = min(max(self.target[2], -c.yaw_rate_limit), c.yaw_rate_limit)
        return finite

    def _path_body_twist(self) -> np.ndarray:
        # Following the path's velocity from wherever the base is now (it left the path).
        psi = self.state[0, 2]
        c, s = math.cos(psi), math.sin(psi)
        v = self.path.state(self._time, np.empty((3, 3)))[1]
        return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]])

    def prepare(self, t: float) -> np.ndarray:
        """The state at the start of the physics step at time t, with the acceleration used over the step."""
        self._time = t
        state = self.state
        if self.on_path:
            # The world prepares the end of one period and the start of the next at the same t.
            if t != self._path_time:
                self.path.shifted_state(t, self.start_offset, state)
                self._path_time = t
            return state
        c = self.config
        psi, w = state[0, 2], state[1, 2]
        cs, sn = math.cos(psi), math.sin(psi)
        vx, vy = state[1, 0], state[1, 1]
        # The velocity loop runs in the base frame (the wheels): a constant commanded twist is
        # tracked without error, also while the base turns.
        ex = self.target[0] - (cs * vx + sn * vy)
        ey = self.target[1] - (-sn * vx + cs * vy)
        inv_tau = 1.0 / max(c.time_constant, self.dt)
        # Never overshoot the target within one step.
        bx, by = self._clip_norm(ex * inv_tau, ey * inv_tau, math.hypot(ex, ey) / self.dt)
        # World acceleration: the body-frame change turned into the world, plus w x v.
        ax, ay = self._clip_norm(cs * bx - sn * by - w * vy, sn * bx + cs * by + w * vx, c.accel_limit)
        alpha = (self.target[2] - w) * inv_tau
        limit = min(c.yaw_accel_limit, abs(self.target[2] - w) / self.dt)
        state[2, 0], state[2, 1], state[2, 2] = ax, ay, min(max(alpha, -limit), limit)
        return state

    @staticmethod
    def _clip_norm(x: float, y: float, limit: float) -> tuple[float, float]:
        n = math.hypot(x, y)
        return (x * limit / n, y * limit / n) if n > limit else (x, y)

    def advance(self) -> None:
        """Integrate the step started by :meth:`prepare` (constant acceleration; exact)."""
        if self.on_path:
            return
        s, dt = self.state, self.dt
        s[0] += s[1] * dt + 0.5 * dt * dt * s[2]
        s[1] += s[2] * dt

    def body_twist(self) -> np.ndarray:
        """The true body-frame twist (vx, vy, wz)."""
        psi = self.state[0, 2]
        c, s = math.cos(psi), math.sin(psi)
        v = self.state[1]
        return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]])
