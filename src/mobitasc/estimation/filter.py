"""The base-pose estimator: time-stamped measurements in, the pose estimate at any time out.

Measurements are pushed as they arrive, in any order; each is fused at its capture time. A
measurement captured after the newest node opens a new node there (the IMU sets the nominal 10 ms
grid; wheel and camera captures between grid points split the step instead of snapping to it).
A measurement captured before the newest node is out of sequence: camera frames go through the
selected OOSM method; late IMU or wheel samples (out-of-order arrival within a sensor) are replayed
exactly, except under ``al1``, which retrodicts every late measurement in constant time.

Methods (``OOSM_METHODS``; hyphens are accepted for underscores):

* ``replay``: exact rewind/replay over the history (equals the in-order filter).
* ``al1``: Bar-Shalom-Chen-Mallick Al1 retrodiction into the newest posterior, constant cost. The
  stored history is not rewritten, so a second frame in flight sees the older posteriors.
* ``apply_as_current``: a late frame is fused as if it had been captured at the newest node.
* ``ignore_camera``: camera frames are rejected (counted as ``camera_ignored``).
* ``oracle``: fuses camera frames exactly at their capture time, like ``replay``. It is the
  zero-delay reference when every frame is pushed as soon as it is captured
  (t_arrival == t_capture); :func:`estimate_log` arranges that by feeding the whole log in capture
  order, i.e. it peeks at each frame before it would have arrived.

Start: given ``initial_pose`` the filter starts there at ``initial_time``, at rest; with
``initial_pose=None`` it waits for its first usable camera frame and starts at the frame's capture
time from what the sensors say (:mod:`mobitasc.estimation.start`), then fuses the readings that
arrived before the frame but were captured after it (``catch_up``); the others it held count in
``stats.before_start``. A silence longer than ``max_gap_s`` resets it to that wait (logged, counted in
``stats.resets``). Times are kept relative to the first stamp, subtracted in the stamp's own type,
so epoch stamps given as Decimal or Fraction keep their resolution.

Rejections never raise: :meth:`BaseEstimator.push` returns False and counts the reason in
:attr:`BaseEstimator.stats` (``unknown_sensor``, ``bad_shape``, ``non_finite``, ``out_of_range``
(a value beyond ``MAX_READING``), ``duplicate`` (the same sensor, capture time and values as one
already taken), ``too_old``, ``gated``, ``camera_ignored``, ``numerical``).

The innovation gate keeps outliers out, but it would also keep a sensor out for good once the
filter has drifted from it (a pose drifted from the camera, an IMU bias jump, a velocity the
wheels no longer confirm). A sensor gated without a break for ``relock_s`` re-anchors the filter:
the states it informs (camera: position, velocity, yaw; IMU: its biases; wheels: velocity and yaw
rate) get back their initial variance plus the residual squared, and its next measurement passes
the gate (counted in ``stats.reanchored``). The camera under ``apply_as_current`` does not: its
frames fail the gate by their uncompensated delay.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from mobitasc.errors import EstimatorError
from mobitasc.estimation.config import EstimatorConfig
from mobitasc.estimation.ekf import EkfCore
from mobitasc.estimation.model import (
    CAMERA,
    IMU,
    N_STATES,
    OMEGA,
    PSI,
    SENSOR_CODES,
    WHEEL,
    PlanarBaseModel,
    initial_covariance,
)
from mobitasc.estimation.oosm import REANCHOR, Al1, History, reanchor, replay
from mobitasc.estimation.readings import (
    MAX_READING,
    EstimatorStats,
    finite_time,
    finite_triple,
    normalize_method,
    seconds_after,
)
from mobitasc.estimation.start import Reading, camera_start
from mobitasc.estimation.state import BaseState, sigma
from mobitasc.interface import Measurement
from mobitasc.spatial import wrap_angle

# Capture times closer than this (s) to an existing node are fused at that node: it absorbs float
# noise between sensor clocks (0.05 * 3 != 0.01 * 15) without snapping real sub-step offsets.
SAME_TIME = 1e-9

_LOG = logging.getLogger(__name__)

# The states a re-anchoring sensor resets, and the residual components whose squares widen each.
_ANCHORED = {
    CAMERA: ((0, 1, 2, 3, PSI), ((0,), (1,), (), (), (2,))),  # position, velocity, yaw
    IMU: ((6, 7, 10), ((0,), (1,), (2,))),  # accelerometer and gyro biases (body frame, like the residual)
    WHEEL: ((2, 3, OMEGA), ((0, 1), (0, 1), (2,))),  # world-frame velocity from a body-frame residual
}


class BaseEstimator:
    """The 11-state EKF of the base pose with out-of-sequence camera frames.

    ``initial_pose`` is (x, y, psi) at ``initial_time``; velocity, acceleration and biases start at
    zero, the covariance diagonal with the config's ``init_sigma_*``. ``initial_pose=None``: the
    measured start on the first usable camera frame (module docstring), which ``initial_state``
    (x, P at ``initial_time``, from :mod:`mobitasc.estimation.start`) replaces when given.
    ``model`` replaces the measurement models (the default is the paper's :class:`PlanarBaseModel`).
    """

    def __init__(
        self,
        config: EstimatorConfig = EstimatorConfig(),
        method: str = "replay",
        initial_pose=(0.0, 0.0, 0.0),
        initial_time: float = 0.0,
        model: PlanarBaseModel | None = None,
        *,
        initial_state: tuple[np.ndarray, np.ndarray] | None = None,
        catch_up: bool = True,
    ):
        if not isinstance(config, EstimatorConfig):
            raise TypeError(f"config must be an EstimatorConfig, got {type(config).__name__}")
        self.config = config
        self.method = normalize_method(method)
        self.catch_up = catch_up
        self._core = EkfCore(config, model if model is not None else PlanarBaseModel())
        self._al1 = Al1(self._core)
        self._replays = self.method != "al1"
        # Room for the window's nodes (100 Hz IMU, 20 Hz wheel, a few camera captures) twice over,
        # so that old nodes are dropped in bulk rather than every step.
        self._history = History(2 * (int(config.history_s * 130.0) + 16))
        self.stats = EstimatorStats()
        self._gated_since: dict[int, float] = {}  # capture time of the first gated measurement of a run, by sensor code
        # apply_as_current fuses frames at the wrong time: their residuals carry the delay, and
        # re-anchoring to them would pull the estimate back by it.
        self._anchoring = {code for code in _ANCHORED if not (code == CAMERA and self.method == "apply_as_current")}
        diagonal = np.diag(initial_covariance(config))
        self._initial_variance = {code: diagonal[list(states)] for code, (states, _) in _ANCHORED.items()}
        self._x = np.empty(N_STATES)
        self._p = np.empty((N_STATES, N_STATES))
        self._seen: dict[tuple, float] = {}  # (code, t, z) of the window's measurements: duplicates
        self._waiting: list[tuple[Reading, str]] = []  # readings before the start, in arrival order
        self._epoch = None  # the first stamp; every time is kept relative to it
        if initial_state is not None:
            x, P = (np.array(a, dtype=float) for a in initial_state)
            if x.shape != (N_STATES,) or P.shape != (N_STATES, N_STATES) or not np.isfinite(P).all():
                raise ValueError(f"initial_state must be a finite ({N_STATES},) state and its covariance")
            self._begin(self._relative(finite_time(initial_time)), x, P)
        elif initial_pose is not None:
            x0, y0, psi0 = finite_triple("initial_pose", initial_pose)
            x = np.zeros(N_STATES)
            x[0], x[1], x[PSI] = x0, y0, wrap_angle(psi0)
            self._begin(self._relative(finite_time(initial_time)), x, initial_covariance(config))

    @property
    def started(self) -> bool:
        """Whether the filter runs (False while it waits for a camera frame to start from)."""
        return self._history.n > 0

    @property
    def time(self) -> float:
        """Time of the newest node (the latest capture time fused); NaN before the start."""
        return self._absolute(self._history.last_time()) if self.started else math.nan

    def oldest_time(self) -> float:
        """The earliest capture time a late measurement may have and still be fused."""
        return self._absolute(self._oldest())

    def _oldest(self) -> float:
        history = self._history
        return max(float(history.times[0]), float(history.last_time()) - self.config.history_s)

    def _relative(self, t) -> float:
        """A stamp as seconds after the first one (see :func:`seconds_after`)."""
        if self._epoch is None:
            self._epoch = t
        return seconds_after(t, self._epoch)

    def _absolute(self, t: float) -> float:
        return float(self._epoch) + t

    def push(self, measurement: Measurement) -> bool:
        """Fuse one measurement at its capture time; False if rejected (the reason is counted)."""
        sensor = measurement.sensor
        code = SENSOR_CODES.get(sensor)
        if code is None:
            return self._reject(str(sensor), "unknown_sensor", f"unknown sensor {sensor!r}")
        values = measurement.values
        try:
            z = values.tolist() if type(values) is np.ndarray else [float(v) for v in values]
            stamp = measurement.t_capture
            finite = len(z) == 3 and math.isfinite(stamp) and math.isfinite(z[0] + z[1] + z[2])
        except (TypeError, ValueError):
            return self._reject(sensor, "bad_shape", f"{sensor} values must be three numbers, got {values!r}")
        if not finite:
            if len(z) != 3:
                return self._reject(sensor, "bad_shape", f"{sensor} values must be three numbers, got {values!r}")
            return self._reject(sensor, "non_finite", f"{sensor} at t={stamp}: non-finite time or values {z}")
        if not (abs(z[0]) <= MAX_READING and abs(z[1]) <= MAX_READING and abs(z[2]) <= MAX_READING):
            return self._reject(sensor, "out_of_range", f"{sensor} at t={stamp}: a value beyond {MAX_READING:g}: {z}")
        t = self._relative(stamp)
        key = (code, t, z[0], z[1], z[2])
        seen = self._seen
        if key in seen:
            return self._reject(sensor, "duplicate", f"{sensor} at t={stamp}: the same reading again {z}")
        seen[key] = t
        if len(seen) > 2 * self._history.capacity:
            self._forget(t)
        history = self._history
        if history.n == 0:
            return self._wait(t, code, z, sensor)
        t_k = history.times.item(history.n - 1)
        if t > t_k + self.config.max_gap_s:
            self._reset(t - t_k)
            return self._wait(t, code, z, sensor)
        if code == CAMERA:
            if self.method == "ignore_camera":
                return self._reject(sensor, "camera_ignored", "camera frames are ignored by method ignore_camera")
            if self.method == "apply_as_current" and t < t_k:
                t = t_k
        return self._fuse(t, code, z, sensor)

    def _fuse(self, t: float, code: int, z, sensor: str) -> bool:
        """Fuse z at its capture time t: a new node after the newest, that node, or a late measurement."""
        history = self._history
        t_k = history.times.item(history.n - 1)  # a Python float: its arithmetic is faster than numpy's
        if t > t_k + SAME_TIME:
            accepted = self._append(t, code, z)
        elif t >= t_k - SAME_TIME:
            accepted = self._update_node(history.n - 1, code, z)
        else:
            return self._late(t, code, z, sensor)
        if not accepted:
            return self._reject_gated(sensor, code, t, z)
        self._gated_since.pop(code, None)
        self.stats.accepted[sensor] += 1
        return True

    def _forget(self, t: float) -> None:
        """Drop the remembered readings older than the window: a repeat of one is refused as too old anyway."""
        cutoff = self._oldest() if self._history.n else t - self.config.history_s
        self._seen = {k: v for k, v in self._seen.items() if v >= cutoff}

    def _begin(self, t: float, x: np.ndarray, P: np.ndarray) -> None:
        self._history.reset(t, x, P)
        self._gated_since.clear()
        self._core.converged = False

    def _wait(self, t: float, code: int, z, sensor: str) -> bool:
        """Hold a reading until the start; on the first usable camera frame, start and catch up."""
        waiting = self._waiting
        if code != CAMERA:
            waiting.append(((t, code, z), sensor))
            if len(waiting) > self._history.capacity:  # keep the readings of one history window
                waiting[:] = [w for w in waiting if w[0][0] >= t - self.config.history_s]
            return True
        readings = [reading for reading, _ in waiting]
        self._begin(t, *camera_start(self.config, t, z, readings))
        self.stats.starts += 1
        self._waiting = []
        for (t_r, code_r, z_r), sensor_r in waiting:
            if self.catch_up and t_r >= t:
                self._fuse(t_r, code_r, z_r, sensor_r)
            else:
                self.stats.before_start += 1
        return True

    def _reset(self, gap: float) -> None:
        self.stats.resets += 1
        detail = (
            f"no measurement for {gap:.3f} s, more than max_gap_s {self.config.max_gap_s:g} s:"
            " restarting on the next camera frame"
        )
        self.stats.last_reset = detail
        _LOG.warning("base estimator reset: %s", detail)
        self._history.n = 0
        self._waiting = []

    def _append(self, t: float, code: int, z) -> bool:
        """Open a node at t after the newest one and fuse z there (the node stays even if z is gated)."""
        history = self._history
        history.make_room(t - self.config.history_s)
        i = history.n
        accepted = self._core.append(history.X, history.P, i, t - history.times[i - 1], code, z)
        history.times[i] = t
        history.measurements.append([(code, z)] if accepted else [])
        history.n = i + 1
        return accepted

    def _update_node(self, i: int, code: int, z) -> bool:
        history = self._history
        if not self._core.update(code, history.X[i], history.P[i], z):
            return False
        history.measurements[i].append((code, z))
        return True

    def _late(self, t: float, code: int, z, sensor: str) -> bool:
        oldest = self._oldest()
        if t < oldest:
            t, oldest = self._absolute(t), self._absolute(oldest)
            return self._reject(
                sensor, "too_old", f"{sensor} captured at t={t:.6f} s, before the oldest {oldest:.6f} s"
            )
        history = self._history
        n = history.n
        s = history.index_at_or_before(t)
        if not self._replays:
            result = self._al1.update(
                code, z, t, history.X[s], history.P[s], history.times[s],
                history.X[n - 1], history.P[n - 1], history.times[n - 1], gate=True,
            )  # fmt: skip
            if result is None:
                return self._reject(sensor, "numerical", f"{sensor} at t={t:.6f} s: Al1 prior not positive definite")
        elif t - history.times[s] <= SAME_TIME:
            result = self._update_node(s, code, z)
            if result:
                replay(self._core, history, s + 1)
        elif history.times[s + 1] - t <= SAME_TIME:
            result = self._update_node(s + 1, code, z)
            if result:
                replay(self._core, history, s + 2)
        else:
            # Fuse into a scratch node first, so a gated measurement leaves the history untouched.
            self._core.predict(history.X[s], history.P[s], t - history.times[s], self._x, self._p)
            result = self._core.update(code, self._x, self._p, z)
            if result:
                history.make_room(history.last_time() - self.config.history_s)
                s = history.index_at_or_before(t)
                history.insert(s + 1, t)
                history.X[s + 1], history.P[s + 1] = self._x, self._p
                history.measurements[s + 1].append((code, z))
                replay(self._core, history, s + 2)
        if not result:
            return self._reject_gated(sensor, code, t, z)
        self._gated_since.pop(code, None)
        self.stats.accepted[sensor] += 1
        self.stats.out_of_sequence += 1
        return True

    def _reject_gated(self, sensor: str, code: int, t: float, z) -> bool:
        d2 = self._core.last_mahalanobis2
        detail = f"{sensor} at t={self._absolute(t):.6f} s: innovation distance^2 {d2:.3g} beyond the gate {self._core.gate:.3g}"
        if code in self._anchoring:
            since = self._gated_since.setdefault(code, t)
            if t - since >= self.config.relock_s:
                self._reanchor(sensor, code, t, z)
        return self._reject(sensor, "gated", detail)

    def _reanchor(self, sensor: str, code: int, t: float, z) -> None:
        """Reset the states ``code`` informs from the node at or before t on (under al1, the newest node)."""
        history = self._history
        s = history.index_at_or_before(t)
        self._core.predict(history.X[s], history.P[s], t - history.times[s], self._x, self._p)
        residual, _ = self._core.model.residual(code, self._x, z)
        states, components = _ANCHORED[code]
        variances = tuple(
            float(v) + sum(residual[c] ** 2 for c in widening)
            for v, widening in zip(self._initial_variance[code], components)
        )
        # At the capture time, so that the sensor's next measurement (which may be late too) sees
        # it; al1 keeps no consistent history to replay, only its newest posterior.
        node = s if self._replays else history.n - 1
        reanchor(history.P[node], states, variances)
        self._core.converged = False
        history.measurements[node].append((REANCHOR, (states, variances)))
        if node < history.n - 1:
            replay(self._core, history, node + 1)
        self._gated_since.pop(code, None)
        self.stats.reanchored[sensor] = self.stats.reanchored.get(sensor, 0) + 1

    def _reject(self, sensor: str, reason: str, detail: str) -> bool:
        stats = self.stats
        stats.rejected[reason] += 1
        stats.rejected_by_sensor[sensor] = stats.rejected_by_sensor.get(sensor, 0) + 1
        stats.last_rejection = f"{reason}: {detail}"
        return False

    def estimate(self, t: float) -> BaseState:
        """The estimate at time t, predicted from the last node at or before t; the filter is unchanged.

        t may lie ahead of the newest node (prediction) or inside the history window.
        """
        asked, x, cov = self._posterior(t)
        x, cov = x.copy(), cov.copy()  # the caller's to keep
        return BaseState(asked, x[0:2], wrap_angle(x.item(PSI)), x[2:4], x.item(OMEGA), x[4:6], cov, x)

    def estimate_row(self, t: float) -> tuple[float, ...]:
        """:meth:`estimate` as an ``EST_COLUMNS`` row (t, x, y, psi, vx, vy, wz, sx, sy, spsi), without
        its arrays; a negative variance gives a NaN sigma."""
        asked, x, cov = self._posterior(t)
        p = x.tolist()
        sx, sy, spsi = sigma(cov.item(0, 0)), sigma(cov.item(1, 1)), sigma(cov.item(PSI, PSI))
        return asked, p[0], p[1], wrap_angle(p[PSI]), p[2], p[3], p[OMEGA], sx, sy, spsi

    def _posterior(self, t: float) -> tuple[float, np.ndarray, np.ndarray]:
        """(t as a float, x, P) at time t, from the last node at or before it: that node's own arrays if
        t is its time (F(0) = I, Q(0) = 0), else a prediction in scratch; to be read, not kept."""
        if not math.isfinite(t):
            raise ValueError(f"estimate time must be finite, got {t!r}")
        if not self.started:
            raise EstimatorError("no estimate yet: the estimator waits for a camera frame to start from")
        asked, t = float(t), self._relative(t)
        history = self._history
        n = history.n
        if t >= history.times.item(n - 1):
            s = n - 1
        else:
            s = history.index_at_or_before(t)
            if s < 0:
                start = self._absolute(history.times[0])
                raise ValueError(f"estimate time t={asked} s is before the history, which starts at {start} s")
        dt = t - history.times.item(s)
        if dt == 0.0:
            return asked, history.X[s], history.P[s]
        self._core.predict(history.X[s], history.P[s], dt, self._x, self._p)
        return asked, self._x, self._p
