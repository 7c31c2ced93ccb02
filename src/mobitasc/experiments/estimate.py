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
Rejected measurements are summarized on stderr. Bad input is one line on stderr and exit code 2,
and no OUT.

A log or a bag streams (:func:`stream_states`): each reading is read, fused and its estimate written
before the next is read, so memory stays flat however long the log. Held back are only the readings
that arrive before the first usable camera frame (they give the measured start, pose from the frame
and motion from the readings nearest it; a log without one is held whole) and, under ``oracle``, the whole log (it is reordered by capture time). The filter starts
at the earliest capture time among the readings held back; a later reading captured before that is
rejected as too old. A run's directory is read whole (its tracker replays cycle by cycle).

The estimator's settings are :class:`~mobitasc.estimation.config.EstimatorConfig`'s defaults, the
same as ``mobitasc run``'s and ``mobitasc experiment``'s, or a run's own; ``--config FILE`` replaces
them with a flat file of estimator keys or, from a scenario file (one with an ``estimator`` block
or ``estimator_method``), its block and its method (unless ``--method`` is given).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import pathlib
import shutil
import sys
from collections.abc import Iterable, Iterator
from typing import Annotated

import tyro

from mobitasc.errors import MobitascError
from mobitasc.estimation.config import ConfigError, EstimatorConfig
from mobitasc.estimation.filter import BaseEstimator, BaseState
from mobitasc.estimation.model import PSI
from mobitasc.estimation.offline import estimate_row, log_start
from mobitasc.estimation.oosm import OOSM_METHODS
from mobitasc.estimation.readings import EstimatorStats, usable_reading
from mobitasc.estimation.rerun import SETTINGS_FILE, RunEstimator, reestimate
from mobitasc.experiments import arguments as common
from mobitasc.interface import Measurement
from mobitasc.io.logs.bag_input import BagTopics, iter_bag, read_bag, stamps
from mobitasc.io.logs.estimate_bag import write_estimate_bag
from mobitasc.io.logs.sensor_log import iter_log, write_estimates
from mobitasc.settings_file import read_settings

RUN_BAG = "rosbag"  # a run directory's bag (mobitasc.experiments.episode.BAG)
CYCLES_TOPIC = "/joint_states"  # a run logs one per control cycle, stamped with the cycle's time


@dataclasses.dataclass
class EstimateArgs:
    """Estimate the base pose from a sensor log, a ROS 2 bag or a run's directory."""

    input: Annotated[pathlib.Path, tyro.conf.Positional, tyro.conf.arg(metavar="INPUT")]
    """LOG.csv (sensor,t_capture,t_arrival,a,b,c in arrival order), a ROS 2 bag (directory or .mcap), or RUN_DIR."""
    out: Annotated[pathlib.Path, tyro.conf.arg(metavar="OUT")]
    """EST.csv (t,x,y,psi,vx,vy,wz,sx,sy,spsi) if it ends in .csv, else a new ROS 2 bag with /odom."""
    # A plain string checked here, not a Literal: a wrong name gets the commands' one-line error.
    method: Annotated[str | None, tyro.conf.arg(metavar="{" + ",".join(OOSM_METHODS) + "}", help_behavior_hint="")] = (
        None
    )
    """How late camera frames are fused (oracle: every measurement taken at its capture time); default
    replay, or a run's own (or the --config scenario's estimator_method)."""
    config: Annotated[pathlib.Path | None, tyro.conf.arg(metavar="FILE", help_behavior_hint="")] = None
    """YAML file of estimator keys (mobitasc.estimation.config), or a scenario file whose estimator block
    is taken; default: EstimatorConfig's defaults (those of run and experiment), or a run's own."""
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
    if args.method is not None and args.method not in OOSM_METHODS:
        raise EstimateInputError(f"--method {args.method!r}: not a method; allowed: {', '.join(OOSM_METHODS)}")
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


def _settings(args: EstimateArgs, run: RunEstimator) -> tuple[str, EstimatorConfig]:
    """The method and configuration: the arguments', else the --config scenario's, else the run's (or defaults)."""
    method, config = run.method, run.config
    if args.config is not None:
        document = read_settings(args.config, "estimator config", ConfigError)
        if isinstance(document, dict) and {"estimator", "estimator_method"} & set(document):  # a scenario file
            from mobitasc.experiments.scenario import load_scenario  # the simulator's import, only when needed

            scenario = load_scenario(args.config)
            method, config = scenario.estimator_method, scenario.estimator
        else:
            config = EstimatorConfig.from_yaml(args.config)
    return (method if args.method is None else args.method), config


def stream_states(
    measurements: Iterable[Measurement],
    method: str = "replay",
    config: EstimatorConfig = EstimatorConfig(),
    initial_pose=None,
    stats: EstimatorStats | None = None,
) -> Iterator[BaseState]:
    """:func:`mobitasc.estimation.offline.estimate_states` one estimate at a time, as the readings come.

    The same estimates, from the measured start on the first usable camera frame (else the origin)
    carried to the earliest capture time held back until it arrived (module docstring). ``stats``, if given, receives the
    counters once the readings are exhausted.
    """
    return _stream(measurements, method, config, initial_pose, stats, BaseEstimator.estimate)


def stream_rows(
    measurements: Iterable[Measurement],
    method: str = "replay",
    config: EstimatorConfig = EstimatorConfig(),
    initial_pose=None,
    stats: EstimatorStats | None = None,
) -> Iterator[tuple[float, ...]]:
    """:func:`stream_states` as EST.csv rows (:meth:`BaseEstimator.estimate_row`: no arrays per row)."""
    return _stream(measurements, method, config, initial_pose, stats, BaseEstimator.estimate_row)


