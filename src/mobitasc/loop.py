"""The control cycle: feedback -> base estimate -> strategy -> task controller -> command, in one function.

Every run goes through :func:`cycle` (`mobitasc run` over either link, the estimation experiment,
the kinematic demo), driven by :func:`run`. One cycle:
1. the robot's feedback (joint positions, the sensor readings that arrived, the F/T wrench);
2. the base tracker takes the base readings and gives chi_u and its rate for the cycle's time
   (:class:`~mobitasc.estimation.tracker.EstimatorTracker`, or a known path in the demo);
3. the strategy decides the cycle: which task runs with which constraints and objectives, and the
   force on f2 (or a joint-space command, the robot's own position control);
4. :meth:`~mobitasc.task.TaskController.step` solves the task for qdot;
5. the strategy concludes on the outputs (its transitions), and says what the gripper does;
6. the command, and a :class:`CycleRecord` of what was decided, which a :class:`CycleLog` receives.
Nothing outside the strategy reads its insides: the record is what the log and the metrics get.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple, Protocol

import numpy as np

from mobitasc.estimation.filter import BaseState
from mobitasc.interface import Command, Feedback, RobotInterface
from mobitasc.task import CycleResult, TaskController


class Decision(NamedTuple):
    """What the strategy runs this cycle."""

    controller: TaskController | None  # the task to solve; None: ``qdot`` is the command
    qdot: np.ndarray | None = None  # the joint-space command when no task runs, rad/s
    uses_base: bool = False  # the task acts on the base pose (chi_u as uncertainty coordinates)
    force: np.ndarray | None = None  # generalized force on f2 along the task outputs, or None


class Status(NamedTuple):
    """Where the strategy stands after a cycle."""

    phase: Any  # the strategy's state (a skill: the name of its state)
    paper_state: int  # the paper's state number (Fig. 5), 0: safe hold
    can: int  # the can being handled, -1: none
    contact_force: np.ndarray  # N, the tared plate force the strategy acts on (plate frame)
    gripper_on: bool | None  # switch the vacuum; None leaves it as it is
    finished: bool
    outcome: str


class CycleRecord(NamedTuple):
    """One cycle, as decided. Arrays are views of the strategy's and the tracker's buffers, valid until
    the next cycle (as :class:`~mobitasc.task.CycleResult`'s): a log that keeps them copies them."""

    time: float  # s, of the feedback the cycle decided on
    phase: Any
    paper_state: int
    can: int
    contact_force: np.ndarray  # (3,) N
    yd_dot: np.ndarray  # the task's desired output rates (zero when no task acted on the base)
    chi_u: np.ndarray  # the base pose the cycle acted on
    chi_u_dot: np.ndarray
    estimate: np.ndarray  # the estimator's latest base pose
    estimate_state: BaseState | None  # the estimate refreshed this cycle, None when not
    finished: bool
    outcome: str


class BaseTracker(Protocol):
    chi_u: np.ndarray
    chi_u_dot: np.ndarray
    estimate: np.ndarray
    started: bool  # whether the base is known yet
    refreshed: bool  # whether this cycle refreshed the estimate (``state``)
    state: BaseState | None

    def update(self, feedback: Feedback) -> None: ...


class Strategy(Protocol):
    def start(self, feedback: Feedback) -> None: ...

    def decide(self, feedback: Feedback, base: BaseTracker) -> Decision: ...

    def conclude(self, feedback: Feedback, result: CycleResult | None) -> Status: ...


class CycleLog(Protocol):
    def feedback(self, feedback: Feedback) -> None:
        """The feedback a cycle is about to decide on."""

    def cycle(self, record: CycleRecord, feedback: Feedback) -> None:
        """The cycle's record, and the feedback its command led to (the end of the period it ran over)."""


_NO_RATES = np.zeros(6)


def cycle(feedback: Feedback, base: BaseTracker, strategy: Strategy, dt: float) -> tuple[Command, CycleRecord]:
    """One control cycle (the module's steps): the command to send and the cycle's record."""
    base.update(feedback)
    decision = strategy.decide(feedback, base)
    result = None
    if decision.controller is not None:
        chi_u, chi_u_dot = (base.chi_u, base.chi_u_dot) if decision.uses_base else (None, None)
        result = decision.controller.step(feedback.q, chi_u, chi_u_dot, decision.force, dt)
    status = strategy.conclude(feedback, result)
    command = Command(qdot=decision.qdot if result is None else result.qdot, gripper_on=status.gripper_on)
    record = CycleRecord(
        feedback.time,
        status.phase,
        status.paper_state,
        status.can,
        status.contact_force,
        result.yd_dot if result is not None and decision.uses_base else _NO_RATES,
        base.chi_u,
        base.chi_u_dot,
        base.estimate,
        base.state if base.refreshed else None,
        status.finished,
        status.outcome,
    )
    return command, record


def run(
    robot: RobotInterface,
    base: BaseTracker,
    strategy: Strategy,
    until: Callable[[CycleRecord, Feedback], bool],
    log: CycleLog | None = None,
) -> Feedback:
    """Start the robot and the strategy, then cycle until ``until(record, feedback)`` holds (checked
    after each exchange); the last feedback. The robot is left running: stopping it is the caller's."""
    feedback = robot.start()
    strategy.start(feedback)
    dt = robot.control_period
    while True:
        if log is not None:
            log.feedback(feedback)
        command, record = cycle(feedback, base, strategy, dt)
        feedback = robot.exchange(command)
        if log is not None:
            log.cycle(record, feedback)
        if until(record, feedback):
            return feedback
