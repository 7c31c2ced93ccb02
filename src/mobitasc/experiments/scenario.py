"""Scenario files: one YAML document holding every setting of an episode.

Layers, each overriding the one before: the defaults of the dataclasses below (and of the
simulator's and the estimator's own configurations), the shipped ``default.yaml`` or a user's
file, and ``--set key.path=value`` overrides. A key that does not exist, or a value outside its
allowed range, raises :class:`ScenarioError` naming the key.

Sections: ``sim`` (:class:`mobitasc.sim.SimConfig`), ``estimator``
(:class:`mobitasc.estimation.EstimatorConfig`), ``strategy`` (:class:`StrategyConfig`), and the
top-level keys of :class:`Scenario`. Shortcuts: ``camera.X``, ``imu.X``, ``wheel.X``, ``ft.X``,
``gripper.X``, ``base.X``, ``path``, ``faults.X`` and ``cans.X`` stand for the same keys under ``sim``
(``cans`` under ``sim.scene``), and ``camera.delay`` sets a fixed camera delay (``sim.camera.delay_range``
to [delay, delay]).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import pathlib
import types
import typing

import yaml

from mobitasc.errors import ScenarioError
from mobitasc.estimation import OOSM_METHODS, EstimatorConfig
from mobitasc.sim import SimConfig




def _check(key: str, value: float, low: float, high: float, unit: str = "") -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and low <= value <= high):
        raise ScenarioError(f"{key}: {value!r} is outside the allowed range [{low}, {high}]{unit}")


@dataclasses.dataclass(frozen=True)
class StrategyConfig:
    """The six-state pick-and-place strategy (paper Fig. 5). Forces are the plate's F/T reading
    in the plate frame (N): pressing down on the plate reads negative z."""

    contact_force_z: float = -4.0  # state 3 -> 4 when the z force falls below it, N, [-20, -0.5]
    contact_force_xy: float = 2.0  # states 4 -> 5 and 5 -> 6 when |force| along the search rises this far above its sliding level, N, [0.5, 20]
    hold_force_xy: float = 1.0  # N the can is held against its y neighbour (or the wall) by force while x searches, [0.1, 10]
    sliding_window: float = 0.3  # s at the start of an xy search over which its sliding force level (friction) is averaged, [0.05, 2]
    force_reference_z: float = -5.0  # z force regulated from state 4 on, N, [-20, -0.5]
    search_speed_z: float = 0.01  # m/s, [0.002, 0.1]
    search_speed_xy: float = 0.01  # m/s, [0.002, 0.1]
    search_distance_z: float = 0.15  # m of travel before a z search gives up, [0.005, 0.3]
    search_distance_xy: float = 0.25  # m of travel before an xy search gives up, [0.005, 0.5]
    approach_clearance: float = 0.02  # m the held can's bottom clears the tallest can on the plate while hovering in state 2 (and the cup the tallest can on the stand before the guarded pick), [0.005, 0.2]
    search_clearance: float = 0.008  # m between the held can's bottom and the plate top where state 2 ends and the guarded z search starts, [0.002, 0.1]
    approach_margin: float = 0.01  # m from the walls (beyond the largest can radius) where state 2 ends, [0, 0.2]
    transport_time: float = 2.0  # s for each long move: the return to the stand, the approach above a can there, and the state-2 joint-space move, [0.5, 30]
    approach_speed: float = 0.15  # m/s, mean speed of each state-2 move in f1 (level to above the search start, then down to it), [0.01, 1]
    lift_time: float = 1.0  # s for the vertical lift after the pick and the retract after the release, [0.2, 30]
    impedance_mass: float = 1.0  # M of the position impedances, kg, (0, 100]
    impedance_damping: float = 60.0  # D, N s/m, [0, 1e4]
    impedance_stiffness: float = 900.0  # K, N/m, [0, 1e5]
    # D of the force controllers, N s/m, (0, 1e5]: a velocity error e of the base estimate biases the
    # force by D e (500 gave 0.5 N RMS on the default path, 150 gives 0.2 N).
    force_damping: float = 150.0
    rotation_kp: float = 8.0  # 1/s, PI on the Euler angles, [0, 100]
    rotation_ki: float = 2.0  # 1/s^2, [0, 100]
    elbow_clearance: float = 0.12  # m the elbow keeps above the plate's borders, [0, 0.5]
    force_filter: float = 0.02  # s, time constant of the low-pass on the F/T reading, [0, 1]
    pose_smoothing: float = 0.3  # s over which the controller takes up the estimator's pose corrections, [0, 2]
    pick_speed: float = 0.03  # m/s of the guarded descent onto the can at the stand, [0.002, 0.1]
    posture: tuple[float, ...] = tuple(math.radians(a) for a in (-33.8, -15.5, 68.0, 22.2, -108.9, -24.5, -42.1))  # rad, the arm's preferred posture (null space), 7 joints
    posture_gain: float = 0.5  # 1/s, [0, 10]
    # rad^2/s, [0, 10]: placing, the null space also climbs the arm's manipulability (log det),
    # away from the singular postures the driving base pushes it towards; 0: off. At 0.05, 1000
    # episodes (root seed 0) placed every can in 98.4 % (97.6 % off): 2 cans pulled off in the xy
    # searches (11 off), but 7 unsafe episodes (3 off), the first can's descent touching a wall.
    manipulability_gain: float = 0.0
    # m the lifted can's bottom clears the tallest can on the stand, [0.01, 0.3]: the joint-space
    # transport that follows can dip on its way (at 3 cm, 1 in 100 episodes hit the next can).
    lift_height: float = 0.06
    retract_height: float = 0.05  # m the TCP rises at least after the release (and in a safe hold), [0.01, 0.3]
    state_timeout: float = 15.0  # s, the longest any one state may last, [1, 300]
    safety_force: float = 25.0  # N, any F/T force above it stops the can: retract and hold, [1, 200]
    ft_loss_cycles: int = 5  # control cycles without a finite F/T reading before a safe hold, [1, 1000]
    pose_sigma_limit: float = 0.02  # m, base position uncertainty (1 sigma) above which placing stops: safe hold, [0.001, 1]

    def __post_init__(self):
        _check("strategy.contact_force_z", self.contact_force_z, -20.0, -0.5, " N")
        _check("strategy.contact_force_xy", self.contact_force_xy, 0.5, 20.0, " N")
        _check("strategy.hold_force_xy", self.hold_force_xy, 0.1, 10.0, " N")
        _check("strategy.sliding_window", self.sliding_window, 0.05, 2.0, " s")
        _check("strategy.force_reference_z", self.force_reference_z, -20.0, -0.5, " N")
        _check("strategy.search_speed_z", self.search_speed_z, 0.002, 0.1, " m/s")
        _check("strategy.search_speed_xy", self.search_speed_xy, 0.002, 0.1, " m/s")
        _check("strategy.search_distance_z", self.search_distance_z, 0.005, 0.3, " m")
        _check("strategy.search_distance_xy", self.search_distance_xy, 0.005, 0.5, " m")
        _check("strategy.approach_clearance", self.approach_clearance, 0.005, 0.2, " m")
        _check("strategy.search_clearance", self.search_clearance, 0.002, 0.1, " m")
        _check("strategy.approach_margin", self.approach_margin, 0.0, 0.2, " m")
        _check("strategy.transport_time", self.transport_time, 0.5, 30.0, " s")
        _check("strategy.approach_speed", self.approach_speed, 0.01, 1.0, " m/s")
        _check("strategy.lift_time", self.lift_time, 0.2, 30.0, " s")
        _check("strategy.impedance_mass", self.impedance_mass, 1e-6, 100.0, " kg")
        _check("strategy.impedance_damping", self.impedance_damping, 0.0, 1e4, " N s/m")
        _check("strategy.impedance_stiffness", self.impedance_stiffness, 0.0, 1e5, " N/m")
        _check("strategy.force_damping", self.force_damping, 1e-6, 1e5, " N s/m")
        _check("strategy.rotation_kp", self.rotation_kp, 0.0, 100.0, " 1/s")
        _check("strategy.rotation_ki", self.rotation_ki, 0.0, 100.0, " 1/s^2")
        _check("strategy.elbow_clearance", self.elbow_clearance, 0.0, 0.5, " m")
        _check("strategy.force_filter", self.force_filter, 0.0, 1.0, " s")
        _check("strategy.pose_smoothing", self.pose_smoothing, 0.0, 2.0, " s")
        _check("strategy.pick_speed", self.pick_speed, 0.002, 0.1, " m/s")
        if len(self.posture) != 7 or not all(math.isfinite(v) and abs(v) <= 2 * math.pi for v in self.posture):
            raise ScenarioError(f"strategy.posture: {self.posture!r} must be 7 joint angles within [-2 pi, 2 pi] rad")
        _check("strategy.posture_gain", self.posture_gain, 0.0, 10.0, " 1/s")
        _check("strategy.manipulability_gain", self.manipulability_gain, 0.0, 10.0, " rad^2/s")
        _check("strategy.lift_height", self.lift_height, 0.01, 0.3, " m")
        _check("strategy.retract_height", self.retract_height, 0.01, 0.3, " m")
        _check("strategy.state_timeout", self.state_timeout, 1.0, 300.0, " s")
        _check("strategy.safety_force", self.safety_force, 1.0, 200.0, " N")
        _check("strategy.ft_loss_cycles", self.ft_loss_cycles, 1, 1000, "")
        _check("strategy.pose_sigma_limit", self.pose_sigma_limit, 0.001, 1.0, " m")


@dataclasses.dataclass(frozen=True)
class Scenario:
    """Everything an episode needs besides its seed."""

    seed: int = 0  # episode seed: can sizes, base path, sensor noise and delays
    estimator_method: str = "replay"  # one of mobitasc.estimation.OOSM_METHODS
    time_limit: float = 120.0  # s of simulated time before the episode is cut off, [1, 3600]
    sim: SimConfig = dataclasses.field(default_factory=SimConfig)
    estimator: EstimatorConfig = dataclasses.field(default_factory=EstimatorConfig)
    strategy: StrategyConfig = dataclasses.field(default_factory=StrategyConfig)

    def __post_init__(self):
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ScenarioError(f"seed: {self.seed!r} must be an integer >= 0")
        if self.estimator_method not in OOSM_METHODS:
            raise ScenarioError(f"estimator_method: {self.estimator_method!r} is not one of {', '.join(OOSM_METHODS)}")
        _check("time_limit", self.time_limit, 1.0, 3600.0, " s")


SHORTCUTS = {"camera": "sim.camera", "imu": "sim.imu", "wheel": "sim.wheel", "ft": "sim.ft", "gripper": "sim.gripper",
             "base": "sim.base", "path": "sim.path", "cans": "sim.scene.cans", "faults": "sim.faults"}


def default_scenario_path() -> pathlib.Path:
    return pathlib.Path(str(importlib.resources.files("mobitasc").joinpath("scenarios", "default.yaml")))


def to_dict(value) -> typing.Any:
    """A scenario (or any part of it) as plain YAML-able data."""
    if dataclasses.is_dataclass(value):
        return {f.name: to_dict(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, (tuple, list)):
        return [to_dict(v) for v in value]
    return value


def _expand(key: str, value) -> tuple[str, typing.Any]:
    if key == "camera.delay":
        return "sim.camera.delay_range", [value, value]
    head, _, rest = key.partition(".")
    if head in SHORTCUTS:
        return SHORTCUTS[head] + ("." + rest if rest else ""), value
    return key, value


def _merge(base: dict, update: dict, where: str = "") -> None:
    for key, value in update.items():
        if where == "":
            key, value = _expand(key, value)
            if "." in key:  # a shortcut expanded to a nested key
                _set_path(base, key, value)
                continue
        if key not in base:
            raise ScenarioError(f"{where}{key}: unknown key; allowed here: {', '.join(base)}")
        if isinstance(base[key], dict):
            if not isinstance(value, dict):
                raise ScenarioError(f"{where}{key}: expected a section (mapping), got {value!r}")
            _merge(base[key], value, f"{where}{key}.")
        else:
            base[key] = value


def _set_path(tree: dict, key: str, value) -> None:
    node, parts = tree, key.split(".")
    for depth, part in enumerate(parts):
        where = ".".join(parts[:depth])
        if not isinstance(node, dict) or part not in node:
            allowed = ", ".join(node) if isinstance(node, dict) else "none (not a section)"
            raise ScenarioError(f"{key}: unknown key {part!r}{' under ' + where if where else ''}; allowed: {allowed}")
        if depth == len(parts) - 1:
            if isinstance(node[part], dict) and not isinstance(value, dict):
                raise ScenarioError(f"{key}: is a section; set one of its keys: {', '.join(node[part])}")
            if isinstance(value, dict):
                _merge(node[part], value, key + ".")
            else:
                node[part] = value
        else:
            node = node[part]


def _coerce(value, hint, key: str):
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        hint = next(a for a in args if a is not type(None))
        origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is tuple:
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(f"{key}: expected a list, got {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ScenarioError(f"{key}: expected {len(args)} values, got {len(value)}")
        return tuple(_coerce(v, a, f"{key}[{i}]") for i, (v, a) in enumerate(zip(value, args)))
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(f"{key}: expected a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(f"{key}: expected an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ScenarioError(f"{key}: expected true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ScenarioError(f"{key}: expected a string, got {value!r}")
        return value
    return value


def _build(cls, data: dict, where: str):
    hints = typing.get_type_hints(cls)
    kwargs = {}
    for field in dataclasses.fields(cls):
        if field.name not in data:
            continue
        key = f"{where}{field.name}"
        hint = hints[field.name]
        if dataclasses.is_dataclass(hint):
            kwargs[field.name] = _build(hint, data[field.name], key + ".")
        else:
            kwargs[field.name] = _coerce(data[field.name], hint, key)
    try:
        return cls(**kwargs)
    except ScenarioError:
        raise
    except (ValueError, TypeError) as error:
        raise ScenarioError(_qualified(str(error), where.rstrip("."))) from None


def _qualified(message: str, section: str) -> str:
    """Prefix a component's error (which names its own field) with the scenario path to it."""
    if not section:
        return message
    head, parts = message.split(":")[0], section.split(".")
    for start in range(len(parts)):
        suffix = ".".join(parts[start:])
        if head == suffix or head.startswith(suffix + "."):
            return ".".join(parts[:start] + [message]) if start else message
    return f"{section}.{message}"


