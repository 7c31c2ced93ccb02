"""The paper's estimation experiment (Sec. V-A, Fig. 6): hold the TCP at the plate corner while the base drives.

The arm is fixed in the world and the plate rides on the base, which shuttles back and forth on a
straight line at constant speed with smooth turnarounds (``sim.path: shuttle``). The controller
holds the TCP's x, y and z in the plate-corner frame f1 with impedances and its orientation with PI
rows, seeing the base only through the estimator (pose and rate as uncertainty coordinates). Given
a near-ideal controller, what moves the TCP off the corner is the estimation error, so the true
TCP-to-corner error (from the world's truth, used for the metrics only) measures the estimator.

One episode per OOSM method, on the same seed: the same base path and the same sensor draws (the
world replays them on every reset), and a row ``oracle``: replay with the camera's delay set to zero,
the reference. The error is scored over the cruises, where the base moves at constant velocity:
there a delay-aware method should hold the corner, while fusing the late camera frame as if it were
current leaves an offset of about speed x delay. The estimator's settings are the scenario's
(:class:`~mobitasc.estimation.config.EstimatorConfig`'s defaults unless a scenario or ``--set
estimator.KEY=V`` changes them), as for ``mobitasc run``.

Part of the error is no filter's: the camera's calibration offset, drawn once per episode
(``sim.camera.position_bias``, ``yaw_bias``), biases every frame alike, so the estimate converges
to the true pose plus the offset, and the TCP follows. Read from the world's truth (for the metric
only), :func:`calibration_error` says where the corner then appears in f1 (``offset_x``,
``offset_y``); ``rms_error_calibrated_mm`` is the rms of the error less that.

    mobitasc experiment estimation [--seed N] [--set key.path=value ...] [--out DIR]

writes DIR/metrics.json (``rms_error_mm`` and ``rms_error_calibrated_mm`` per method), DIR/log.csv
(one row per method and sample), DIR/estimation.png (the Fig. 6 panels) and DIR/scenario.yaml (the
effective settings).
"""

from __future__ import annotations

import csv
import dataclasses
import datetime
import json
import math
import pathlib
import sys

import numpy as np
import tyro

from mobitasc import loop
from mobitasc.estimation import OOSM_METHODS
from mobitasc.estimation.tracker import EstimatorTracker
from mobitasc.experiments import arguments as common
from mobitasc.experiments import exit_codes
from mobitasc.experiments.console import command_console
from mobitasc.experiments.scenario import (
    Scenario,
    ScenarioError,
    load_scenario,
    save_scenario,
)
from mobitasc.interface import Feedback
from mobitasc.sim import SimRobot
from mobitasc.sim.paths import ShuttlePath
from mobitasc.strategy.hold import HoldTask
from mobitasc.task import ImpedanceConstraint, PIConstraint, TaskController
from mobitasc.task.presets import shelf_corner_task

# oracle: replay with the camera's delay set to zero (the same frames, captured and noised alike,
# arriving at once), the reference no delay-aware method can beat.
METHODS = ("replay", "al1", "apply_as_current", "ignore_camera", "oracle")

# A pose with the TCP above the plate corner, tool pointing down (the kinematic demo's start).
ARM_HOME_DEG = (-33.8, -15.5, 68.0, 22.2, -108.9, -24.5, -42.1)

# What this experiment puts on top of the scenario file, before the user's --set (which wins): the
# path and the camera. The estimator keeps the scenario's settings (EstimatorConfig's defaults, as
# for mobitasc run and mobitasc estimate); a scenario's estimator block or --set estimator.KEY=V
# changes them.
SCENARIO_DEFAULTS = (
    "path=shuttle",
    # The camera: 3 Hz, 200 ms processing delay.
    "camera.rate=3.0",
    "camera.delay=0.2",
    f"sim.arm_home=[{', '.join(f'{math.radians(a):.9f}' for a in ARM_HOME_DEG)}]",
)


