"""Running a skill: the loop's strategy (:class:`mobitasc.loop.Strategy`) made from a skill file.

Each cycle of :func:`mobitasc.loop.cycle`:
- :meth:`Skill.decide`: the F/T reading into the sensing front end (tare frozen in ``contact``
  states), the safety monitor (force limit, lost item in ``holding`` states, lost F/T, base pose too
  uncertain in ``needs_base`` states, the state's timeout: any of them enters the safe hold), and
  the state's move advanced (a Cartesian move tracked by the position-type constraints, its clock
  slowed while the solver relaxes the outputs; a joint-space move sent as joint velocities);
- :meth:`Skill.conclude`: on the solved outputs, the move's next leg, then the state's transitions
  in the order written: the first whose monitor holds fires (exit actions, its own, the next
  state's entry).
Entering a state: the task it runs, its outputs where it began (``entry``), the entry actions, the
constraints in the order written, the move. The safe hold keeps the task that was running, holds
every output and rises as the file says; the skill then ends with the reason as its outcome.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from mobitasc.errors import SkillError
from mobitasc.interface import Feedback
from mobitasc.loop import Decision, Status
from mobitasc.skill.bind import (
    build_controller,
    check_constraints,
    check_settings,
    hold_constraint,
    hold_controller,
    task_spec,
)
from mobitasc.skill.context import Context, ItemRecord, Outputs, unwrapped
from mobitasc.skill.monitors import CycleView, build_monitor
from mobitasc.skill.spec import SkillSpec, StateSpec
from mobitasc.strategy.moves import MinJerk, paced
from mobitasc.strategy.safety import SafetyMonitor
from mobitasc.strategy.sensing import ForceSensing
from mobitasc.task import CycleResult, ForceConstraint, ImpedanceConstraint, PIConstraint, VelocityConstraint
from mobitasc.task.objectives import PreferredPosture
from mobitasc.task.spec import ROTATIONAL

log = logging.getLogger(__name__)
IK_STEP, IK_ITERATIONS, IK_TOLERANCE = 0.01, 2000, 1e-4  # s, -, m: a joint goal's task iterated on the model
SAFE_HOLD = "safe_hold"
# A move's clock advances at most this many control periods a cycle: over a lost link the robot
# stood still, and a move that jumped ahead by the gap drove a can into the plate at 241 N.
LONGEST_STEP = 1.5


class Skill:
    """A skill bound to a robot, its strategy settings and what it knows of the world."""

    def __init__(self, spec: SkillSpec, robot, strategy, knowledge, dt: float):
        check_settings(spec, strategy, knowledge)
        for task in spec.tasks.values():
            task_spec(task, robot)  # frames and joints, before anything moves
        self.spec, self.robot, self.strategy, self.knowledge, self.dt = spec, robot, strategy, knowledge, dt
        self.sensing = ForceSensing(robot.link_mass("plate"), dt, strategy.force_filter)
        self.safety = SafetyMonitor(strategy)
        self.state_names = (*spec.states, SAFE_HOLD)  # the log's state column counts in this order
        self.items: list[ItemRecord] = []
        self.recorded: dict = {}
        self.transitions: list[tuple[float, str]] = []
        self.outcome = "running"
        self.gripper_on = False
        self.move: MinJerk | None = None
        self.move_speed = 1.0  # of the move's clock against real time
        self.legs: list = []  # the Cartesian move's legs still to come (_leg)
        self.leg_tolerance = 0.005  # m: the current leg's
        self.events: set[str] = set()
        self.view = CycleView()
        self.view.dt = dt
        self.base = None  # the loop's tracker, handed over each cycle
        self.live: dict = {}
        self.ik: dict = {}
        self.active = None  # the task controller running (kept through joint moves and the safe hold)
        self.entry = None  # the running task's outputs where the state began (Outputs)
        self.last: CycleResult | None = None  # the last solved task's result
        self.start_q = None
        settings_only = Context(self, None)
        self.places = list(spec.items(settings_only))
        self.hold = hold_controller(spec.hold, settings_only)
        check_constraints(spec, settings_only, self.hold)
        first = spec.states[spec.initial]
        if task_spec(spec.tasks[_task_of(first)], robot).uncertain_joints:
            raise SkillError(
                f"{first.where}: {first.name}: the first state runs before the base is known; its task may not have uncertain joints"
            )

    # --- Strategy ---------------------------------------------------------------------------
    def start(self, feedback: Feedback) -> None:
        self.start_q = feedback.q.copy()
        context = Context(self, feedback)
        for name, task in self.spec.tasks.items():
            self.live[name] = build_controller(task, self.robot, context)
            self.ik[name] = build_controller(task, self.robot, context)
        self.active = self.live[_task_of(self.spec.states[self.spec.initial])]
        self.state_start = feedback.time
        self._begin_item(0, feedback.time)
        self._enter(self.spec.initial, feedback)

    def decide(self, feedback: Feedback, base) -> Decision:
        self.base = base
        state, t = self.state, feedback.time
        self.sensing.update(feedback.wrench, base.chi_u[2], base.acceleration, state.contact)
        if not self.finished:
            why = self.safety.violation(
                state.name,
                t - self.state_start,
                self.sensing.contact_force,
                state.holding,
                feedback.gripper_holding,
                self.sensing.missing,
                state.needs_base,
                base.pose_sigma,
            )
            if why is not None:
                self._fail(feedback, why)
        state = self.state
        if state.joint_move is not None:
            reference, rate = self.move.at(t, longest_step=LONGEST_STEP * self.dt)
            return Decision(None, qdot=rate + state.joint_move.gain * (reference - feedback.q))
        if self.move is not None:
            self.move_speed = paced(self.move_speed, self.active.solver.softened, self.dt)
            self.active.constraints.track(*self.move.at(t, self.move_speed, LONGEST_STEP * self.dt))
        return self._decision

    def conclude(self, feedback: Feedback, result: CycleResult | None) -> Status:
        state, view = self.state, self.view
        view.elapsed = feedback.time - self.state_start
        view.holding = feedback.gripper_holding
        view.base_known = self.base.started
        view.force = self.sensing.contact_force
        if result is None:
            view.move_done = self.move.done()
            view.reached = view.move_done and bool(
                np.abs(feedback.q - self.move.goal).max() < state.joint_move.tolerance
            )
        else:
            self.last = result
            view.y = result.y
            if self.legs and self.move.done() and _close(result.y, self.move.goal, self.leg_tolerance):
                leg = self.legs.pop(0)
                self.move, self.leg_tolerance = _begin_leg(self.move.goal, leg, feedback.time), leg[4]
            if self.move is not None:
                view.move_done = not self.legs and self.move.done()
                view.reached = view.move_done and _close(result.y, self.move.goal, self.leg_tolerance)
        for monitor in self.stateful:
            monitor.update(view)
        for transition, monitor in self.monitors:
            if monitor.check(view):
                self._fire(transition, feedback, result)
                break
        return self._status

    def post(self, event: str) -> None:
        """An external event, for ``event`` monitors of the state now running."""
        self.events.add(event)

    @property
    def finished(self) -> bool:
        return self.state.final or self.state.name == SAFE_HOLD

    @property
    def contact_force(self) -> np.ndarray:
        return self.sensing.contact_force

    def expectations(self) -> dict:
        """What the metrics judge (the file's ``expect``): where the items must stand, and the force
        to rate (its axis, reference in N, the log's phase numbers of its states)."""
        expect, context = self.spec.expect, Context(self, None)
        placed = expect.get("placed", {"x": "wall", "y": "neighbour", "tolerance": 0.015})
        force = expect.get("force")
        if force is not None:
            force = {
                "axis": force["axis"],
                "reference": float(force["reference"](context)),
                "controlled": [self.state_names.index(name) for name in force["states"]],
                "contact": [self.state_names.index(name) for name in force["contact_states"]],
            }
        return {"placed": placed, "force": force}

    # --- states -----------------------------------------------------------------------------
    def _begin_item(self, index: int, t: float) -> None:
        self.item = ItemRecord(index, self.places[index], t)
        self.items.append(self.item)
        self.view.items_left = index + 1 < len(self.places)

    def _enter(self, name: str, feedback: Feedback) -> None:
        state = self.spec.safe_hold if name == SAFE_HOLD else self.spec.states[name]
        t = feedback.time
        self.transitions.append((t, name))
        log.info("t=%.3f can %d: %s", t, self.item.index, name)
        self.state, self.state_start = state, t
        self.events = self.view.events = set()
        self.view.move_done = self.view.reached = False  # a state without a move never reaches one
        context = Context(self, feedback)
        if state.task is not None:
            self.active = self.live[state.task]
        self.move, self.legs = None, []
        if state.joint_move is None:
            entry = self.outputs(self.active, feedback.q)
            self.entry = context.entry = Outputs(entry, self.active.spec.outputs)
            self.view.entry = entry
        for action in state.on_entry:
            self._act(action, context, feedback)
        if state.joint_move is None:
            self._set_constraints(state, entry, context)
            self._set_move(state, entry, context, t)
        else:
            self._set_joint_move(state, context, feedback)
        self.stateful: list = []
        index = self.active.spec.output_index
        self.monitors = [(tr, build_monitor(tr.when, context, index, self.stateful)) for tr in state.transitions]
        if state.final:
            self.outcome = state.outcome
        uses_base = bool(self.active.spec.uncertain_joints)
        self._decision = Decision(
            self.active, uses_base=uses_base, force=self.sensing.force_on_f2 if state.contact else None
        )
        self._status = Status(
            name,
            state.number,
            self.item.index,
            self.sensing.contact_force,
            self.gripper_on,
            self.finished,
            self.outcome,
        )

    def _fire(self, transition, feedback: Feedback, result: CycleResult | None) -> None:
        context = Context(self, feedback, result)
        for action in (*self.state.on_exit, *transition.do):
            self._act(action, context, feedback)
        if transition.fail is not None:
            self._fail(feedback, transition.fail(context))
        else:
            self._enter(transition.to, feedback)

    def _fail(self, feedback: Feedback, why: str) -> None:
        log.warning("t=%.3f can %d: %s; safe hold", feedback.time, self.item.index, why)
        self.item.failure = why
        self.outcome = why
        self._enter(SAFE_HOLD, feedback)

    def _act(self, action, context: Context, feedback: Feedback) -> None:
        kind = action.kind
        if kind == "vacuum":
            self.gripper_on = action.settings["on"].raw
            if not self.gripper_on and self.item.release_time is None:
                self.item.release_time = feedback.time
        elif kind == "tare":
            self.sensing.tare_now()
        elif kind == "record":
            for name, value in action.settings.items():
                self.item.values[name] = _kept(value(context))
        elif kind == "record_once":
            for name, value in action.settings.items():
                if name not in self.recorded:
                    self.recorded[name] = _kept(value(context))
        elif kind == "next_item":
            self._begin_item(self.item.index + 1, feedback.time)

    def _set_constraints(self, state: StateSpec, entry: np.ndarray, context: Context) -> None:
        bank, outputs = self.active.constraints, self.active.spec.outputs
        for spec in state.constraints:
            for output in outputs if spec.output == "all" else (spec.output,):
                reference = entry[outputs.index(output)]
                values = {key: value(context) for key, value in spec.settings.items()}
                bank.set(output, constraint_of(spec, values, output, reference, self.hold))

    def _set_move(self, state: StateSpec, entry: np.ndarray, context: Context, t: float) -> None:
        legs = []
        outputs = self.active.spec.outputs
        for leg in state.move:
            if isinstance(leg.to, dict):
                goal = entry.copy()
                for key, value in leg.to.items():
                    goal[outputs.index(key)] = value(context)
            else:
                goal = np.array(leg.to(context), dtype=float)
            legs.append(_leg(leg, unwrapped(goal, entry, outputs), context))
        if legs:
            first = legs.pop(0)
            self.move, self.leg_tolerance, self.legs = _begin_leg(entry, first, t), first[4], legs

    def _set_joint_move(self, state: StateSpec, context: Context, feedback: Feedback) -> None:
        move = state.joint_move
        controller = self.ik[move.task]
        chi_u = self.base.chi_u if controller.spec.uncertain_joints else None
        q = np.array(move.start(context), dtype=float)
        settle = 0.0 if move.settle is None else float(move.settle(context))
        postures = [
            o for o in (*controller.objectives, *self.live[move.task].objectives) if isinstance(o, PreferredPosture)
        ]
        aims = [posture.posture for posture in postures]
        for index, goal in enumerate(move.goals):
            start = self.outputs(controller, q, chi_u)
            context.start = Outputs(start, controller.spec.outputs)
            goal = unwrapped(np.array(goal(context), dtype=float), start, controller.spec.outputs)
            q = self.solve(controller, goal, q, chi_u, settle)
            if index == move.posture_goal:
                for posture in postures:
                    posture.set_posture(q)
        for posture, aim in zip(postures, aims):  # the model's solves of the next move start afresh
            if posture.chain is controller.chain:
                posture.set_posture(aim)
        self.move = MinJerk(feedback.q, q, feedback.time, float(move.time(context)))

    def solve(self, controller, goal: np.ndarray, start: np.ndarray, chi_u=None, settle: float = 0.0) -> np.ndarray:
        """Joints that put a task controller's outputs at ``goal``, its task iterated on the model from ``start``
        (``self.ik[task]``: its own controllers leave the live ones as they were); ``chi_u`` where it has the base.
        Once there, the iteration goes on for ``settle`` s, the task held while its null-space objectives act."""
        q = np.array(start, dtype=float)
        outputs = controller.spec.outputs
        for name, value in zip(outputs, goal):
            controller.constraints.set(name, hold_constraint(self.hold, name in ROTATIONAL, value))
        chi_u_dot = None if chi_u is None else np.zeros(len(chi_u))
        positions = [i for i, name in enumerate(outputs) if name not in ROTATIONAL]
        settle_steps, reached = round(settle / IK_STEP), None
        for step in range(IK_ITERATIONS + settle_steps):
            result = controller.step(q, chi_u, chi_u_dot, None, IK_STEP)
            if reached is None and np.abs(result.y[positions] - goal[positions]).max() < IK_TOLERANCE:
                reached = step
            if reached is not None and step - reached >= settle_steps:
                break
            q += result.qdot * IK_STEP
        return q

    def outputs(self, controller, q: np.ndarray, chi_u=None) -> np.ndarray:
        """The task's outputs at joints ``q`` (with the base at chi_u where the task has it uncertain)."""
        if chi_u is None and controller.spec.uncertain_joints:
            chi_u = self.base.chi_u
        return controller.chain.update(controller.chain.full_configuration(q, chi_u)).y.copy()


def _task_of(state: StateSpec) -> str:
    return state.task if state.task is not None else state.joint_move.task


def constraint_of(spec, values: dict, output: str, reference: float, hold: tuple[dict, dict]):
    """The constraint controller a ConstraintSpec describes, its settings ``values``; ``reference`` where a
    position-type one holds when the spec gives none (where the state began)."""
    if spec.kind == "hold":
        return hold_constraint(hold, output in ROTATIONAL, reference)
    if spec.kind == "velocity":
        return VelocityConstraint(values["velocity"])
    if spec.kind == "force":
        return ForceConstraint(force_reference=values["force"], M=values["M"], D=values["D"])
    if spec.kind == "impedance":
        return ImpedanceConstraint(
            M=values["M"],
            D=values["D"],
            K=values["K"],
            reference=values.get("reference", reference),
            reference_rate=0.0,
        )
    return PIConstraint(kp=values["kp"], ki=values["ki"], reference=values.get("reference", reference))


def _leg(leg, goal: np.ndarray, context) -> tuple:
    """A leg as the runtime keeps it: (goal, time or None, speed, least time, tolerance)."""
    if leg.time is not None:
        return goal, float(leg.time(context)), None, 0.0, leg.tolerance
    shortest = 0.0 if leg.min_time is None else float(leg.min_time(context))
    return goal, None, float(leg.speed(context)), shortest, leg.tolerance


def _begin_leg(start: np.ndarray, leg: tuple, t: float) -> MinJerk:
    """A leg's move from ``start``: over its time, or its distance at its speed (at least its least time)."""
    goal, seconds, speed, shortest, _ = leg
    return MinJerk(
        start, goal, t, seconds if seconds is not None else max(shortest, math.dist(start[:3], goal[:3]) / speed)
    )


def _close(outputs: np.ndarray, goal: np.ndarray, tolerance: float) -> bool:
    return bool(np.abs(outputs[:3] - goal[:3]).max() < tolerance)


def _kept(value):
    """A recorded value, copied so that later cycles do not change it."""
    return np.array(value, dtype=float) if isinstance(value, (np.ndarray, list, tuple)) else value
