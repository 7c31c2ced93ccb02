"""``mobitasc estimate INPUT --out OUT [--method METHOD] [--config FILE] [--initial-pose X Y PSI] [--*-topic T]``.

Runs the base-pose estimator over recorded data. INPUT is one of

* a sensor log, LOG.csv (:mod:`mobitasc.io.logs.sensor_log`);
* a ROS 2 bag, a rosbag2 directory or one ``.mcap`` file (:mod:`mobitasc.io.logs.bag_input`; the
  topics chosen with ``--imu-topic``, ``--wheel-topic``, ``--camera-topic``);
* a run's directory (``mobitasc run``'s, holding ``estimator.yaml`` and ``rosbag/``): the run's
  estimator over its recorded readings and control cycles (:mod:`mobitasc.estimation.rerun`),
  which reproduces the run's own ``/odom``.

From a log or a bag it writes one estimate per IMU sample, the estimate a controller would have had
when that sample arrived; from a run, one per refresh of the run's tracker. OUT ending in ``.csv``
gets EST.csv, any other OUT is made a new ROS 2 bag with ``/odom`` (:mod:`mobitasc.io.logs.estimate_bag`).
Rejected measurements are summarized on stderr. Bad input is one line on stderr and exit code 2.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib
import sys
from typing import Annotated, Literal

import tyro

from mobitasc.errors import MobitascError
from mobitasc.estimation.config import EstimatorConfig
from mobitasc.estimation.filter import EstimatorStats, estimate_row, estimate_states
from mobitasc.estimation.rerun import SETTINGS_FILE, RunEstimator, reestimate
from mobitasc.experiments import arguments as common
from mobitasc.io.logs.bag_input import BagTopics, read_bag, stamps
from mobitasc.io.logs.estimate_bag import write_estimate_bag
from mobitasc.io.logs.sensor_log import read_log, write_estimates

RUN_BAG = "rosbag"  # a run directory's bag (mobitasc.experiments.episode.BAG)
CYCLES_TOPIC = "/joint_states"  # a run logs one per control cycle, stamped with the cycle's time


@dataclasses.dataclass
class EstimateArgs:
    """Estimate the base pose from a sensor log, a ROS 2 bag or a run's directory."""

    input: Annotated[pathlib.Path, tyro.conf.Positional, tyro.conf.arg(metavar="INPUT")]
    """LOG.csv (sensor,t_capture,t_arrival,a,b,c in arrival order), a ROS 2 bag (directory or .mcap), or RUN_DIR."""
    out: Annotated[pathlib.Path, tyro.conf.arg(metavar="OUT")]
    """EST.csv (t,x,y,psi,vx,vy,wz,sx,sy,spsi) if it ends in .csv, else a new ROS 2 bag with /odom."""
    method: Annotated[
        Literal["replay", "al1", "apply-as-current", "ignore-camera", "oracle"] | None,
        tyro.conf.arg(metavar="{replay,al1,apply-as-current,ignore-camera,oracle}", help_behavior_hint=""),
    ] = None
    """How late camera frames are fused (oracle: every measurement taken at its capture time); default
    replay, or a run's own."""
    config: Annotated[pathlib.Path | None, tyro.conf.arg(metavar="FILE", help_behavior_hint="")] = None
    """YAML file with estimator noise keys (see mobitasc.estimation.config); default: the defaults, or a run's own."""
    initial_pose: Annotated[
        tuple[float, float, float] | None, tyro.conf.arg(metavar="X Y PSI", help_behavior_hint="")
    ] = None
    """Initial (x, y, psi) in m and rad at the first capture time; default: the first camera frame."""
    imu_topic: Annotated[str | None, tyro.conf.arg(metavar="TOPIC", help_behavior_hint="")] = None
    """A bag's IMU topic (sensor_msgs/Imu); default /imu."""
    wheel_topic: Annotated[str | None, tyro.conf.arg(metavar="TOPIC", help_behavior_hint="")] = None
    """A bag's wheel odometry (nav_msgs/Odometry or geometry_msgs/TwistStamped); default /wheel, if there."""
    camera_topic: Annotated[str | None, tyro.conf.arg(metavar="TOPIC", help_behavior_hint="")] = None
    """A bag's camera pose (geometry_msgs/PoseStamped or PoseWithCovarianceStamped); default /camera, if there."""
    quiet: common.Quiet = False


