"""One pick-and-place episode: the strategy against a robot, its log, metrics and figures; the command.

The loop is the same for every robot: :func:`mobitasc.loop.run` (feedback -> estimator tracker ->
:class:`~mobitasc.skill.Skill`, the scenario's skill file -> task controller -> command), its records
logged here. In the simulated world the truth (true forces, the base's true pose, the cans) is read
only for the log and the metrics, never by the strategy: :class:`TruthRecorder` wraps the simulated
robot and keeps it. The robot runs in this process (``link="inproc"``, as fast as it computes) or,
with ``link="egm"``, in a spawned process behind the EGM link in real time (4 ms cycles over
loopback UDP, :mod:`mobitasc.io.egm.process`), which returns its truth when the session ends. Both
go through the one loop and are judged alike. Link faults (``faults.egm_*``) need the EGM link:
an episode that has one enabled runs over it unless told otherwise.

A run with an output directory also logs what the controller saw and estimated as ROS 2 topics in
an MCAP bag (``rosbag/``, :class:`~mobitasc.io.logs.run_log.RunLog`). What the strategy knows of
the stand and the cans (:class:`~mobitasc.strategy.knowledge.WorldKnowledge`) comes from the
scenario's scene settings (:func:`knowledge_of`), not from the simulator.
"""

from __future__ import annotations

import dataclasses
import datetime
import functools
import json
import logging
import pathlib
import time
import typing

import tyro

from mobitasc.errors import RenderError
from mobitasc.estimation.rerun import SETTINGS_FILE, RunEstimator
from mobitasc.estimation.tracker import EstimatorTracker
from mobitasc.experiments import arguments as common
from mobitasc.experiments import exit_codes
from mobitasc.experiments.bag_topics import run_log
from mobitasc.experiments.console import command_console
from mobitasc.experiments.figures import FIGURES as PLOTS
from mobitasc.experiments.metrics import force_metrics, judge_cans
from mobitasc.experiments.progress import Observed, ProgressLine
from mobitasc.experiments.run_page import PAGE, write_run_page
from mobitasc.experiments.run_table import LOG_COLUMNS, ControlLog, log_table
from mobitasc.experiments.scenario import Scenario, ScenarioError, format_scenario, load_scenario, save_scenario
from mobitasc.experiments.sim_truth import TruthRecorder
from mobitasc.experiments.video import VIDEO, VideoRecorder, check_video
from mobitasc.interface import Feedback
from mobitasc.io.egm.faults import LinkFaultInjector
from mobitasc.io.egm.process import EgmRobotProcess
from mobitasc.io.logs.bag import McapLogWriter
from mobitasc.io.logs.output_dir import CsvRowLog, OutputDirError, claim_output_dir, write_atomically
from mobitasc.io.logs.split_bag import is_bag_file
from mobitasc.loop import CycleRecord, run
from mobitasc.robots import load_arrangement
from mobitasc.skill import Skill, SkillError, load_skill
from mobitasc.skill.context import ItemRecord
from mobitasc.strategy.knowledge import WorldKnowledge

log = logging.getLogger(__name__)

LINKS = ("inproc", "egm")
ABORTED = ("crash", "link lost", exit_codes.INTERRUPTED_OUTCOME)  # outcomes of a run that stopped before its end
BAG = "rosbag"  # the MCAP log's directory in the output directory
FIGURES = (*PLOTS, PAGE)  # what plot_episode and write_run_page write
# Everything a run writes into its output directory (and the temporary files of its atomic writes).
OUTPUT_FILES = ("scenario.yaml", SETTINGS_FILE, "metrics.json", "log.csv", *FIGURES, BAG, VIDEO)
EGM_PERIOD = 0.004  # s: EGM's \SampleRate comes in multiples of 4 ms
# Feedback silent for three cycles (two lost in a row and some jitter pass): the robot is stopped.
FEEDBACK_WATCHDOG_CYCLES = 3.25
# s simulated after the last state, before the cans are judged: the last can was released and
# the cup retracted from it (lift_time) before that state began.
SETTLE_TIME = 0.5


def knowledge_of(scene) -> WorldKnowledge:
    """What the controller is told of the stand and the cans: the scene's settings, not its draws."""
    cans, stand = scene.cans, scene.stand
    return WorldKnowledge(
        stand_center=tuple(stand.center),
        stand_top=stand.top,
        can_count=cans.count,
        can_spacing=cans.spacing,
        can_radius_range=tuple(cans.radius_range),
        can_height_range=tuple(cans.height_range),
    )


def default_link(scenario: Scenario) -> str:
    """egm when a link fault is enabled (only that link carries it), else inproc."""
    return "egm" if scenario.sim.faults.link() else "inproc"


