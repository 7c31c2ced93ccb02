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
from mobitasc.fields import bounded, check_fields, describe, described
from mobitasc.sim import SimConfig


@dataclasses.dataclass(frozen=True)
class StrategyConfig:
    """The six-state pick-and-place strategy (paper Fig. 5). Forces are the plate's F/T reading
    in the plate frame (N): pressing down on the plate reads negative z. Measured effects of the
    values are in docs/results.md."""

    contact_force_z: float = bounded(-4.0, -20.0, -0.5, "N", "state 3 -> 4 when the z force falls below it")
    contact_force_xy: float = bounded(
        2.0,
        0.5,
        20.0,
        "N",
        "states 4 -> 5 and 5 -> 6 when |force| along the search rises this far above its sliding level",
    )
    hold_force_xy: float = bounded(
        1.0, 0.1, 10.0, "N", "the can is held against its y neighbour (or the wall) by force while x searches"
    )
    sliding_window: float = bounded(
        0.3, 0.05, 2.0, "s", "at the start of an xy search, over which its sliding force level (friction) is averaged"
    )
    force_reference_z: float = bounded(-5.0, -20.0, -0.5, "N", "z force regulated from state 4 on")
    search_speed_z: float = bounded(0.01, 0.002, 0.1, "m/s", "speed of the guarded z search")
    search_speed_xy: float = bounded(0.01, 0.002, 0.1, "m/s", "speed of the guarded x and y searches")
    search_distance_z: float = bounded(0.15, 0.005, 0.3, "m", "travel before a z search gives up")
    search_distance_xy: float = bounded(0.25, 0.005, 0.5, "m", "travel before an xy search gives up")
    approach_clearance: float = bounded(
        0.02,
        0.005,
        0.2,
        "m",
        "the held can's bottom clears the tallest can on the plate while hovering in state 2 (and the cup the tallest can on the stand before the guarded pick)",
    )
    search_clearance: float = bounded(
        0.008,
        0.002,
        0.1,
        "m",
        "between the held can's bottom and the plate top where state 2 ends and the guarded z search starts",
    )
    approach_margin: float = bounded(
        0.01, 0.0, 0.2, "m", "from the walls (beyond the largest can radius) where state 2 ends"
    )
    transport_time: float = bounded(
        2.0,
        0.5,
        30.0,
        "s",
        "each long move: the return to the stand, the approach above a can there, the state-2 joint-space move",
    )
    approach_speed: float = bounded(
        0.15,
        0.01,
        1.0,
        "m/s",
        "mean speed of each state-2 move in f1 (level to above the search start, then down to it)",
    )
    lift_time: float = bounded(
        1.0, 0.2, 30.0, "s", "the vertical lift after the pick and the retract after the release"
    )
    impedance_mass: float = bounded(1.0, 0.0, 100.0, "kg", "M of the position impedances", low_open=True)
    impedance_damping: float = bounded(60.0, 0.0, 1e4, "N s/m", "D of the position impedances")
    impedance_stiffness: float = bounded(900.0, 0.0, 1e5, "N/m", "K of the position impedances")
    force_damping: float = bounded(
        150.0,
        0.0,
        1e5,
        "N s/m",
        "D of the force controllers: a velocity error e of the base estimate biases the force by D e",
        low_open=True,
    )
    rotation_kp: float = bounded(8.0, 0.0, 100.0, "1/s", "PI on the Euler angles, proportional gain")
    rotation_ki: float = bounded(2.0, 0.0, 100.0, "1/s^2", "PI on the Euler angles, integral gain")
    elbow_clearance: float = bounded(
        0.12, 0.0, 0.5, "m", "the elbow keeps this far above the plate's borders (null space)"
    )
    force_filter: float = bounded(0.02, 0.0, 1.0, "s", "time constant of the low-pass on the F/T reading")
    pose_smoothing: float = bounded(
        0.3, 0.0, 2.0, "s", "over which the controller takes up the estimator's pose corrections"
    )
    pick_speed: float = bounded(0.03, 0.002, 0.1, "m/s", "speed of the guarded descent onto the can at the stand")
    posture: tuple[float, ...] = bounded(
        tuple(math.radians(a) for a in (-33.8, -15.5, 68.0, 22.2, -108.9, -24.5, -42.1)),
        -2 * math.pi,
        2 * math.pi,
        "rad",
        "the arm's preferred posture (null space), 7 joints",
    )
    posture_gain: float = bounded(0.5, 0.0, 10.0, "1/s", "pull towards the preferred posture")
    manipulability_gain: float = bounded(
        0.0,
        0.0,
        10.0,
        "rad^2/s",
        "placing, the null space also climbs the arm's manipulability (log det), away from singular postures; 0: off",
    )
    lift_height: float = bounded(
        0.06,
        0.01,
        0.3,
        "m",
        "the lifted can's bottom clears the tallest can on the stand (the transport that follows can dip)",
    )
    retract_height: float = bounded(
        0.05, 0.01, 0.3, "m", "the TCP rises at least this after the release (and in a safe hold)"
    )
    state_timeout: float = bounded(15.0, 1.0, 300.0, "s", "the longest any one state may last")
    safety_force: float = bounded(25.0, 1.0, 200.0, "N", "any F/T force above it stops the can: retract and hold")
    ft_loss_cycles: int = bounded(
        5, 1, 1000, "cycles", "control cycles without a finite F/T reading before a safe hold", integer=True
    )
    pose_sigma_limit: float = bounded(
        0.02, 0.001, 1.0, "m", "base position uncertainty (1 sigma) above which placing stops: safe hold"
    )

    def __post_init__(self):
        check_fields(self, "strategy", ScenarioError)
        if len(self.posture) != 7:
            raise ScenarioError(f"strategy.posture: {self.posture!r} must be 7 joint angles within [-2 pi, 2 pi] rad")


