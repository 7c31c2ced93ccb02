"""The skill runtime on a skill built in Python: an external event, an after monitor and actions."""

import numpy as np
import pytest

from mobitasc.estimation.tracker import EstimatorTracker
from mobitasc.experiments.episode import knowledge_of
from mobitasc.experiments.scenario import load_scenario
from mobitasc.loop import cycle
from mobitasc.sim import SimRobot
from mobitasc.skill import Skill, build_skill

HOLD = {"position": {"impedance": {"M": 1.0, "D": 60.0, "K": 900.0}}, "angle": {"pi": {"kp": 8.0, "ki": 2.0}}}
TASK = {"f1": "yumi_body", "o2": "link_7_l", "f2": "tcp_l", "controlled": "arm"}


def waiting_skill(event: str):
    """Hold still until the event 'go', then rise 2 cm in 0.5 s, recording the height; then done."""
    return build_skill(
        {
            "skill": "wait_and_rise",
            "hold": HOLD,
            "tasks": {"arm": TASK},
            "initial": "wait",
            "safe_hold": {"constraints": {"all": "hold"}},
            "states": {
                "wait": {
                    "number": 1,
                    "task": "arm",
                    "constraints": {"all": "hold"},
                    "transitions": [
                        {"when": {"event": event}, "do": [{"record": {"z_at_go": "${y.z}"}}], "to": "rise"},
                        {"when": {"after": 5.0}, "fail": "nobody said go"},
                    ],
                },
                "rise": {
                    "number": 2,
                    "task": "arm",
                    "constraints": {"all": "hold"},
                    "move": {"to": {"z": "${entry.z + 0.02}"}, "time": 0.5},
                    "transitions": [{"when": "reached", "to": "done"}],
                },
                "done": {"number": 3, "task": "arm", "final": True, "constraints": {"all": "hold"}},
            },
        }
    )


def started(spec):
    scenario = load_scenario(overrides=["cans.count=1"])
    robot = SimRobot(scenario.sim, seed=1)
    dt = scenario.sim.control_period
    skill = Skill(spec, robot.world.robot, scenario.strategy, knowledge_of(scenario.sim.scene), dt)
    tracker = EstimatorTracker(scenario.estimator, scenario.estimator_method, dt, scenario.strategy.pose_smoothing)
    feedback = robot.start()
    skill.start(feedback)
    return robot, skill, tracker, feedback, dt


def test_an_event_fires_its_transition_in_the_next_cycle_and_the_move_reaches_its_goal():
    spec = waiting_skill("go")
    robot, skill, tracker, feedback, dt = started(spec)
    for _ in range(50):
        command, record = cycle(feedback, tracker, skill, dt)
        feedback = robot.exchange(command)
    assert record.phase == "wait"
    skill.post("go")
    command, record = cycle(feedback, tracker, skill, dt)
    assert record.phase == "rise" and record.paper_state == 2
    z_at_go = skill.item.z_at_go
    while not skill.finished and feedback.time < 3.0:
        feedback = robot.exchange(command)
        command, record = cycle(feedback, tracker, skill, dt)
    assert skill.state.name == "done" and skill.outcome == "ok"
    assert skill.last.y[2] == pytest.approx(z_at_go + 0.02, abs=5e-3)
    assert np.all(np.isfinite(command.qdot))


def test_a_failing_transition_ends_in_the_safe_hold_with_its_reason():
    spec = waiting_skill("never")
    robot, skill, tracker, feedback, dt = started(spec)
    while not skill.finished and feedback.time < 6.0:
        command, _ = cycle(feedback, tracker, skill, dt)
        feedback = robot.exchange(command)
    assert skill.state.name == "safe_hold" and skill.outcome == "nobody said go"
    assert [name for _, name in skill.transitions] == ["wait", "safe_hold"]


