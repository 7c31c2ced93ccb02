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
from mobitasc.settings_file import StrictLoader, read_settings, yaml_problem
from mobitasc.sim import SimConfig
from mobitasc.strategy.config import StrategyConfig


@dataclasses.dataclass(frozen=True)
class Scenario:
    """Everything an episode needs besides its seed."""

    seed: int = bounded(0, 0, math.inf, "", "episode seed: can sizes, base path, sensor noise and delays", integer=True)
    estimator_method: str = described("replay", f"how late camera frames are fused, one of {', '.join(OOSM_METHODS)}")
    time_limit: float = bounded(120.0, 1.0, 3600.0, "s", "of simulated time before the episode is cut off")
    sim: SimConfig = described(default_factory=SimConfig, doc="the simulated world")
    estimator: EstimatorConfig = described(default_factory=EstimatorConfig, doc="the base-pose estimator")
    strategy: StrategyConfig = described(default_factory=StrategyConfig, doc="the pick-and-place strategy")
    skill: str = described(
        "pick_and_place", "the skill the robot runs: a shipped skill's name, or the path of a skill file (YAML)"
    )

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


def _read_document(path: pathlib.Path) -> typing.Any:
    return read_settings(path, "scenario file", ScenarioError)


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
        if not isinstance(key, str):
            raise ScenarioError(f"{where}{key!r}: unknown key; allowed here: {', '.join(base)}")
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
            if isinstance(node[part], dict):
                _merge(node[part], value, key + ".")
            else:  # a wrong-typed value (a mapping for a number) is named when the field is built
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
        if isinstance(value, float) and value.is_integer():
            return int(value)  # 1e3 or 1.0e7: a whole number, written as YAML writes a float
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
        value = yaml.load(raw, Loader=StrictLoader) if raw.strip() else ""
    except yaml.YAMLError as error:
        raise ScenarioError(f"{key.strip()}: cannot read value {raw!r}: {yaml_problem(error)}") from None
    return key.strip(), value


def load_scenario(
    path: str | pathlib.Path | None = None, overrides: typing.Sequence[str] = (), seed: int | None = None
) -> Scenario:
    """The scenario of a YAML file (the shipped default when None) with ``--set`` overrides."""
    tree = to_dict(Scenario())
    path = default_scenario_path() if path is None else pathlib.Path(path)
    document = _read_document(path)
    document = {} if document is None else document
    if not isinstance(document, dict):
        raise ScenarioError(f"scenario file {str(path)!r}: expected a mapping of sections at the top level")
    try:
        _merge(tree, document)
    except ScenarioError as error:  # an unknown key or a value where a section belongs: in this file
        raise ScenarioError(f"scenario file {str(path)!r}: {error}") from None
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
