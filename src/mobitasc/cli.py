"""The ``mobitasc`` command line: ``mobitasc COMMAND [ARGS...]``, also ``python -m mobitasc``.

Each command lives beside the part it drives and parses its own arguments (with tyro, the shared
ones from :mod:`mobitasc.experiments.arguments`); this module only dispatches, importing a
command's module when it is asked for, so that ``mobitasc estimate`` does not pay for loading
MuJoCo. The exit codes are :mod:`mobitasc.experiments.exit_codes`'.
"""

from __future__ import annotations

import importlib
import sys

from mobitasc import __version__

# command -> ("module:function", one-line help). The function takes the remaining argv.
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("mobitasc.experiments.episode:main", "run the pick-and-place scenario in simulation and write its results"),
    "demo": ("mobitasc.experiments.demo:main", "kinematic demo: the arm holds the TCP over the moving plate"),
    "estimate": (
        "mobitasc.experiments.estimate:main",
        "estimate the base pose from a sensor log, a ROS 2 bag or a run's folder",
    ),
    "experiment": ("mobitasc.experiments.estimation:main", "run an experiment (estimation: the paper's Fig. 6)"),
    "campaign": ("mobitasc.experiments.campaign:main", "run many randomized episodes and summarize them"),
    "skill": ("mobitasc.skill.command:main", "check a skill file, or draw its state graph"),
}


EXIT_CODES = (
    "exit codes: 0 done (run: every can placed); 1 the task failed (a can not placed, a safe hold,",
    "a time limit); 2 bad input; 3 the EGM link lost or the robot process died; 130 interrupted (Ctrl-C).",
)


def usage() -> str:
    lines = ["usage: mobitasc [--version] COMMAND [ARGS...]", "", "commands:"]
    lines += [f"  {name:<12} {text}" for name, (_, text) in COMMANDS.items()]
    lines += ["", "'mobitasc COMMAND --help' describes a command's arguments; -v logs more, -q nothing.", *EXIT_CODES]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0
    if argv[0] == "--version":
        print(f"mobitasc {__version__}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"mobitasc: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module_name, function_name = COMMANDS[name][0].split(":")
    try:
        function = getattr(importlib.import_module(module_name), function_name)
        return int(function(rest) or 0)
    except KeyboardInterrupt:  # the commands end their own runs cleanly; this is Ctrl-C outside one
        print(f"mobitasc {name}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
