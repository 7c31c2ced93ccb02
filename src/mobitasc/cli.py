"""The ``mobitasc`` command line: ``mobitasc COMMAND [ARGS...]``.

Each command lives beside the part it drives and parses its own arguments (with tyro); this
module only dispatches, importing a command's module when it is asked for, so that
``mobitasc estimate`` does not pay for loading MuJoCo.
"""

from __future__ import annotations

import importlib
import sys

# command -> ("module:function", one-line help). The function takes the remaining argv.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("mobitasc.experiments.episode:main", "run the pick-and-place scenario in simulation and write its results"),
    "demo": ("mobitasc.experiments.demo:main", "kinematic demo: the arm holds the TCP over the moving plate"),
    "estimate": ("mobitasc.experiments.estimate:main", "estimate the base pose from a recorded sensor log"),
    "experiment": ("mobitasc.experiments.estimation:main", "run an experiment (estimation: the paper's Fig. 6)"),
    "campaign": ("mobitasc.experiments.campaign:main", "run many randomized episodes and summarize them"),
    "skill": ("mobitasc.skill.command:main", "check a skill file, or draw its state graph"),
    "view": ("mobitasc.experiments.view:main", "replay a run's folder in 3D in the browser (the replay extra)"),
}


def usage() -> str:
    lines = ["usage: mobitasc COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<12} {text}" for name, (_, text) in COMMANDS.items()]
    lines += ["", "'mobitasc COMMAND --help' describes a command's arguments."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"mobitasc: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module_name, function_name = COMMANDS[name][0].split(":")
    function = getattr(importlib.import_module(module_name), function_name)
    return int(function(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