def check_link(scenario: Scenario, link: str) -> None:
    """Raise ScenarioError if the episode cannot run over ``link``."""
    if link not in LINKS:
        raise ScenarioError(f"link = {link!r} must be one of {', '.join(LINKS)}")
    if link != "egm" and scenario.sim.faults.link():
        raise ScenarioError(f"sim.faults.{scenario.sim.faults.link()[0]}: a link fault needs the egm link (--link egm)")
    period = scenario.sim.control_period
    if link == "egm" and abs(period / EGM_PERIOD - round(period / EGM_PERIOD)) > 1e-9:
        raise ScenarioError(
            f"sim.control_period = {period} s: the EGM link needs a whole multiple of {EGM_PERIOD} s (\\SampleRate)"
        )


def _unjudged(records: list[ItemRecord]) -> list[dict]:
    """The cans as the controller knows them, when the simulator's truth never came back."""
    return [{"can": record.index, "placed": None, "failure": record.failure} for record in records]


def is_output_file(entry: pathlib.Path) -> bool:
    """Whether an entry of an output directory is one a run wrote (rosbag/: only if all it holds is the bag)."""
    name = entry.name.removesuffix(".tmp")
    if name not in OUTPUT_FILES:
        return False
    if name == BAG:
        return entry.is_dir() and not entry.is_symlink() and all(is_bag_file(entry, e.name) for e in entry.iterdir())
    return entry.is_file()


def claim_output(out: pathlib.Path, force: bool = False) -> None:
    """Raise OutputDirError unless ``out`` is or can be made an empty directory; ``force``: remove a run's files there."""
    claim_output_dir(out, OUTPUT_FILES, is_output_file, force=force)


