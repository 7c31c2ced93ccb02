"""Injected faults: sensor measurements gone wrong and an external push, each on a schedule.

Every fault kind has its own section (:class:`FaultsConfig`): off unless ``enabled``, it acts from
``start`` s after its ``trigger`` for ``duration`` s with a kind-specific ``magnitude``. The trigger
is ``time`` (the episode's start) or ``contact`` (the first time a held can touches the plate, so
that a fault hits the placing phases whatever the seed). Kinds and what they do:

* ``camera_dropout``: each frame captured in the window is lost with probability ``magnitude``.
* ``camera_late``: each frame captured in the window arrives up to ``magnitude`` s later (uniform):
  frames overtake each other and those beyond the estimator's history arrive too old to fuse.
* ``imu_bias_jump``: ``magnitude`` m/s^2 added to ax and ay and ``gyro`` rad/s to the yaw rate.
* ``encoder_slip``: the wheel odometry reports (1 + ``magnitude``) times the true twist.
* ``non_finite``: each reading of the listed ``sensors`` is, with probability ``magnitude``,
  delivered with one component NaN, +inf or -inf (as a broken driver would send it).
* ``ft_spike``: each F/T reading, with probability ``probability``, has ``magnitude`` N (random
  sign) added to one force axis.
* ``contact_push``: an obstacle pushes the plate with ``magnitude`` N along ``direction`` (plate
  frame), applied in MuJoCo (``xfrc_applied``): a real force that the F/T sensor feels.

The world hands each measurement to :meth:`FaultInjector.apply` after sampling (before its
arrival queue), and calls :meth:`FaultInjector.after_period` once per control period. The
injector draws from its own random stream, so a fault leaves every other draw of the episode
as it was: an episode with a fault and the same seed without it differ only by the fault.

Link faults act on the EGM link only (a run with ``--link egm``), where its datagrams travel: the
robot side's server (:class:`~mobitasc.io.egm.server.EgmRobotServer`, in the robot's process)
loses them through a :class:`~mobitasc.io.egm.faults.LinkFaultInjector`, on the robot's clock. :class:`FaultInjector`
leaves them alone but for noting the contact that a ``contact`` trigger waits for. Each has a
``direction``: ``both``, ``to_robot`` (the controller's ``EgmSensor`` and side commands) or
``to_controller`` (the robot's ``EgmRobot`` and side records).

* ``egm_packet_loss``: each EGM datagram in the window is lost with probability ``magnitude``
  (the side channel, which stands in for the sensors' own buses, is left alone).
* ``egm_outage``: in the window the link carries nothing, side channel included (``magnitude``:
  the fraction lost, 1 by default). By default it cuts the robot's feedback: the controller's
  watchdog then sends zero velocity every period, which the robot applies, until feedback returns.
  Cut ``to_robot`` or ``both``, no zero can reach the robot: it keeps its last reference, as an
  ABB controller does up to ``\\CommTimeout``.
"""

from __future__ import annotations

import dataclasses
import math
import typing

import numpy as np

from mobitasc.errors import SimConfigError
from mobitasc.fields import bounded, check_fields
from mobitasc.interface import SENSORS, Measurement

TRIGGERS = ("time", "contact")
MAX_TIME = 3600.0  # s: a start or duration up to the longest episode a scenario allows


def _start(default: float):
    return bounded(default, 0.0, MAX_TIME, "s", "after the trigger")


def _duration(default: float):
    return bounded(default, 0.0, MAX_TIME, "s", "how long the fault acts")


