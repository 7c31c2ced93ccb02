"""The shipped pick-and-place skill end to end in the simulated world (short episodes)."""

import json

import numpy as np
import pinocchio as pin
import pytest

from mobitasc import cli
from mobitasc.estimation.tracker import EstimatorTracker
from mobitasc.experiments.episode import knowledge_of, run_episode
from mobitasc.experiments.scenario import load_scenario
from mobitasc.loop import cycle
from mobitasc.robots import ARM_JOINTS
from mobitasc.sim import SimRobot
from mobitasc.skill import Skill, load_skill
from mobitasc.skill.context import unwrapped

pytestmark = pytest.mark.episode  # each runs seconds of a simulated episode

ONE_CAN = ["cans.count=1", "time_limit=40"]
PAPER_ORDER = [
    "pick_approach",
    "pick_descend",
    "pick_lift",
    "transport",
    "approach",
    "contact_z",
    "contact_y",
    "contact_x",
    "release",
    "retract",
    "done",
]


class Started:
    """The simulated robot, the estimator tracker and the strategy for ``scenario``, started; cycled by :func:`cycle`."""

    def __init__(self, scenario):
        self.robot = robot = SimRobot(scenario.sim, seed=scenario.seed)
        self.dt = dt = scenario.sim.control_period
        self.machine = Skill(
            load_skill(scenario.skill), robot.world.robot, scenario.strategy, knowledge_of(scenario.sim.scene), dt
        )
        self.tracker = EstimatorTracker(
            scenario.estimator, scenario.estimator_method, dt, scenario.strategy.pose_smoothing
        )
        self.feedback = robot.start()
        self.machine.start(self.feedback)

    def step(self):
        command, record = cycle(self.feedback, self.tracker, self.machine, self.dt)
        self.feedback = self.robot.exchange(command)
        return record

    def run_until(self, done, limit=40.0):
        """Step until done() holds (or ``limit`` s of simulated time)."""
        while self.feedback.time < limit and not done():
            self.step()


@pytest.fixture(scope="module")
def one_can_episode(tmp_path_factory):
    out = tmp_path_factory.mktemp("episode")
    return run_episode(load_scenario(overrides=ONE_CAN), out), out


def test_one_can_is_placed_in_the_corner(one_can_episode):
    metrics, out = one_can_episode
    assert metrics["outcome"] == "ok" and metrics["success"]
    (can,) = metrics["cans"]
    assert can["placed"] and can["placement_error_mm"] < 3.0
    assert 4.0 < can["peak_force_n"] < 15.0
    assert can["force_rms_error_n"] < 2.0
    assert [name for _, name in metrics["transitions"]] == PAPER_ORDER
    for name in ("metrics.json", "log.csv", "scenario.yaml", "forces.png", "velocities.png", "base_path.png"):
        assert (out / name).stat().st_size > 0
    saved = json.loads((out / "metrics.json").read_text())
    assert saved["cans_placed"] == 1
    # The drawn start of the base, as the world drew it from the seed (so a run can be told apart).
    world = SimRobot(load_scenario(overrides=ONE_CAN).sim, seed=metrics["seed"]).world
    assert saved["start_offset"] == world.start_offset.tolist() and any(saved["start_offset"])


def test_transitions_follow_the_force_thresholds(one_can_episode):
    _, out = one_can_episode
    log = np.genfromtxt(out / "log.csv", delimiter=",", names=True)
    state = log["paper_state"]
    entering_4 = np.flatnonzero((state[1:] == 4) & (state[:-1] == 3))[0] + 1
    entering_5 = np.flatnonzero((state[1:] == 5) & (state[:-1] == 4))[0] + 1
    entering_6 = np.flatnonzero((state[1:] == 6) & (state[:-1] == 5))[0] + 1
    # Each row holds the force the controller decided on (filtered, tared): the switch comes on
    # the first cycle past the threshold; in y and x the threshold is over the sliding level, the
    # mean force over the search's first sliding_window = 0.3 s.
    assert log["fz"][entering_4] < -4.0 <= log["fz"][entering_4 - 1]
    for axis, start, end in (("fy", entering_4, entering_5), ("fx", entering_5, entering_6)):
        elapsed = log["t"][start + 1 : end + 1] - log["t"][start]  # at each cycle's decision
        force = log[axis][start + 1 : end + 1]
        window = elapsed < 0.3 - 1e-6
        rise = np.abs(force - force[window].mean())
        assert rise[-1] > 2.0 - 0.01 and rise[~window][:-1].max() <= 2.0 + 0.01
    # The base keeps moving from state 2 until the release.
    moving = (state >= 2) & (state <= 5)
    assert np.hypot(log["base_vx"][moving], log["base_vy"][moving]).min() > 1e-3


