"""``mobitasc skill check FILE`` and ``mobitasc skill graph FILE [--out PICTURE]``.

``check`` reads the skill and binds it to the scenario's robot, strategy settings and world
knowledge, moving nothing: every mistake is one line naming the file and line, exit code 2.
``graph`` draws its state graph (:mod:`mobitasc.skill.graph`).
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
import typing

import tyro

from mobitasc.errors import MobitascError


@dataclasses.dataclass
class SkillArguments:
    """Check a skill file, or draw its state graph."""

    action: tyro.conf.Positional[typing.Literal["check", "graph"]]
    """check: read and bind it, moving nothing; graph: draw its states and transitions."""
    skill: tyro.conf.Positional[str]
    """A skill file (YAML), or a shipped skill's name (pick_and_place, slide_along_wall)."""
    scenario: pathlib.Path | None = None
    """The scenario whose robot and settings the skill is bound to (check); the shipped default when omitted."""
    set: typing.Annotated[tuple[str, ...], tyro.conf.UseAppendAction] = ()
    """Override a scenario value, key.path=value (repeatable)."""
    out: pathlib.Path | None = None
    """Where graph writes the picture (.png, .svg or .pdf); default SKILL.png in the working directory."""


def main(argv: list[str]) -> int:
    arguments = tyro.cli(SkillArguments, args=argv, prog="mobitasc skill")
    from mobitasc.skill import load_skill

    try:
        spec = load_skill(arguments.skill)
        if arguments.action == "check":
            return _check(spec, arguments)
        out = arguments.out or pathlib.Path(f"{spec.name}.png")
        if out.suffix.lower() not in (".png", ".svg", ".pdf"):
            print(
                f"mobitasc skill: --out {str(out)!r}: the picture's suffix must be .png, .svg or .pdf", file=sys.stderr
            )
            return 2
        from mobitasc.skill.graph import draw

        draw(spec, out)
        print(f"{spec.name}: {len(spec.states)} states -> {out}")
        return 0
    except (MobitascError, OSError) as error:
        print(f"mobitasc skill: {error}", file=sys.stderr)
        return 2


def _check(spec, arguments) -> int:
    from mobitasc.experiments.episode import knowledge_of
    from mobitasc.experiments.scenario import load_scenario
    from mobitasc.robots import load_arrangement
    from mobitasc.skill import Skill

    scenario = load_scenario(arguments.scenario, arguments.set)
    robot = load_arrangement(scenario.sim.arrangement)
    skill = Skill(spec, robot, scenario.strategy, knowledge_of(scenario.sim.scene), scenario.sim.control_period)
    transitions = sum(len(state.transitions) for state in spec.states.values())
    print(
        f"{spec.file}: skill {spec.name}: {len(spec.states)} states, {transitions} transitions, "
        f"tasks {', '.join(spec.tasks)}, {len(skill.places)} items; bound to {scenario.sim.arrangement}: ok"
    )
    return 0