def parse_override(text: str) -> tuple[str, typing.Any]:
    """``key.path=value`` with the value read as YAML (numbers, lists, true/false, strings)."""
    key, sep, raw = text.partition("=")
    if not sep or not key.strip():
        raise ScenarioError(f"--set {text!r}: expected key.path=value")
    try:
        value = yaml.safe_load(raw) if raw.strip() else ""
    except yaml.YAMLError as error:
        raise ScenarioError(f"{key.strip()}: cannot read value {raw!r}: {error}") from None
    if isinstance(value, str):
        try:  # YAML 1.1 reads 1e-6 (no dot) as text; a number is meant
            value = float(value)
        except ValueError:
            pass
    return key.strip(), value


def load_scenario(path: str | pathlib.Path | None = None, overrides: typing.Sequence[str] = (), seed: int | None = None) -> Scenario:
    """The scenario of a YAML file (the shipped default when None) with ``--set`` overrides."""
    tree = to_dict(Scenario())
    path = default_scenario_path() if path is None else pathlib.Path(path)
    try:
        document = yaml.safe_load(path.read_text()) or {}
    except OSError as error:
        raise ScenarioError(f"scenario file {str(path)!r}: {error.strerror}") from None
    except yaml.YAMLError as error:
        raise ScenarioError(f"scenario file {str(path)!r}: not valid YAML: {error}") from None
    if not isinstance(document, dict):
        raise ScenarioError(f"scenario file {str(path)!r}: expected a mapping of sections at the top level")
    _merge(tree, document)
    for text in overrides:
        key, value = parse_override(text)
        key, value = _expand(key, value)
        _set_path(tree, key, value)
    if seed is not None:
        tree["seed"] = seed
    return _build(Scenario, tree, "")


def save_scenario(scenario: Scenario, path: pathlib.Path) -> None:
    """Write the effective scenario, so that a run can be repeated from its output folder."""
    path.write_text(yaml.safe_dump(to_dict(scenario), sort_keys=False))