@dataclasses.dataclass(frozen=True)
class FaultConfig:
    """When and how hard a fault acts; each kind below sets its defaults and its magnitude's range."""

    KIND: typing.ClassVar[str] = ""

    enabled: bool = False
    trigger: str = "time"  # "time": from the episode's start; "contact": from the first held-can contact with the plate
    start: float = _start(0.0)
    duration: float = _duration(5.0)
    magnitude: float = bounded(1.0, 0.0, 1.0, "", "kind-specific (see the module docstring)")

    def __post_init__(self):
        name = f"faults.{self.KIND}"
        if not isinstance(self.enabled, bool):
            raise SimConfigError(f"{name}.enabled: expected true or false, got {self.enabled!r}")
        if self.trigger not in TRIGGERS:
            raise SimConfigError(f"{name}.trigger: {self.trigger!r} is not one of {', '.join(TRIGGERS)}")
        check_fields(self, name, SimConfigError)


@dataclasses.dataclass(frozen=True)
class CameraDropout(FaultConfig):
    """Roof camera frames lost: the estimate runs on IMU and wheels alone, then takes the camera back."""

    KIND: typing.ClassVar[str] = "camera_dropout"
    trigger: str = "contact"
    start: float = _start(0.0)
    duration: float = _duration(5.0)
    magnitude: float = bounded(1.0, 0.0, 1.0, "", "probability that a frame is lost")


@dataclasses.dataclass(frozen=True)
class CameraLate(FaultConfig):
    """Frames arrive late and out of order, some beyond the estimator's history (1.5 s by default)."""

    KIND: typing.ClassVar[str] = "camera_late"
    start: float = _start(5.0)
    duration: float = _duration(20.0)
    magnitude: float = bounded(3.0, 0.0, 10.0, "s", "the largest extra delay")


@dataclasses.dataclass(frozen=True)
class ImuBiasJump(FaultConfig):
    """A step in the accelerometer (and gyro) bias, as after a knock or a temperature jump."""

    KIND: typing.ClassVar[str] = "imu_bias_jump"
    start: float = _start(8.0)
    duration: float = _duration(MAX_TIME)
    magnitude: float = bounded(0.5, -5.0, 5.0, "m/s^2", "on ax and ay")
    gyro: float = bounded(0.02, -1.0, 1.0, "rad/s", "on the yaw rate")


@dataclasses.dataclass(frozen=True)
class EncoderSlip(FaultConfig):
    """The wheels slip: odometry overstates the motion (a negative magnitude understates it)."""

    KIND: typing.ClassVar[str] = "encoder_slip"
    start: float = _start(8.0)
    duration: float = _duration(10.0)
    magnitude: float = bounded(0.3, -0.9, 2.0, "", "relative error of the twist")


@dataclasses.dataclass(frozen=True)
class NonFinite(FaultConfig):
    """Readings with NaN or infinite components, from any sensor."""

    KIND: typing.ClassVar[str] = "non_finite"
    start: float = _start(5.0)
    duration: float = _duration(20.0)
    magnitude: float = bounded(0.1, 0.0, 1.0, "", "probability per reading")
    sensors: tuple[str, ...] = SENSORS  # which sensors' readings may turn non-finite

    def __post_init__(self):
        super().__post_init__()
        unknown = [s for s in self.sensors if s not in SENSORS]
        if unknown or not self.sensors:
            raise SimConfigError(
                f"faults.{self.KIND}.sensors: {list(self.sensors)!r} must name some of {', '.join(SENSORS)}"
            )


@dataclasses.dataclass(frozen=True)
class FtSpike(FaultConfig):
    """Single-sample outliers on the F/T forces (electrical noise, a loose connector)."""

    KIND: typing.ClassVar[str] = "ft_spike"
    trigger: str = "contact"
    start: float = _start(0.0)
    duration: float = _duration(5.0)
    magnitude: float = bounded(30.0, 0.0, 1000.0, "N", "added to one force axis")
    probability: float = bounded(0.02, 0.0, 1.0, "", "per F/T reading (one per 4 ms control period)")


