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