@dataclasses.dataclass(frozen=True)
class Scenario:
    """Everything an episode needs besides its seed."""

    seed: int = bounded(0, 0, math.inf, "", "episode seed: can sizes, base path, sensor noise and delays", integer=True)
    estimator_method: str = described("replay", f"how late camera frames are fused, one of {', '.join(OOSM_METHODS)}")
    time_limit: float = bounded(120.0, 1.0, 3600.0, "s", "of simulated time before the episode is cut off")
    sim: SimConfig = described(default_factory=SimConfig, doc="the simulated world")
    estimator: EstimatorConfig = described(default_factory=EstimatorConfig, doc="the base-pose estimator")
    strategy: StrategyConfig = described(default_factory=StrategyConfig, doc="the pick-and-place strategy")

    def __post_init__(self):
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ScenarioError(f"seed: {self.seed!r} must be an integer >= 0")
        check_fields(self, "", ScenarioError)
        if self.estimator_method not in OOSM_METHODS:
            raise ScenarioError(f"estimator_method: {self.estimator_method!r} is not one of {', '.join(OOSM_METHODS)}")


SHORTCUTS = {
    "camera": "sim.camera",
    "imu": "sim.imu",
    "wheel": "sim.wheel",
    "ft": "sim.ft",
    "gripper": "sim.gripper",
    "base": "sim.base",
    "path": "sim.path",
    "cans": "sim.scene.cans",
    "faults": "sim.faults",
}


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


def load_scenario(
    path: str | pathlib.Path | None = None, overrides: typing.Sequence[str] = (), seed: int | None = None
) -> Scenario:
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


def format_scenario(scenario: Scenario) -> str:
    """Every key of the resolved scenario with its value, allowed range and meaning, as YAML
    (the notes as comments): what ``mobitasc run --print-config`` prints."""
    lines = []
    for key, value, notes in describe(scenario):
        text = yaml.safe_dump({key: to_dict(value)}, default_flow_style=True, width=10**6).strip()[1:-1]
        lines.append(f"{text}  # {notes}" if notes else text)
    return "\n".join(lines) + "\n"