@dataclasses.dataclass(frozen=True)
class ContactPush(FaultConfig):
    """An obstacle pushes the plate while the can is in contact: the reading exceeds the safety limit."""

    KIND: typing.ClassVar[str] = "contact_push"
    trigger: str = "contact"
    start: float = _start(0.5)
    duration: float = _duration(1.0)
    magnitude: float = bounded(40.0, 0.0, 500.0, "N", "the push on the plate")
    direction: tuple[float, float, float] = (0.0, 0.0, -1.0)  # plate frame; normalized, not zero

    def __post_init__(self):
        super().__post_init__()
        norm = math.sqrt(sum(v * v for v in self.direction)) if all(math.isfinite(v) for v in self.direction) else 0.0
        if len(self.direction) != 3 or norm == 0.0:
            raise SimConfigError(f"faults.{self.KIND}.direction: {self.direction!r} must be a finite non-zero 3-vector")


LINK_DIRECTIONS = ("both", "to_robot", "to_controller")


@dataclasses.dataclass(frozen=True)
class LinkFault(FaultConfig):
    """A fault of the EGM link, in one direction or both (see :class:`~mobitasc.io.egm.faults.LinkFaultInjector`)."""

    direction: str = "both"

    def __post_init__(self):
        super().__post_init__()
        if self.direction not in LINK_DIRECTIONS:
            raise SimConfigError(
                f"faults.{self.KIND}.direction: {self.direction!r} is not one of {', '.join(LINK_DIRECTIONS)}"
            )


@dataclasses.dataclass(frozen=True)
class EgmPacketLoss(LinkFault):
    """EGM datagrams lost at random, as on a congested or lossy network."""

    KIND: typing.ClassVar[str] = "egm_packet_loss"
    start: float = _start(0.0)
    duration: float = _duration(MAX_TIME)
    magnitude: float = bounded(0.10, 0.0, 1.0, "", "probability that a datagram is lost")


@dataclasses.dataclass(frozen=True)
class EgmOutage(LinkFault):
    """The link carries nothing for a moment (a switch or cable fault)."""

    KIND: typing.ClassVar[str] = "egm_outage"
    start: float = _start(8.0)  # in the transport of the first can: the arm is moving fast
    duration: float = _duration(0.2)
    magnitude: float = bounded(1.0, 0.0, 1.0, "", "fraction of datagrams lost in the window")
    direction: str = "to_controller"


@dataclasses.dataclass(frozen=True)
class FaultsConfig:
    """One section per fault kind, all off by default."""

    camera_dropout: CameraDropout = CameraDropout()
    camera_late: CameraLate = CameraLate()
    imu_bias_jump: ImuBiasJump = ImuBiasJump()
    encoder_slip: EncoderSlip = EncoderSlip()
    non_finite: NonFinite = NonFinite()
    ft_spike: FtSpike = FtSpike()
    contact_push: ContactPush = ContactPush()
    egm_packet_loss: EgmPacketLoss = EgmPacketLoss()
    egm_outage: EgmOutage = EgmOutage()

    def link(self) -> tuple[str, ...]:
        """The enabled kinds that only the EGM link can carry."""
        return tuple(kind for kind in self.enabled() if kind in LINK_KINDS)

    def enabled(self) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(self) if getattr(self, f.name).enabled)

    def only(self, kind: str) -> FaultsConfig:
        """These settings with ``kind`` switched on and every other kind off."""
        if kind not in FAULT_KINDS:
            raise SimConfigError(f"faults: {kind!r} is not one of {', '.join(FAULT_KINDS)}")
        return FaultsConfig(
            **{
                f.name: dataclasses.replace(getattr(self, f.name), enabled=f.name == kind)
                for f in dataclasses.fields(self)
            }
        )


FAULT_KINDS = tuple(f.name for f in dataclasses.fields(FaultsConfig))
LINK_KINDS = ("egm_packet_loss", "egm_outage")
_NON_FINITE = (math.nan, math.inf, -math.inf)
# The sensor each measurement fault acts on (non_finite: those its config lists).
_SENSOR_OF = {
    "camera_dropout": "camera",
    "camera_late": "camera",
    "imu_bias_jump": "imu",
    "encoder_slip": "wheel",
    "ft_spike": "ft",
}


