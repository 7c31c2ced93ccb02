"""The one control loop: what it hands the controller and the robot, and its record against what the strategy did."""

import numpy as np
import pytest

from mobitasc.estimation.tracker import EstimatorTracker
from mobitasc.experiments.episode import knowledge_of
from mobitasc.experiments.scenario import load_scenario
from mobitasc.experiments.sim_truth import TruthRecorder
from mobitasc.interface import Feedback
from mobitasc.loop import Decision, Status, cycle, run
from mobitasc.skill import Skill, load_skill
from mobitasc.task import CycleResult


class _Base:
    started, refreshed, state = True, False, None

    def __init__(self):
        self.chi_u, self.chi_u_dot, self.estimate = np.array([0.4, 0.2, 0.1]), np.array([0.01, 0.0, 0.0]), np.zeros(3)
        self.updates = []

    def update(self, feedback):
        self.updates.append(feedback.time)


class _Controller:
    def __init__(self):
        self.calls = []

    def step(self, q, chi_u, chi_u_dot, force, dt):
        self.calls.append((q, chi_u, chi_u_dot, force, dt))
        return CycleResult(qdot=-q, yd_dot=np.arange(6.0), b=np.zeros(6), y=np.zeros(6))


class _Scripted:
    """Cycle k runs decisions[k]; what it concluded on is kept."""

    def __init__(self, decisions):
        self.decisions, self.k, self.concluded = decisions, 0, []

    def start(self, feedback):
        self.started = feedback.time

    def decide(self, feedback, base):
        return self.decisions[self.k]

    def conclude(self, feedback, result):
        self.concluded.append(result)
        self.k += 1
        return Status(
            f"step {self.k}",
            self.k,
            -1,
            np.full(3, float(self.k)),
            self.k % 2 == 0,
            self.k == len(self.decisions),
            "ok",
        )


def test_a_cycle_hands_the_controller_the_base_only_when_the_task_uses_it():
    controller, base = _Controller(), _Base()
    force = np.ones(6)
    strategy = _Scripted(
        [Decision(controller, uses_base=True, force=force), Decision(controller), Decision(None, qdot=np.full(7, 0.5))]
    )
    q = np.linspace(0.0, 1.0, 7)
    records = []
    for k in range(3):
        command, record = cycle(Feedback(time=0.004 * k, q=q, measurements=[]), base, strategy, 0.004)
        # The record's arrays are the live buffers: whoever keeps one copies them.
        assert record.chi_u is base.chi_u
        records.append(
            (command, record._replace(yd_dot=record.yd_dot.copy(), contact_force=record.contact_force.copy()))
        )
    (_, chi_u, chi_u_dot, f1, dt), (_, no_base, no_rate, no_force, _) = controller.calls
    assert chi_u is base.chi_u and chi_u_dot is base.chi_u_dot and f1 is force and dt == 0.004
    assert no_base is None and no_rate is None and no_force is None
    assert len(controller.calls) == 2 and strategy.concluded[2] is None  # a joint-space command: no task solved
    np.testing.assert_array_equal(records[0][0].qdot, -q)
    np.testing.assert_array_equal(records[2][0].qdot, np.full(7, 0.5))
    # The task's desired rates are recorded when it acted on the base; the gripper as concluded.
    np.testing.assert_array_equal(records[0][1].yd_dot, np.arange(6.0))
    assert not records[1][1].yd_dot.any() and not records[2][1].yd_dot.any()
    assert [c.gripper_on for c, _ in records] == [False, True, False]
    assert [r.phase for _, r in records] == ["step 1", "step 2", "step 3"] and records[2][1].finished
    assert base.updates == [0.0, 0.004, 0.008]
    np.testing.assert_array_equal(records[0][1].contact_force, np.ones(3))


class _Recording:
    """A CycleLog that checks each record against the strategy and the tracker as the cycle left them."""

    def __init__(self, machine, tracker):
        self.machine, self.tracker, self.decided_on, self.records = machine, tracker, [], []

    def feedback(self, feedback):
        self.decided_on.append(feedback)
        self.decided_state = self.machine.state
        self.deciding = (self.machine.active, self.machine.last)  # the task this cycle runs, the last one's result

    def cycle(self, record, feedback):
        machine, tracker = self.machine, self.tracker
        assert record.time == self.decided_on[-1].time and feedback.time > record.time
        assert record.phase == machine.state.name and record.paper_state == machine.state.number
        assert record.can == machine.item.index and record.finished == machine.finished
        np.testing.assert_array_equal(record.contact_force, machine.contact_force)
        np.testing.assert_array_equal(record.chi_u, tracker.chi_u)
        np.testing.assert_array_equal(record.chi_u_dot, tracker.chi_u_dot)
        assert (record.estimate_state is tracker.state) if tracker.refreshed else record.estimate_state is None
        active, previous = self.deciding
        solved = machine.last is not previous  # a joint-space move solves no task
        assert solved == (self.decided_state.joint_move is None)
        np.testing.assert_array_equal(
            record.yd_dot, machine.last.yd_dot if solved and active is machine.live["place"] else np.zeros(6)
        )
        self.records.append(record)


def test_the_record_is_what_the_strategy_did(monkeypatch):
    scenario = load_scenario(overrides=["cans.count=1", "time_limit=40"])
    robot = TruthRecorder(scenario)
    dt = scenario.sim.control_period
    machine = Skill(
        load_skill(scenario.skill), robot.world.robot, scenario.strategy, knowledge_of(scenario.sim.scene), dt
    )
    tracker = EstimatorTracker(scenario.estimator, scenario.estimator_method, dt, scenario.strategy.pose_smoothing)
    commands = []
    exchange = robot.exchange

    def sent(command):
        commands.append(command)
        return exchange(command)

    monkeypatch.setattr(robot, "exchange", sent)
    log = _Recording(machine, tracker)
    last = run(robot, tracker, machine, lambda record, feedback: record.phase == "contact_z", log)
    phases = {r.phase for r in log.records}
    assert {"pick_lift", "transport", "approach", "contact_z"} <= phases
    assert last.time == pytest.approx(log.records[-1].time + dt) and len(commands) == len(log.records)
    assert any(r.estimate_state is not None for r in log.records)
    # What went to the robot: the strategy's gripper, the solved task's qdot where a task ran.
    for command, record in zip(commands, log.records):
        assert command.gripper_on == (
            record.phase in ("pick_descend", "pick_lift", "transport", "approach", "contact_z")
        )
    np.testing.assert_array_equal(commands[-1].qdot, machine.last.qdot)