def test_the_far_can_is_reached_near_the_preferred_posture():
    # The joint-space transport's target: checked with the robot's kinematics, independent of the solver.
    scenario = load_scenario(overrides=ONE_CAN)
    robot = SimRobot(scenario.sim, seed=scenario.seed)
    episode = Started(scenario)
    skill, place = episode.machine, episode.machine.ik["place"]
    chi_u = np.array([0.42 + 0.07, 0.22 - 0.07, 0.05])  # the base off its centre and turned
    goal = np.array([0.055, 0.21, 0.19, 0.0, 0.0, np.pi])
    start = np.array(scenario.strategy.posture)
    q = skill.solve(place, unwrapped(goal, skill.outputs(place, start, chi_u), place.spec.outputs), start, chi_u)
    y = skill.outputs(place, q, chi_u)
    assert np.abs(y[:3] - goal[:3]).max() < 2e-4
    model = robot.world.robot
    lower, upper = model.position_lower[-7:], model.position_upper[-7:]
    assert np.minimum(q - lower, upper - q).min() > 0.1  # rad away from every joint limit


def test_a_search_without_contact_ends_in_a_safe_hold_with_the_can():
    scenario = load_scenario(overrides=ONE_CAN + ["strategy.search_distance_z=0.005"])
    episode = Started(scenario)
    robot, machine = episode.robot, episode.machine
    hold_z = None
    while episode.feedback.time < 30 and not (
        machine.state.name == "safe_hold" and episode.feedback.time - machine.state_start > 1.5
    ):
        episode.step()
        if machine.state.name == "safe_hold" and hold_z is None:
            hold_z = machine.last.y[2]
    assert machine.state.name == "safe_hold"
    assert machine.outcome == "no z contact within 0.005 m"
    assert robot.world.truth().held_can == 0  # kept holding
    assert machine.last.y[2] > hold_z + 0.04  # retracted (by retract_height, 5 cm)


def test_a_state_that_outlasts_its_timeout_is_reported():
    metrics = run_episode(load_scenario(overrides=ONE_CAN + ["strategy.state_timeout=2", "strategy.transport_time=3"]))
    assert metrics["outcome"] == "timeout in pick_approach after 2.0 s"
    assert not metrics["success"] and metrics["cans"][0]["failure"] == metrics["outcome"]


def test_run_command_and_a_bad_override(tmp_path, capsys):
    assert cli.main(["run", "--set", "cans.count=1", "--set", "time_limit=2", "--out", str(tmp_path)]) == 1
    assert "placed 0 of 1 cans; outcome: time limit" in capsys.readouterr().out
    assert cli.main(["run", "--set", "camera.dely=0.3"]) == 2
    assert "sim.camera.dely: unknown key 'dely'" in capsys.readouterr().err


def test_the_pick_measures_how_far_the_can_reaches_below_the_cup_and_the_z_search_is_short():
    scenario = load_scenario(overrides=ONE_CAN)
    episode = Started(scenario)
    robot, machine = episode.robot, episode.machine
    episode.run_until(lambda: machine.state.name == "pick_lift")
    truth = robot.world.truth()
    k = machine.item.index
    bottom = truth.can_positions[k][2] - truth.can_heights[k] / 2  # the can still stands on the stand
    assert machine.item.reach == pytest.approx(truth.tcp[2, 3] - bottom, abs=5e-4)
    gap = machine.item.reach - truth.can_heights[k]
    assert -5e-4 < gap < scenario.sim.gripper.capture_distance + 5e-4
    # The z search starts with the can's bottom search_clearance above the plate: it lasts
    # about that distance at the search speed (plus the force build-up), not the height range.
    episode.run_until(lambda: machine.state.name == "contact_y")
    (start,) = [t for t, name in machine.transitions if name == "contact_z"]
    s = scenario.strategy
    assert episode.feedback.time - start < (s.search_clearance + 0.005) / s.search_speed_z + 0.3