class EstimateInputError(MobitascError, ValueError):
    """An argument of ``mobitasc estimate`` that cannot be used; the message names it."""


def _check_arguments(args: EstimateArgs, is_run: bool) -> None:
    if args.initial_pose is not None:
        if not all(math.isfinite(v) for v in args.initial_pose):
            raise EstimateInputError(
                f"--initial-pose: must be three finite numbers (x m, y m, psi rad), got {' '.join(map(str, args.initial_pose))}"
            )
        if is_run:
            raise EstimateInputError(
                "--initial-pose: not with a run directory, whose tracker starts on its first camera frame"
            )
    if args.out.is_dir():
        raise EstimateInputError(
            f"--out {str(args.out)!r}: is a directory; give a file ending in .csv (EST.csv) or a new path (an /odom bag)"
        )
    if args.out.suffix != ".csv" and args.out.exists():
        raise EstimateInputError(
            f"--out {str(args.out)!r}: exists; an /odom bag needs a new path (or give a .csv file)"
        )


def _topics(args: EstimateArgs) -> BagTopics:
    given = {sensor: getattr(args, f"{sensor}_topic") for sensor in ("imu", "wheel", "camera")}
    chosen = {sensor: topic for sensor, topic in given.items() if topic is not None}
    return BagTopics(**chosen, required=tuple(chosen))


def _estimates(args: EstimateArgs, stats: EstimatorStats) -> tuple[int, list]:
    """(measurements read, estimates) for the input; MobitascError for anything unusable."""
    is_run = args.input.is_dir() and (args.input / SETTINGS_FILE).exists()
    _check_arguments(args, is_run)
    run = RunEstimator.load(args.input / SETTINGS_FILE) if is_run else RunEstimator()
    config = EstimatorConfig.from_yaml(args.config) if args.config is not None else run.config
    method = run.method if args.method is None else args.method.replace("-", "_")
    if is_run:
        bag = args.input / RUN_BAG
        measurements = read_bag(bag, _topics(args))
        cycles = stamps(bag, CYCLES_TOPIC)
        settings = dataclasses.replace(run, method=method, config=config)
        return len(measurements), reestimate(measurements, cycles, settings, stats)
    if args.input.is_dir() or args.input.suffix == ".mcap":
        measurements = read_bag(args.input, _topics(args))
    else:
        measurements = read_log(args.input)
    return len(measurements), estimate_states(measurements, method, config, args.initial_pose, stats=stats)


def main(argv: list[str]) -> int:
    args = tyro.cli(EstimateArgs, args=argv, prog="mobitasc estimate", config=common.FLAGS)
    stats = EstimatorStats()
    try:
        count, states = _estimates(args, stats)
    except MobitascError as error:
        print(f"mobitasc estimate: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # LOG.csv could not be opened
        print(f"mobitasc estimate: input {str(args.input)!r}: {error.strerror or error}", file=sys.stderr)
        return 2
    try:
        if args.out.suffix == ".csv":
            write_estimates(args.out, [estimate_row(state) for state in states])
        else:
            write_estimate_bag(args.out, states)
    except OSError as error:
        print(f"mobitasc estimate: --out {str(args.out)!r}: {error.strerror or error}", file=sys.stderr)
        return 2
    if args.quiet:
        return 0
    rejected = {reason: count for reason, count in stats.rejected.items() if count}
    print(
        f"mobitasc estimate: {count} measurements, {len(states)} estimates -> {args.out}; "
        f"accepted {stats.accepted}, rejected {rejected or 'none'}",
        file=sys.stderr,
    )
    return 0
