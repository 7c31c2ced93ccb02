"""``mobitasc estimate LOG.csv --method METHOD --out EST.csv [--config FILE]``.

Runs the base-pose estimator over a recorded sensor log (see :mod:`mobitasc.io.logs.sensor_log`)
and writes one estimate per IMU sample: the estimate a controller would have had when that sample
arrived. Rejected measurements are summarized on stderr.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys
from typing import Annotated, Literal

import tyro

from mobitasc.estimation.config import ConfigError, EstimatorConfig
from mobitasc.estimation.filter import EstimatorStats, estimate_log
from mobitasc.experiments import arguments as common
from mobitasc.io.logs.sensor_log import LogFormatError, read_log, write_estimates


@dataclasses.dataclass
class EstimateArgs:
    """Estimate the base pose from a recorded sensor log."""

    log: Annotated[pathlib.Path, tyro.conf.Positional, tyro.conf.arg(metavar="LOG.csv")]
    """LOG.csv with header sensor,t_capture,t_arrival,a,b,c, rows in arrival order."""
    out: Annotated[pathlib.Path, tyro.conf.arg(metavar="EST.csv")]
    """Where to write EST.csv (t,x,y,psi,vx,vy,wz,sx,sy,spsi)."""
    method: Literal["replay", "al1", "apply-as-current", "ignore-camera", "oracle"] = "replay"
    """How late camera frames are fused (oracle: every measurement taken at its capture time)."""
    config: Annotated[pathlib.Path | None, tyro.conf.arg(metavar="FILE", help_behavior_hint="")] = None
    """YAML file with estimator noise keys (see mobitasc.estimation.config); defaults otherwise."""
    initial_pose: Annotated[
        tuple[float, float, float] | None, tyro.conf.arg(metavar="X Y PSI", help_behavior_hint="")
    ] = None
    """Initial (x, y, psi) in m and rad at the first capture time; default: the first camera frame."""
    quiet: common.Quiet = False


def _file_problem(what: str, path: pathlib.Path, error: Exception) -> str:
    """One line naming the argument and file that could not be read or written, and why."""
    if isinstance(error, UnicodeDecodeError):
        return f"{what} {str(path)!r}: not UTF-8 text ({error.reason})"
    if isinstance(error, OSError):
        return f"{what} {str(path)!r}: {error.strerror or error}"
    return str(error)  # ConfigError and LogFormatError name the file themselves


def main(argv: list[str]) -> int:
    args = tyro.cli(EstimateArgs, args=argv, prog="mobitasc estimate", config=common.FLAGS)
    try:
        config = EstimatorConfig.from_yaml(args.config) if args.config is not None else EstimatorConfig()
    except (ConfigError, OSError, UnicodeDecodeError) as error:
        print(f"mobitasc estimate: {_file_problem('config', args.config, error)}", file=sys.stderr)
        return 2
    try:
        measurements = read_log(args.log)
    except (LogFormatError, OSError, UnicodeDecodeError) as error:
        print(f"mobitasc estimate: {_file_problem('log', args.log, error)}", file=sys.stderr)
        return 2
    stats = EstimatorStats()
    rows = estimate_log(measurements, args.method, config, initial_pose=args.initial_pose, stats=stats)
    try:
        write_estimates(args.out, rows)
    except OSError as error:
        print(f"mobitasc estimate: {_file_problem('out', args.out, error)}", file=sys.stderr)
        return 2
    if args.quiet:
        return 0
    rejected = {reason: count for reason, count in stats.rejected.items() if count}
    print(
        f"mobitasc estimate: {len(measurements)} measurements, {len(rows)} estimates -> {args.out}; "
        f"accepted {stats.accepted}, rejected {rejected or 'none'}",
        file=sys.stderr,
    )
    return 0