def test_the_approach_moves_at_its_speed_and_ends_with_the_can_just_above_the_plate():
    scenario = load_scenario(overrides=ONE_CAN)
    s = scenario.strategy
    episode = Started(scenario)
    robot, machine = episode.robot, episode.machine
    legs = []
    while episode.feedback.time < 40.0 and machine.state.name != "contact_z":
        if machine.state.name == "approach" and (not legs or legs[-1] is not machine.move):
            legs.append(machine.move)
        episode.step()
    # Level to above the search start (the few centimetres the base drove during the transport),
    # then down: each at approach_speed on average, none shorter than MIN_APPROACH_TIME.
    assert len(legs) == 2
    shortest = machine.spec.states["approach"].move[0].min_time.raw
    for leg in legs:
        distance = np.linalg.norm(leg.goal[:3] - leg.start[:3])
        assert leg.duration == pytest.approx(max(shortest, distance / s.approach_speed))
    assert legs[0].duration < legs[1].duration
    (start,) = [t for t, name in machine.transitions if name == "approach"]
    assert episode.feedback.time - start < legs[0].duration + legs[1].duration + 0.5
    # Where the z search starts, the held can's bottom is search_clearance above the plate (truth).
    truth = robot.world.truth()
    k = machine.item.index
    corner = truth.plate_corner
    centre = corner[:3, :3].T @ (truth.can_positions[k] - corner[:3, 3])
    assert centre[2] - truth.can_heights[k] / 2 == pytest.approx(s.search_clearance, abs=0.002)


def test_the_transport_keeps_the_held_can_clear_of_the_stand_and_the_plate():
    import mujoco

    scenario = load_scenario(overrides=["cans.count=2", "time_limit=40"])
    episode = Started(scenario)
    robot, machine = episode.robot, episode.machine
    model, data = robot.world.model, robot.world.data
    cans = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"can_{i}") for i in range(2)]
    plate = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "plate")
    plate_geoms = [g for g in range(model.ngeom) if model.geom_bodyid[g] == plate]
    clearance = {}
    while episode.feedback.time < 40.0 and not machine.finished:
        episode.step()
        if machine.state.name == "transport":
            k = machine.item.index
            others = [cans[1 - k], *plate_geoms]
            # Exact distances between the geoms (truth), searched up to 0.2 m.
            nearest = min(mujoco.mj_geomDistance(model, data, cans[k], g, 0.2, None) for g in others)
            clearance[k] = min(clearance.get(k, np.inf), nearest)
    assert machine.outcome == "ok" and sorted(clearance) == [0, 1]
    assert min(clearance.values()) > 0.02


def test_the_return_goes_straight_to_above_the_next_can():
    metrics = run_episode(load_scenario(overrides=["cans.count=2", "time_limit=60"]))
    assert metrics["success"]
    names = [name for _, name in metrics["transitions"]]
    assert names[names.index("return") :][:2] == ["return", "pick_descend"]
    assert names.count("pick_approach") == 1


def test_a_move_the_arm_cannot_follow_slows_down():
    scenario = load_scenario(overrides=ONE_CAN)
    episode = Started(scenario)
    machine = episode.machine
    episode.run_until(lambda: episode.feedback.time > 0.5)
    assert machine.state.name == "pick_approach" and machine.move_speed == 1.0
    clock = machine.move._clock
    machine.live["pick"].solver.softened = True  # as if the last solve had to relax the outputs
    episode.step()
    assert machine.move_speed == 0.5
    assert machine.move._clock - clock == pytest.approx(0.5 * scenario.sim.control_period)
    for _ in range(10):
        machine.live["pick"].solver.softened = True
        episode.step()
    assert machine.move_speed == pytest.approx(0.1)  # never below a tenth: the move still ends
    assert not machine.live["pick"].solver.softened  # this pose is well inside the arm's reach
    episode.step()
    assert machine.move_speed == pytest.approx(0.1 + scenario.sim.control_period / 0.1)  # taking up real time


def test_placing_stays_in_the_transport_solution_away_from_singular_postures():
    # A draw (campaign root seed 0, episode 111) whose first descent swung the wrist through a
    # singular posture (smallest singular value of the TCP Jacobian 0.006) and drove the can into
    # the wall at 27 N: the transport's joints were the first that reached its goals, near singular.
    # Settled on the model and kept as the posture while placing, they stay well clear of it.
    started = Started(load_scenario(overrides=ONE_CAN, seed=5720526799726456037))
    model = started.robot.world.robot
    arm, tcp = model.joint_indices(ARM_JOINTS), model.frame_id("tcp_l")
    q, smallest = model.neutral(), []
    placing = {"approach", "contact_z", "contact_y", "contact_x"}
    while started.machine.state.name not in ("release", "safe_hold") and started.feedback.time < 30.0:
        if started.step().phase in placing:
            q[arm] = started.feedback.q
            jacobian = pin.computeFrameJacobian(model.model, model.data, q, tcp, pin.LOCAL_WORLD_ALIGNED)[:, arm]
            smallest.append(np.linalg.svd(jacobian, compute_uv=False)[-1])
    assert started.machine.state.name == "release"
    assert min(smallest) > 0.02, min(smallest)