def test_a_state_without_a_move_is_never_done_moving():
    # rise (a move) is followed by a state with no move whose move_done must not carry over.
    spec = waiting_skill("go")
    spec.states["rise"].transitions[0].to = "linger"
    linger = build_skill(
        {
            "skill": "linger",
            "hold": HOLD,
            "tasks": {"arm": TASK},
            "initial": "linger",
            "safe_hold": {"constraints": {"all": "hold"}},
            "states": {
                "linger": {"number": 4, "task": "arm", "transitions": [{"when": "move_done", "to": "done"}]},
                "done": {"number": 3, "task": "arm", "final": True},
            },
        }
    ).states["linger"]
    spec.states["linger"] = linger
    robot, skill, tracker, feedback, dt = started(spec)
    skill.post("go")
    while feedback.time < 2.0:
        command, record = cycle(feedback, tracker, skill, dt)
        feedback = robot.exchange(command)
    assert record.phase == "linger"  # the rise's move was done; this state has none


def two_goal_skill(settle: float = 0.0, aim="${start_q}"):
    """Hold, then a joint move to two goals (3 cm down, then 5 cm up), the first the posture from then on."""
    task = {**TASK, "objectives": [{"preferred_posture": {"posture": aim, "gain": 0.5}}]}
    first = ["${start.x}", "${start.y}", "${start.z - 0.03}", "${start.phi}", "${start.theta}", "${start.psi}"]
    second = ["${start.x}", "${start.y}", "${start.z + 0.05}", "${start.phi}", "${start.theta}", "${start.psi}"]
    move = {"task": "arm", "start": "${q}", "goals": [first, second], "time": 0.5, "posture_goal": 0}
    return build_skill(
        {
            "skill": "two_goals",
            "hold": HOLD,
            "tasks": {"arm": task},
            "initial": "hold",
            "safe_hold": {"constraints": {"all": "hold"}},
            "states": {
                "hold": {
                    "number": 1,
                    "task": "arm",
                    "constraints": {"all": "hold"},
                    "transitions": [{"when": {"after": 0.01}, "to": "move"}],
                },
                "move": {
                    "number": 2,
                    "joint_move": {**move, "settle": settle} if settle else move,
                    "transitions": [{"when": "reached", "to": "done"}],
                },
                "done": {"number": 3, "task": "arm", "final": True, "constraints": {"all": "hold"}},
            },
        }
    )


def moving(spec):
    """The started skill cycled into its joint move; its live posture objective and the entry height."""
    robot, skill, tracker, feedback, dt = started(spec)
    (posture,) = skill.live["arm"].objectives
    entry_z = skill.outputs(skill.live["arm"], feedback.q)[2]
    while skill.state.name != "move":
        command, _ = cycle(feedback, tracker, skill, dt)
        feedback = robot.exchange(command)
    return skill, posture, entry_z


def test_a_joint_move_sets_its_tasks_preferred_posture_to_the_goal_it_names():
    # The live controller then pulls towards the joints that put the TCP at the first goal (checked
    # by forward kinematics), and the move goes on to the second.
    skill, posture, entry_z = moving(two_goal_skill())
    assert skill.outputs(skill.live["arm"], posture.posture)[2] == pytest.approx(entry_z - 0.03, abs=2e-4)
    assert skill.outputs(skill.live["arm"], skill.move.goal)[2] == pytest.approx(entry_z + 0.02, abs=2e-4)


def test_a_settled_solve_still_reaches_the_goal_nearer_the_null_space_objectives_aim():
    # Settling goes on with the task held while the posture objective pulls towards an aim off the
    # arm's start along its null space (the start has the wrist straight: joints 4 and 6 turning
    # against each other leave the TCP where it is): the same goal, joints nearer the aim.
    _, skill, *_ = started(two_goal_skill())
    aim = skill.start_q + np.array([0.0, 0.0, 0.0, 0.0, -0.3, 0.0, 0.3])
    _, plain_posture, entry_z = moving(two_goal_skill(aim=aim.tolist()))
    settled, settled_posture, _ = moving(two_goal_skill(settle=2.0, aim=aim.tolist()))
    assert settled.outputs(settled.live["arm"], settled_posture.posture)[2] == pytest.approx(entry_z - 0.03, abs=2e-4)
    plain_distance = np.linalg.norm(plain_posture.posture - aim)
    assert np.linalg.norm(settled_posture.posture - aim) < 0.8 * plain_distance