@dataclasses.dataclass
class EstimationArgs:
    """The estimation experiment (paper Fig. 6): TCP-to-corner error per estimator method."""

    scenario: common.ScenarioFile = None
    seed: common.SeedOf0 = 0
    """Episode seed: the same base path and sensor noise for every method."""
    set: common.Overrides = ()
    out: common.OutDir = None
    """Output directory (default runs/estimation-<time>)."""
    duration: float = 24.0
    """Simulated time per method, s."""
    methods: tuple[str, ...] = METHODS
    """Estimator methods to run (of replay, al1, apply_as_current, ignore_camera, oracle)."""
    hold: tuple[float, float, float] = (0.0, 0.0, 0.12)
    """TCP position held in the plate-corner frame f1, m: over the corner, 12 cm above it."""
    log_every: int = 5
    """Control cycles between logged samples (5: 50 Hz at the 4 ms cycle)."""
    verbose: common.Verbose = False
    quiet: common.Quiet = False

    def check(self) -> None:
        """ScenarioError for a bad argument (called by :func:`run`, so that it is one line, exit code 2)."""
        if not (math.isfinite(self.duration) and 1.0 <= self.duration <= 600.0):
            raise ScenarioError(f"duration: {self.duration!r} must be in [1, 600] s")
        if not self.methods or len(set(self.methods)) != len(self.methods):
            raise ScenarioError(f"methods: {self.methods!r} must name each method once")
        for method in self.methods:
            if method not in OOSM_METHODS:
                raise ScenarioError(f"methods: {method!r} is not one of {', '.join(OOSM_METHODS)}")
        if not all(math.isfinite(v) for v in self.hold) or not 0.03 <= self.hold[2] <= 0.3:
            raise ScenarioError(f"hold: {self.hold!r} must be finite with z in [0.03, 0.3] m (clear of the plate)")
        if not 1 <= self.log_every <= 250:
            raise ScenarioError(f"log_every: {self.log_every!r} must be in [1, 250] cycles")


# Columns of one method's sample table (and of log.csv after the method's name).
# offset_x, offset_y: the share of err_x, err_y that the camera's calibration offset explains (module docstring).
COLUMNS = (
    "t", "cruising", "err_x", "err_y", "err_z",
    "est_x", "est_y", "est_yaw", "est_vx", "est_vy",
    "true_x", "true_y", "true_yaw", "true_vx", "true_vy", "offset_x", "offset_y",
)  # fmt: skip
_T, _CRUISE, _EX, _EY, _EZ, _PX, _PY, _PYAW, _VX, _VY, _TX, _TY, _TYAW, _TVX, _TVY, _OX, _OY = range(len(COLUMNS))


@dataclasses.dataclass
class MethodRun:
    method: str
    rows: np.ndarray  # (n, len(COLUMNS))
    stats: dict
    camera_delay: float
    estimator_start: float  # s, when the first camera frame arrived and the estimator began
    camera_offset: np.ndarray  # the episode's calibration offset (x m, y m, yaw rad), from the world's truth


def _controller(spec, scenario: Scenario, hold) -> TaskController:
    """Impedances on x, y, z at the hold point and PI on the angles, with the strategy's gains."""
    controller = TaskController(spec)
    s = scenario.strategy
    reference = (*hold, 0.0, 0.0, math.pi)  # ZYX angles: tool axis pointing down onto the plate
    for name, value in zip(spec.outputs, reference):
        if name in ("x", "y", "z"):
            constraint = ImpedanceConstraint(
                M=s.impedance_mass, D=s.impedance_damping, K=s.impedance_stiffness, reference=value
            )
        else:
            constraint = PIConstraint(kp=s.rotation_kp, ki=s.rotation_ki, reference=value)
        controller.constraints.set(name, constraint)
    return controller