def _stream(measurements, method, config, initial_pose, stats, take) -> Iterator:
    """``take(estimator, t)`` after each IMU sample is pushed (:func:`stream_states`)."""
    readings = iter(measurements)
    if method == "oracle":
        readings = iter(sorted(readings, key=lambda m: m.t_capture))  # stable: ties keep the log's order
    ahead = []
    for m in readings:
        ahead.append(m)
        if m.sensor == "camera" and usable_reading(m.values):
            break
    if not ahead:
        return
    start = min(m.t_capture for m in ahead)
    if initial_pose is None:
        estimator = BaseEstimator(config, method, None, start, initial_state=log_start(config, ahead, start))
    else:
        estimator = BaseEstimator(config, method, initial_pose, start)
    at_capture = method == "oracle"
    push = estimator.push
    for m in itertools.chain(ahead, readings):
        push(m)
        if m.sensor == "imu" and estimator.started:
            yield take(estimator, m.t_capture if at_capture else m.t_arrival)
    if stats is not None:
        for field in dataclasses.fields(EstimatorStats):
            setattr(stats, field.name, getattr(estimator.stats, field.name))


class _Counted:
    """An iterable of readings that counts what has been taken from it."""

    def __init__(self, readings: Iterable[Measurement]):
        self.readings, self.count = readings, 0

    def __iter__(self) -> Iterator[Measurement]:
        for reading in self.readings:
            self.count += 1
            yield reading


def _estimates(args: EstimateArgs, stats: EstimatorStats) -> tuple[_Counted, Iterator]:
    """(the readings, the estimates, lazily) for the input: EST.csv rows for a .csv OUT, else
    BaseStates; MobitascError for anything unusable.

    The first estimate is computed here, so that an unreadable input is refused before OUT is made.
    """
    is_run = args.input.is_dir() and (args.input / SETTINGS_FILE).exists()
    _check_arguments(args, is_run)
    run = RunEstimator.load(args.input / SETTINGS_FILE) if is_run else RunEstimator()
    method, config = _settings(args, run)
    as_rows = args.out.suffix == ".csv"
    if is_run:
        bag = args.input / RUN_BAG
        readings = _Counted(read_bag(bag, _topics(args)))
        cycles = stamps(bag, CYCLES_TOPIC)
        settings = dataclasses.replace(run, method=method, config=config)
        states = reestimate(list(readings), cycles, settings, stats)
        estimates = iter([estimate_row(state) for state in states] if as_rows else states)
    else:
        if args.input.is_dir() or args.input.suffix == ".mcap":
            readings = _Counted(iter_bag(args.input, _topics(args)))
        else:
            readings = _Counted(iter_log(args.input))
        stream = stream_rows if as_rows else stream_states
        estimates = stream(readings, method, config, args.initial_pose, stats)
    first = next(estimates, None)
    return readings, (iter(()) if first is None else itertools.chain((first,), estimates))


class FilterFault(RuntimeError):
    """The filter's covariance lost positive variances: the estimates from there on mean nothing."""


def _unsound(estimate) -> bool:
    """Whether an estimate (an EST.csv row or a BaseState) has a negative or NaN variance of x, y or yaw."""
    if isinstance(estimate, BaseState):
        cov = estimate.covariance
        return not (cov[0, 0] >= 0.0 and cov[1, 1] >= 0.0 and cov[PSI, PSI] >= 0.0)
    return math.isnan(estimate[7] + estimate[8] + estimate[9])  # sigmas, NaN for a negative variance


def _write(out: pathlib.Path, estimates: Iterator) -> int:
    """Write the estimates (rows to a .csv, else BaseStates to a bag) as they come; how many. Bad
    input midway removes what was written; a :class:`FilterFault` keeps the estimates before it."""
    count = 0

    def counted():
        nonlocal count
        for estimate in estimates:
            if _unsound(estimate):
                raise FilterFault(
                    f"the filter's covariance has a negative variance at t={estimate[0]:.6f} s; "
                    f"{count} estimates before it written to {str(out)!r}"
                )
            count += 1
            yield estimate

    try:
        if out.suffix == ".csv":
            write_estimates(out, counted())
        else:
            write_estimate_bag(out, counted())
    except FilterFault:
        raise
    except Exception:
        if out.is_dir():  # a bag this command made (an existing --out is refused for a bag)
            shutil.rmtree(out, ignore_errors=True)
        else:
            out.unlink(missing_ok=True)
        raise
    return count


def main(argv: list[str]) -> int:
    args = tyro.cli(EstimateArgs, args=argv, prog="mobitasc estimate", config=common.FLAGS)
    stats = EstimatorStats()
    try:
        readings, states = _estimates(args, stats)
    except MobitascError as error:
        print(f"mobitasc estimate: {error}", file=sys.stderr)
        return 2
    except OSError as error:  # LOG.csv could not be opened
        print(f"mobitasc estimate: input {str(args.input)!r}: {error.strerror or error}", file=sys.stderr)
        return 2
    try:
        count = _write(args.out, states)
    except MobitascError as error:  # a bad row further down the input: nothing is left written
        print(f"mobitasc estimate: {error}", file=sys.stderr)
        return 2
    except FilterFault as error:  # a runtime fault, not the input's: said, not raised
        print(f"mobitasc estimate: {error}", file=sys.stderr)
        return 1
    except OSError as error:
        print(f"mobitasc estimate: --out {str(args.out)!r}: {error.strerror or error}", file=sys.stderr)
        return 2
    if args.quiet:
        return 0
    rejected = {reason: n for reason, n in stats.rejected.items() if n}
    print(
        f"mobitasc estimate: {readings.count} measurements, {count} estimates -> {args.out}; "
        f"accepted {stats.accepted}, rejected {rejected or 'none'}",
        file=sys.stderr,
    )
    return 0
