"""The arguments the commands share, spelled and described once, so that they read the same in each.

``SCENARIO.yaml`` is positional wherever a command takes a scenario; ``--set KEY.PATH=VALUE`` is
repeated for several overrides; ``-v`` and ``-q`` set what the command logs
(:func:`~mobitasc.experiments.console.command_console`). ``FLAGS`` is the tyro configuration of
every command: a boolean is one flag (``--force``, ``--no-progress``), not a pair.
"""

from __future__ import annotations

import pathlib
from typing import Annotated

import tyro

FLAGS = (tyro.conf.FlagCreatePairsOff,)

ScenarioFile = Annotated[
    pathlib.Path | None,
    tyro.conf.Positional,
    tyro.conf.arg(
        metavar="[SCENARIO.yaml]",
        help="Scenario file (YAML).",
        help_behavior_hint="(default: the shipped default.yaml)",
    ),
]
Overrides = Annotated[
    tuple[str, ...],
    tyro.conf.UseAppendAction,
    tyro.conf.arg(
        name="set",
        metavar="KEY.PATH=VALUE",
        help="Override a scenario value, e.g. --set camera.delay=0.3; mobitasc run --print-config lists the keys.",
    ),
]
Seed = Annotated[int | None, tyro.conf.arg(metavar="N", help_behavior_hint="(default: the scenario's)")]
SeedOf0 = Annotated[int, tyro.conf.arg(metavar="N")]  # a command whose seed does not come from a scenario
OutDir = Annotated[pathlib.Path | None, tyro.conf.arg(metavar="DIR", help_behavior_hint="")]  # each says its default
Verbose = Annotated[
    bool,
    tyro.conf.arg(
        aliases=("-v",), help="Also log the info lines (mobitasc run: the state transitions).", help_behavior_hint=""
    ),
]
Quiet = Annotated[
    bool,
    tyro.conf.arg(
        aliases=("-q",), help="Print nothing but errors; the exit code tells how it went.", help_behavior_hint=""
    ),
]