class _Samples:
    """Every ``log_every``-th cycle as a COLUMNS row: the estimate the cycle acted on, and the truth at
    the instant it is for (the feedback's time: sampled before the world steps). A CycleLog."""

    def __init__(self, world, tracker: EstimatorTracker, hold: np.ndarray, cycles: int, log_every: int):
        self.world, self.tracker, self.hold, self.log_every = world, tracker, hold, log_every
        self.rows = np.full((cycles // log_every + 1, len(COLUMNS)), np.nan)
        self.cycles, self.n = 0, 0

    def feedback(self, feedback: Feedback) -> None:
        if self.cycles % self.log_every:
            return
        truth = self.world.truth()
        corner = truth.plate_corner
        row = self.rows[self.n]
        row[_T] = feedback.time
        row[_CRUISE] = float(self.world.path.cruising(feedback.time))
        row[_EX : _EZ + 1] = corner[:3, :3].T @ (truth.tcp[:3, 3] - corner[:3, 3]) - self.hold
        row[_TX : _TYAW + 1] = truth.base_pose
        row[_TVX : _TVY + 1] = truth.base_velocity[:2]
        row[_OX : _OY + 1] = calibration_error(self.world.camera.bias, truth.base_pose, corner)[:2]

    def cycle(self, record: loop.CycleRecord, feedback: Feedback) -> None:
        if self.cycles % self.log_every == 0:
            if self.tracker.started:
                row = self.rows[self.n]
                row[_PX : _PYAW + 1] = record.chi_u
                row[_VX : _VY + 1] = record.chi_u_dot[:2]
            self.n += 1
        self.cycles += 1


def calibration_error(offset: np.ndarray, base_pose: np.ndarray, corner: np.ndarray) -> np.ndarray:
    """Where the plate corner (pose ``corner``, 4x4) appears in f1, m, to a base estimate that is the
    true ``base_pose`` plus the camera's ``offset`` (x, y, yaw): the error it makes the TCP hold."""
    lever = corner[:2, 3] - base_pose[:2]  # base origin to corner, world frame
    c, s = math.cos(offset[2]), math.sin(offset[2])
    shift = offset[:2] + np.array(((c, -s), (s, c))) @ lever - lever
    return corner[:3, :3].T @ np.array((shift[0], shift[1], 0.0))


def run_method(scenario: Scenario, method: str, args: EstimationArgs) -> MethodRun:
    """One episode with the given estimator method; the truth is read for the log only."""
    sim = dataclasses.replace(scenario.sim, record=False)
    if method == "oracle":  # the same draws; every frame arrives as it is captured
        sim = dataclasses.replace(sim, camera=dataclasses.replace(sim.camera, delay_range=(0.0, 0.0)))
    robot = SimRobot(sim, seed=scenario.seed)
    world = robot.world
    controller = _controller(shelf_corner_task(world.robot), scenario, args.hold)
    dt = robot.control_period
    cycles = round(args.duration / dt)
    # The estimate at every cycle, unsmoothed; the first camera frame gives the initial pose (at its
    # capture time) for every method alike: even ignore_camera needs one absolute fix to dead-reckon
    # from. The readings captured after that frame but arrived before it are fused too.
    tracker = EstimatorTracker(scenario.estimator, method, dt, pose_smoothing=0.0, period=0.0, catch_up=True)
    samples = _Samples(world, tracker, np.asarray(args.hold), cycles, args.log_every)
    loop.run(robot, tracker, HoldTask(controller), lambda record, feedback: samples.cycles == cycles, samples)
    robot.stop()
    estimator = tracker.estimator
    if estimator is None:
        raise RuntimeError(f"{method}: no camera frame arrived in {args.duration} s; the estimator never started")
    stats = {
        "accepted": dict(estimator.stats.accepted),
        "rejected": {key: value for key, value in estimator.stats.rejected.items() if value},
        "out_of_sequence": estimator.stats.out_of_sequence,
    }
    return MethodRun(
        method, samples.rows[: samples.n], stats, world.camera.delay, tracker.started_at, world.camera.bias.copy()
    )


def _rms(values: np.ndarray) -> float:
    return float(math.sqrt(np.mean(values**2))) if len(values) else math.nan


def method_metrics(run: MethodRun) -> dict:
    rows = run.rows
    cruise = rows[rows[:, _CRUISE] > 0.5]
    error = np.hypot(cruise[:, _EX], cruise[:, _EY])
    calibrated = np.hypot(cruise[:, _EX] - cruise[:, _OX], cruise[:, _EY] - cruise[:, _OY])
    position = np.hypot(cruise[:, _PX] - cruise[:, _TX], cruise[:, _PY] - cruise[:, _TY])
    velocity = np.hypot(cruise[:, _VX] - cruise[:, _TVX], cruise[:, _VY] - cruise[:, _TVY])
    yaw = np.angle(np.exp(1j * (cruise[:, _PYAW] - cruise[:, _TYAW])))
    return {
        "rms_error_mm": 1000 * _rms(error),
        "rms_error_calibrated_mm": 1000 * _rms(calibrated),
        "max_error_mm": 1000 * float(error.max()),
        "rms_error_x_mm": 1000 * _rms(cruise[:, _EX]),
        "rms_error_y_mm": 1000 * _rms(cruise[:, _EY]),
        "rms_error_z_mm": 1000 * _rms(cruise[:, _EZ]),
        "rms_base_position_error_mm": 1000 * _rms(position),
        "rms_base_velocity_error_mm_s": 1000 * _rms(velocity),
        # The corner sits away from the base origin: a yaw error moves it too.
        "rms_base_yaw_error_mrad": 1000 * _rms(yaw),
        "estimator_start_s": run.estimator_start,
        "camera_delay_s": run.camera_delay,
        "estimator": run.stats,
    }


def run(args: EstimationArgs) -> dict:
    args.check()
    scenario = load_scenario(args.scenario, [*SCENARIO_DEFAULTS, *args.set], seed=args.seed)
    if scenario.sim.path != "shuttle":
        raise ScenarioError(
            f"path: {scenario.sim.path!r}; the estimation experiment scores the constant-velocity cruises "
            "of the shuttle path, so path must be shuttle"
        )
    path = ShuttlePath(scenario.sim.shuttle)
    cruises = path.cruises(args.duration)
    if not cruises:
        raise ScenarioError(
            f"duration: {args.duration} s ends before the first constant-velocity cruise at {path.cycle_start:.2f} s"
        )
    out = args.out or pathlib.Path("runs") / f"estimation-{datetime.datetime.now():%Y%m%d-%H%M%S}"
    try:
        out.mkdir(parents=True, exist_ok=True)
        save_scenario(scenario, out / "scenario.yaml")
    except OSError as error:  # a file in the way, a read-only place, /proc
        raise ScenarioError(f"out {str(out)!r}: cannot write there: {error.strerror or error}") from None
    runs = [run_method(scenario, method, args) for method in args.methods]
    for r in runs:
        # Every scored sample must come from a running estimator (NaN estimates otherwise).
        if not r.estimator_start < cruises[0][0]:
            raise ScenarioError(
                f"sim.shuttle.start_time: the first camera frame arrived at {r.estimator_start:.2f} s, after the "
                f"base started cruising ({cruises[0][0]:.2f} s); let the base rest longer"
            )
    write_log(runs, out / "log.csv")
    delayed = next((r for r in runs if r.method != "oracle"), runs[0])  # the oracle's camera has no delay
    per_method = {r.method: method_metrics(r) for r in runs}
    metrics = {
        "rms_error_mm": {m: v["rms_error_mm"] for m, v in per_method.items()},
        "rms_error_calibrated_mm": {m: v["rms_error_calibrated_mm"] for m, v in per_method.items()},
        "max_error_mm": {m: v["max_error_mm"] for m, v in per_method.items()},
        "methods": per_method,
        "seed": scenario.seed,
        "duration_s": args.duration,
        "hold_m": list(args.hold),
        "camera_delay_s": delayed.camera_delay,
        # Drawn per episode (sim.camera.position_bias, yaw_bias), the same for every method: no filter
        # can tell it from the pose, so rms_error_calibrated_mm takes out the error it explains.
        "camera_offset": {
            "x_mm": 1000 * float(runs[0].camera_offset[0]),
            "y_mm": 1000 * float(runs[0].camera_offset[1]),
            "yaw_mrad": 1000 * float(runs[0].camera_offset[2]),
        },
        "camera_rate_hz": scenario.sim.camera.rate,
        "path": {"kind": "shuttle", **dataclasses.asdict(scenario.sim.shuttle)},
        "cruises_s": [list(c) for c in cruises],
        "cruise_samples": int(np.sum(runs[0].rows[:, _CRUISE] > 0.5)),
        "sample_period_s": args.log_every * scenario.sim.control_period,
        "error": "TCP minus hold point in f1, x-y norm, true poses, over the cruises",
        "error_calibrated": "the same less the share the camera's calibration offset explains (offset_x, offset_y)",
    }
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    plot(runs, path, out / "estimation.png", metrics)
    metrics["out"] = str(out)
    return metrics


def write_log(runs: list[MethodRun], file: pathlib.Path) -> None:
    with open(file, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["method", *COLUMNS])
        for r in runs:
            for row in r.rows:
                writer.writerow([r.method, *(f"{v:.7g}" for v in row)])


def plot(runs: list[MethodRun], path: ShuttlePath, file: pathlib.Path, metrics: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    # replay and al1 nearly coincide: al1 dotted on top, so that both stay visible.
    styles = {
        "replay": ("tab:blue", "-"), "al1": ("tab:green", ":"), "apply_as_current": ("tab:red", "-"),
        "ignore_camera": ("tab:orange", "-"), "oracle": ("tab:purple", "-"),
    }  # fmt: skip
    for r in runs:
        t, (color, style) = r.rows[:, _T], styles[r.method]
        rms, calibrated = metrics["rms_error_mm"][r.method], metrics["rms_error_calibrated_mm"][r.method]
        label = f"{r.method} ({rms:.1f} mm rms, {calibrated:.1f} without the camera offset)"
        axes[0].plot(t, 1000 * r.rows[:, _EX], color=color, ls=style, lw=1.2, label=label)
        axes[1].plot(t, 1000 * r.rows[:, _EY], color=color, ls=style, lw=1.2)
        axes[2].plot(t, r.rows[:, _VX], color=color, lw=0.8)
        axes[2].plot(t, r.rows[:, _VY], color=color, lw=0.8, ls="--")
    truth = runs[0].rows
    axes[2].plot(truth[:, _T], truth[:, _TVX], color="k", lw=0.8, label="true vx")
    axes[2].plot(truth[:, _T], truth[:, _TVY], color="k", lw=0.8, ls="--", label="true vy (dashed: vy, per method)")
    for ax in axes:
        for a, b in metrics["cruises_s"]:
            ax.axvspan(a, b, color="0.93", lw=0)
        ax.grid(alpha=0.3)
    limit = max(5.0, 1.5 * max(metrics["max_error_mm"].values()))
    for ax, axis in zip(axes[:2], "xy"):
        ax.set_ylabel(f"{axis} error in f1 [mm]")
        ax.set_ylim(-limit, limit)
    axes[0].legend(loc="upper right", fontsize=8)
    axes[2].legend(loc="upper right", fontsize=8)
    axes[2].set_ylabel("estimated base velocity [m/s]")
    axes[2].set_xlabel("time [s] (shaded: constant-velocity cruises, where the rms is taken)")
    fig.suptitle(
        f"TCP held at the plate corner while the base shuttles: camera {metrics['camera_rate_hz']:g} Hz, "
        f"{1000 * metrics['camera_delay_s']:.0f} ms late (seed {metrics['seed']})"
    )
    fig.tight_layout()
    fig.savefig(file, dpi=100)
    plt.close(fig)


EXPERIMENTS = {"estimation": EstimationArgs}
USAGE = "usage: mobitasc experiment NAME [ARGS...]; NAME: " + ", ".join(EXPERIMENTS)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("-h", "--help"):
        print(f"{USAGE}\n'mobitasc experiment NAME --help' describes its arguments.")
        return exit_codes.OK
    if not argv or argv[0] not in EXPERIMENTS:
        given = f"unknown experiment {argv[0]!r}" if argv else "name the experiment to run"
        print(f"mobitasc experiment: {given}; {USAGE}", file=sys.stderr)
        return exit_codes.BAD_INPUT
    prog = f"mobitasc experiment {argv[0]}"
    args = tyro.cli(EXPERIMENTS[argv[0]], args=argv[1:], prog=prog, config=common.FLAGS)  # exits 2 on bad input
    with command_console(prog, args.verbose, args.quiet) as console:
        try:
            metrics = run(args)
        except ScenarioError as error:
            console.line(str(error))
            return exit_codes.BAD_INPUT
    if args.quiet:
        return exit_codes.OK
    header = ("method", "rms mm", "calibrated", "max mm", "base pos rms mm", "base vel rms mm/s")
    print(f"{header[0]:<18} {header[1]:>8} {header[2]:>10} {header[3]:>8} {header[4]:>16} {header[5]:>18}")
    for method, values in metrics["methods"].items():
        print(
            f"{method:<18} {values['rms_error_mm']:8.2f} {values['rms_error_calibrated_mm']:10.2f} "
            f"{values['max_error_mm']:8.2f} {values['rms_base_position_error_mm']:16.2f} "
            f"{values['rms_base_velocity_error_mm_s']:18.2f}"
        )
    offset = metrics["camera_offset"]
    print(
        f"camera delay {1000 * metrics['camera_delay_s']:.0f} ms (oracle: 0), calibration offset "
        f"({offset['x_mm']:.1f} mm, {offset['y_mm']:.1f} mm, {offset['yaw_mrad']:.1f} mrad) "
        f"(calibrated: the rms without it), {metrics['cruise_samples']} cruise samples per method"
    )
    print(f"results in {metrics['out']}")
    return exit_codes.OK


if __name__ == "__main__":
    sys.exit(main())