class FaultInjector:
    """Applies the enabled faults to one episode of a :class:`~mobitasc.sim.world.SimWorld`."""

    def __init__(self, config: FaultsConfig, seed: int):
        self.config = config
        # The stream after the world's six (SeedSequence(seed).spawn(6)): theirs stay untouched.
        self._seed = np.random.SeedSequence(seed, spawn_key=(6,))
        self.active = [getattr(config, kind) for kind in config.enabled() if kind not in LINK_KINDS]
        # A link fault's contact trigger is noted here too: only the world sees the contact.
        self._needs_contact = any(getattr(config, kind).trigger == "contact" for kind in config.enabled())
        self.counts: dict[str, int] = {}

    def reset(self, world) -> None:
        self.rng = np.random.default_rng(self._seed)
        self.contact_time: float | None = None  # first held-can contact with the plate
        self.counts = {fault.KIND: 0 for fault in self.active}
        model = world.model
        self._plate_geoms = np.flatnonzero(model.geom_bodyid == world.scene.plate_body)

    def _window(self, fault: FaultConfig, t: float) -> bool:
        origin = 0.0 if fault.trigger == "time" else self.contact_time
        return origin is not None and origin + fault.start <= t < origin + fault.start + fault.duration

    def apply(self, measurement: Measurement) -> Measurement | None:
        """The measurement as the faults deliver it, or None when a fault loses it."""
        if not self.active:
            return measurement
        t, sensor = measurement.t_capture, measurement.sensor
        for fault in self.active:
            kind = fault.KIND
            if kind == "non_finite":
                if sensor not in fault.sensors:
                    continue
            elif sensor != _SENSOR_OF.get(kind):
                continue
            if not self._window(fault, t):
                continue
            rng = self.rng
            if kind == "camera_dropout":
                if rng.random() >= fault.magnitude:
                    continue
                self.counts[kind] += 1
                return None
            values = measurement.values.copy()
            arrival = measurement.t_arrival
            if kind == "camera_late":
                arrival += fault.magnitude * rng.random()
            elif kind == "imu_bias_jump":
                values += (fault.magnitude, fault.magnitude, fault.gyro)
            elif kind == "encoder_slip":
                values *= 1.0 + fault.magnitude
            elif kind == "non_finite":
                component, pick, hit = rng.integers(len(values)), rng.integers(3), rng.random() < fault.magnitude
                if not hit:
                    continue
                values[component] = _NON_FINITE[pick]
            elif kind == "ft_spike":
                axis, sign, hit = rng.integers(3), rng.choice((-1.0, 1.0)), rng.random() < fault.probability
                if not hit:
                    continue
                values[axis] += sign * fault.magnitude
            self.counts[kind] += 1
            measurement = Measurement(sensor, t, arrival, values)
        return measurement

    def after_period(self, world) -> None:
        """Once per control period (at its end): note the first contact, set the push for the next period."""
        if not self.active and not self._needs_contact:
            return
        if self._needs_contact and self.contact_time is None and world.held_can is not None:
            d = world.data
            pairs = d.contact.geom[: d.ncon]
            can = world.scene.can_geom[world.held_can]
            touching = ((pairs[:, 0] == can) & np.isin(pairs[:, 1], self._plate_geoms)) | (
                (pairs[:, 1] == can) & np.isin(pairs[:, 0], self._plate_geoms)
            )
            if touching.any():
                self.contact_time = world.time
        for fault in self.active:
            if fault.KIND == "contact_push":
                self._push(world, fault)

    def _push(self, world, fault: ContactPush) -> None:
        d, body = world.data, world.scene.plate_body
        if self._window(fault, world.time):
            direction = np.array(fault.direction, float)
            rotation = d.xmat[body].reshape(3, 3)
            d.xfrc_applied[body, :3] = fault.magnitude * rotation @ (direction / np.linalg.norm(direction))
            self.counts[fault.KIND] += 1  # control periods pushed
        else:
            d.xfrc_applied[body, :3] = 0.0