def run_episode(
    scenario: Scenario,
    out: pathlib.Path | None = None,
    link: str | None = None,
    *,
    force: bool = False,
    stamps: str = "wall",
    observer: ProgressLine | None = None,
    video: bool = False,
) -> dict:
    """Run one pick-and-place episode; write DIR (metrics.json, log.csv, rosbag/, figures) when ``out`` is given.

    ``link`` is where the simulated robot runs: "inproc" (stepped by this loop) or "egm" (a spawned
    process behind the EGM link, in real time); None: :func:`default_link`. An episode that crashes
    or loses its link still writes what it has; its outcome starts with one of ABORTED.

    ``out`` must be a new or empty directory (:func:`claim_output`, OutputDirError before anything
    runs); ``force`` replaces a run's files in one, and nothing else. What is written survives a
    kill at any instant: the bag in closed pieces, log.csv row by row, metrics.json whole or not at all.
    The bag's stamps are ``stamps``: "wall" (the run clock from the wall-clock time at its start) or "run".
    Ctrl-C ends the loop like a crash: what ran is written, then EpisodeInterrupted is raised.
    ``observer`` sees every cycle's record after the log (the progress line).
    ``video``: also ``video.mp4`` (:mod:`mobitasc.experiments.video`; inproc only, RenderError without OpenGL).
    """
    link = default_link(scenario) if link is None else link
    check_link(scenario, link)
    if video:
        check_video(link, out)
    if out is not None:
        claim_output(out, force)
    wall_start = time.perf_counter()
    period = scenario.sim.control_period
    if link == "egm":
        # Spawned first: the robot process builds its world while this one builds the strategy.
        faults = LinkFaultInjector(scenario.sim.faults, scenario.seed) if scenario.sim.faults.link() else None
        robot = EgmRobotProcess(
            functools.partial(TruthRecorder, scenario),
            control_period=period,
            feedback_watchdog=FEEDBACK_WATCHDOG_CYCLES * period,
            faults=faults,
        )
        description = load_arrangement(scenario.sim.arrangement)
    else:
        robot = TruthRecorder(scenario)
        description = robot.world.robot
    try:
        machine = Skill(
            load_skill(scenario.skill), description, scenario.strategy, knowledge_of(scenario.sim.scene), period
        )
        tracker = EstimatorTracker(
            scenario.estimator, scenario.estimator_method, period, scenario.strategy.pose_smoothing
        )
    except BaseException:
        if link == "egm":
            robot.finish()
        raise
    control_log = ControlLog(round(scenario.time_limit / period) + 2, None, period, machine.state_names)
    recorder = VideoRecorder(robot.world, out / VIDEO, control_log) if video else None
    outcome, finished_at, bag = "time limit", None, None

    def until(record: CycleRecord, feedback: Feedback) -> bool:
        nonlocal finished_at
        if record.finished:
            finished_at = feedback.time if finished_at is None else finished_at
            if feedback.time - finished_at >= SETTLE_TIME:
                return True
        return feedback.time >= scenario.time_limit

    try:
        if out is not None:
            save_scenario(scenario, out / "scenario.yaml")
            write_atomically(out / SETTINGS_FILE, RunEstimator.of(tracker).to_yaml())  # for `mobitasc estimate DIR`
            bag = McapLogWriter(out / BAG, time_offset=time.time() if stamps == "wall" else 0.0)
            control_log.bag = run_log(bag, description, scenario.sim, None if link == "egm" else robot)
            control_log.csv = CsvRowLog(out / "log.csv", LOG_COLUMNS)
            control_log.truth = None if link == "egm" else robot.latest
        cycle_log = control_log if recorder is None else recorder
        run(robot, tracker, machine, until, cycle_log if observer is None else Observed(cycle_log, observer))
        outcome = machine.outcome if machine.finished else "time limit"
    except KeyboardInterrupt:
        outcome = exit_codes.INTERRUPTED_OUTCOME
    except Exception as error:  # a crash or a lost link still leaves its log and metrics behind
        if link == "egm" and isinstance(error, (ConnectionError, TimeoutError)):
            log.error("EGM link lost: %s", error)
            outcome = f"link lost: {error}"
        else:
            log.exception("episode crashed")
            outcome = f"crash: {type(error).__name__}: {error}"
    finally:
        if bag is not None:
            bag.close()
        if control_log.csv is not None:
            control_log.csv.close()
        ending = robot.finish() if link == "egm" else None
    extra = {} if recorder is None else {"video": recorder.close()}
    if ending is None:
        truth = robot.result()
    else:
        truth = ending.result
        if ending.error and not outcome.startswith(ABORTED):
            outcome = f"link lost: {ending.error_line}"
        elif ending.error:
            outcome += f" (robot side: {ending.error_line})"
        extra["egm"] = {
            "link": dataclasses.asdict(ending.link_stats),
            "server": ending.server_stats,
            "robot_exitcode": ending.exitcode,
            "robot_error": ending.error,
        }
        server = ending.server_stats or {}
        extra["egm_datagrams_lost"] = {
            key: server.get(key) for key in ("lost_to_controller", "lost_to_robot", "side_lost")
        }
        extra["watchdog_fires"] = ending.link_stats.watchdog_fires
    table = log_table(control_log.rows[: control_log.count], truth, period)
    expect = machine.expectations()
    if truth is None:
        cans = _unjudged(machine.items)
    else:
        cans = judge_cans(truth.final, machine.items, description.plate_inner_size(), expect["placed"])
        for can in cans:
            can.update(force_metrics(table, LOG_COLUMNS, can["can"], expect["force"]))
            record = next(r for r in machine.items if r.index == can["can"])
            can["duration_s"] = None if record.release_time is None else record.release_time - record.start_time
    metrics = {
        "seed": scenario.seed,
        "link": link,
        "outcome": outcome,
        "aborted": outcome.startswith(ABORTED),
        "skill": machine.spec.name,
        "cans_total": len(machine.places),
        "cans_placed": None if truth is None else sum(c["placed"] for c in cans),
        "cans": cans,
        "sim_time_s": truth.sim_time_s if truth is not None else control_log.time,
        "wall_s": time.perf_counter() - wall_start,
        "camera_delay_s": None if truth is None else truth.camera_delay_s,
        "estimator_method": scenario.estimator_method,
        "estimator_rejections": tracker.estimator.stats.total_rejected() if tracker.estimator else None,
        "transitions": machine.transitions,
        "mcap_messages": None if bag is None else dict(bag.counts),
        "mcap_non_finite": None if bag is None else dict(bag.non_finite),  # of those, with a NaN or inf reading
        **({} if truth is None else truth.metrics),
        **extra,
    }
    if ending is not None and ending.server_stats:
        metrics["injected_faults"] = {**metrics.get("injected_faults", {}), **ending.server_stats["lost_by_fault"]}
    metrics["success"] = metrics["cans_placed"] == metrics["cans_total"]
    if out is not None:
        if control_log.csv is not None:
            control_log.csv.replace(table)  # the truth of every cycle, also the EGM robot's
        write_atomically(out / "metrics.json", json.dumps(metrics, indent=2) + "\n")
        measured = None
        if len(table):
            from mobitasc.experiments.figures import plot_episode

            measured = plot_episode(table, LOG_COLUMNS, machine, scenario.strategy, description, out)
        write_run_page(out, measured)
    if outcome.startswith(exit_codes.INTERRUPTED_OUTCOME):
        raise exit_codes.EpisodeInterrupted(metrics)
    return metrics


# --- the command ---------------------------------------------------------------------------


@dataclasses.dataclass
class RunArguments:
    """Run the pick-and-place scenario in the simulated world and write its results."""

    scenario: common.ScenarioFile = None
    seed: common.Seed = None
    """Episode seed."""
    set: common.Overrides = ()
    out: common.OutDir = None
    """Output directory (default runs/run-<time>-seed<N>); it must be new or empty unless --force."""
    force: bool = False
    """Write into a directory that is not empty: a run's own files there are replaced, anything else is kept."""
    skill: typing.Annotated[str | None, tyro.conf.arg(metavar="NAME|FILE", help_behavior_hint="")] = None
    """Skill to run: a shipped skill's name or a skill file (the scenario key skill); default pick_and_place."""
    link: typing.Annotated[
        typing.Literal["inproc", "egm"] | None,
        tyro.conf.arg(metavar="{inproc,egm}", help_behavior_hint="(default: egm with a link fault, else inproc)"),
    ] = None
    """Where the simulated robot runs: in this process, or in a second one behind the EGM link (real time, UDP)."""
    stamps: typing.Literal["wall", "run"] = "wall"
    """The bag's stamps: wall-clock time, or the run's clock (from 0 s)."""
    print_config: bool = False
    """Print the resolved scenario (every key, its value, range and meaning) and exit."""
    video: bool = False
    """Also write video.mp4: the world rendered offscreen at 30 frames per simulated second (inproc link only)."""
    verbose: common.Verbose = False
    quiet: common.Quiet = False


def print_summary(metrics: dict) -> None:
    print(f"{'can':>3} {'placed':>6} {'error mm':>9} {'F rms N':>8} {'F peak N':>9} {'time s':>7}  failure")
    for can in metrics["cans"]:
        error, rms, peak, duration = (
            "-" if can.get(key) is None else f"{can[key]:.{digits}f}"
            for key, digits in (
                ("placement_error_mm", 2),
                ("force_rms_error_n", 2),
                ("peak_force_n", 2),
                ("duration_s", 1),
            )
        )
        print(
            f"{can['can']:>3} {can['placed']!s:>6} {error:>9} {rms:>8} {peak:>9} {duration:>7}  {can['failure'] or ''}"
        )
    placed = "?" if metrics["cans_placed"] is None else metrics["cans_placed"]  # no truth from a lost robot
    print(
        f"placed {placed} of {metrics['cans_total']} cans; outcome: {metrics['outcome']}; "
        f"{metrics['sim_time_s']:.1f} s simulated in {metrics['wall_s']:.1f} s"
    )


def main(argv: list[str] | None = None) -> int:
    arguments = tyro.cli(RunArguments, args=argv, prog="mobitasc run", config=common.FLAGS)
    with command_console("mobitasc run", arguments.verbose, arguments.quiet) as console:
        try:
            overrides = arguments.set + (() if arguments.skill is None else (f"skill={arguments.skill}",))
            scenario = load_scenario(arguments.scenario, overrides, seed=arguments.seed)
            link = default_link(scenario) if arguments.link is None else arguments.link
            check_link(scenario, link)
            skill = load_skill(scenario.skill)
            if arguments.video:
                check_video(link, arguments.out or pathlib.Path("runs"))
        except (ScenarioError, SkillError) as error:
            console.line(str(error))
            return exit_codes.BAD_INPUT
        if arguments.print_config:
            print(format_scenario(scenario), end="")
            return exit_codes.OK
        out = arguments.out or pathlib.Path("runs") / f"run-{datetime.datetime.now():%Y%m%d-%H%M%S}-seed{scenario.seed}"
        items = skill.items({"knowledge": knowledge_of(scenario.sim.scene), "strategy": scenario.strategy})
        progress = ProgressLine(console, scenario.time_limit, len(items))
        console.status(progress.text(0.0))
        try:
            metrics = run_episode(
                scenario,
                out,
                link=link,
                force=arguments.force,
                stamps=arguments.stamps,
                video=arguments.video,
                observer=progress,
            )
        except (OutputDirError, RenderError) as error:  # raised before anything runs
            console.line(str(error))
            return exit_codes.BAD_INPUT
        except exit_codes.EpisodeInterrupted as interrupted:
            metrics = interrupted.metrics
        except KeyboardInterrupt:  # before the loop began, or while the figures were drawn
            console.line(f"interrupted; what was written is in {out}")
            return exit_codes.INTERRUPTED
        console.clear()
        if not arguments.quiet:
            print_summary(metrics)
            print(f"results in {out}")
        return exit_codes.episode_exit_code(metrics)
