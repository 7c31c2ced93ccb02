"""Pick-and-place on a moving base: the paper's six-state strategy (Fig. 5) as a state machine.

Each state is a set of constraints on two task specifications: the TCP relative to the arm's
base (picking from the fixed stand) and the TCP relative to the plate corner f1, with the base
pose as uncertainty coordinate (placing on the moving shelf). The controller uses only what the
hardware gives: joint positions, the F/T wrench of the plate, the gripper's vacuum signal and the
estimator's base pose; the simulator's truth is read only for the metrics.

Paper states and ours:
1. pick up the item: PICK_APPROACH (for the first can: above its known place), or RETURN (for the
   second can on: a joint-space move, the robot's own position control, to above the can's known
   place, solved on the model near the arm's posture after the first lift),
   PICK_DESCEND (guarded, until the vacuum holds: the can's height is unknown; where it takes hold
   tells how far the can reaches below the cup, which sets where the z search starts), PICK_LIFT;
2. go close to the plate: TRANSPORT (a joint-space move to the arm configuration that holds the can
   above the search start for the base pose estimated then, solved on the model near the preferred
   posture: a Cartesian path from the stand can end against a joint limit, with the elbow on the
   wrong side), then APPROACH in f1, following the base: level at the hover height (the held can
   clears the tallest can that may stand on the plate) to above the search start, then down to it;
3. move to contact in z: CONTACT_Z (velocity search down; x, y impedance; rotations PI) until the
   plate's z force falls below ``contact_force_z``;
4. z force-controlled at ``force_reference_z``, velocity search in -y (the wall, or the previous
   can) until |F_y| rises ``contact_force_xy`` above its sliding level: CONTACT_Y. The sliding
   level (friction with the plate and a neighbour) is F_y averaged over the first
   ``sliding_window`` seconds of the search, which starts far enough from any wall;
5. velocity search in -x (the other wall): CONTACT_X. The paper holds y by impedance here; we hold
   it by force at ``hold_force_xy`` against the neighbour: under impedance a millimetre of
   base-estimate error presses it with newtons, and the friction of the sliding can then spins the
   neighbour, which rolls the can beyond it off the wall;
6. release the item: RELEASE, RETRACT (up to the height the transport ended at); then the next can, or DONE.
A search that finds nothing within its distance, a state that outlasts its timeout, a force
above the safety limit, a lost F/T sensor or, while placing, a base estimate too uncertain ends in SAFE_HOLD: searches stop, the TCP retracts and holds (the can stays
in the gripper), and the episode reports why (:mod:`mobitasc.strategy.safety`).

This module is the states and their transitions. Each cycle of :func:`mobitasc.loop.cycle` it
decides (:meth:`~PickAndPlace.decide`: the F/T front end :mod:`~mobitasc.strategy.sensing`, the
safety checks, the task and its constraints) and, on the solved task's outputs, concludes
(:meth:`~PickAndPlace.conclude`: the transitions). The moves are :mod:`~mobitasc.strategy.moves`, the joint-space targets
:mod:`~mobitasc.strategy.joint_goals`, what it knows of the stand and the cans
:mod:`~mobitasc.strategy.knowledge`; the base estimate comes from the loop's tracker.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math

import numpy as np

from mobitasc.estimation.tracker import EstimatorTracker
from mobitasc.interface import Feedback
from mobitasc.loop import Decision, Status
from mobitasc.strategy.config import StrategyConfig
from mobitasc.strategy.joint_goals import JointGoals, unwrapped
from mobitasc.strategy.knowledge import WorldKnowledge
from mobitasc.strategy.moves import MinJerk, paced
from mobitasc.strategy.safety import SafetyMonitor
from mobitasc.strategy.sensing import ForceSensing
from mobitasc.strategy.tasks import hold_all, impedance, pick_controller, place_controller
from mobitasc.task import CycleResult, ForceConstraint, TaskController, VelocityConstraint

log = logging.getLogger(__name__)

POINT_DOWN = (0.0, math.pi)  # theta, psi of the TCP pointing down (f2 z opposite to the reference z)
MIN_APPROACH_TIME = 0.25  # s: the shortest state-2 move (it also turns the TCP with the base's heading)
JOINT_MOVE_GAIN = 5.0  # 1/s: a joint-space move's position feedback (the robot's own position control)


class Phase(enum.Enum):
    RETURN = "return"
    PICK_APPROACH = "pick_approach"
    PICK_DESCEND = "pick_descend"
    PICK_LIFT = "pick_lift"
    TRANSPORT = "transport"
    APPROACH = "approach"
    CONTACT_Z = "contact_z"
    CONTACT_Y = "contact_y"
    CONTACT_X = "contact_x"
    RELEASE = "release"
    RETRACT = "retract"
    SAFE_HOLD = "safe_hold"
    DONE = "done"


PAPER_STATE = {
    Phase.RETURN: 1,
    Phase.PICK_APPROACH: 1,
    Phase.PICK_DESCEND: 1,
    Phase.PICK_LIFT: 1,
    Phase.TRANSPORT: 2,
    Phase.APPROACH: 2,
    Phase.CONTACT_Z: 3,
    Phase.CONTACT_Y: 4,
    Phase.CONTACT_X: 5,
    Phase.RELEASE: 6,
    Phase.RETRACT: 6,
    Phase.SAFE_HOLD: 0,
    Phase.DONE: 6,
}


CONTACT_PHASES = (Phase.CONTACT_Z, Phase.CONTACT_Y, Phase.CONTACT_X, Phase.RELEASE)
CARRYING = (Phase.TRANSPORT, Phase.APPROACH, Phase.CONTACT_Z, Phase.CONTACT_Y, Phase.CONTACT_X)  # the can must be held
PLACING = (Phase.APPROACH, *CONTACT_PHASES, Phase.RETRACT)  # the phases that need the base estimate
JOINT_MOVES = (Phase.RETURN, Phase.TRANSPORT)  # the robot's own position control, no task


@dataclasses.dataclass
class CanRecord:
    """What the controller knows and did for one can (controller side, no truth)."""

    index: int
    start_time: float
    placed_position: np.ndarray | None = None  # TCP in f1 at the release (the can's centre, top)
    # TCP to the held can's bottom (m), from where the vacuum took hold: the can then stood on the
    # stand, and the weld keeps that offset. An upper bound of its height, by the cup's capture gap.
    reach: float | None = None
    release_time: float | None = None
    failure: str | None = None


class PickAndPlace:
    """The strategy: each cycle's task and constraints from the feedback and the base estimate."""

    def __init__(self, strategy: StrategyConfig, knowledge: WorldKnowledge, robot_description, dt: float):
        self.strategy = strategy
        self.knowledge = knowledge
        self.robot = robot_description
        self.dt = dt
        self.pick: TaskController | None = None  # built at the start: it prefers the arm's first posture
        self.place = place_controller(robot_description, strategy)
        self.goals: JointGoals | None = None
        self.sensing = ForceSensing(robot_description.link_mass("plate"), dt, strategy.force_filter)
        self.safety = SafetyMonitor(strategy)
        self.radius_max = knowledge.radius_max
        self.height_range = knowledge.can_height_range
        self.pick_places = knowledge.pick_places
        self.base: EstimatorTracker | None = None  # the loop's tracker, handed over each cycle
        self.sliding_force = np.zeros(3)  # mean force while an xy search slides, before any contact: friction
        self.sliding_samples = 0
        self.phase = Phase.PICK_APPROACH
        self.paper_state = PAPER_STATE[self.phase]
        self.phase_start = 0.0
        self.phase_origin = np.zeros(6)  # outputs when the phase began
        self.move: MinJerk | None = None
        self.move_speed = 1.0  # of the move's clock against real time
        self.descent_goal: np.ndarray | None = None  # where the approach's second leg goes: down to the search start
        self.cans: list[CanRecord] = []
        self.current: CanRecord | None = None
        self.gripper_on = False
        self.outcome = "running"
        self.transitions: list[tuple[float, str]] = []
        self.active: TaskController | None = None
        self.last: CycleResult | None = None
        self.stand_posture: np.ndarray | None = None  # arm joints above the stand, after the first lift

    @property
    def contact_force(self) -> np.ndarray:
        return self.sensing.contact_force

    @property
    def finished(self) -> bool:
        return self.phase in (Phase.DONE, Phase.SAFE_HOLD)

    def start(self, feedback: Feedback) -> None:
        # Picking keeps the arm near the shape it starts in (above the stand): without a pull in the
        # null space the far cans drive the elbow into its limit, and the transport gets stuck there.
        self.pick = self.active = pick_controller(self.robot, self.strategy, feedback.q)
        self.goals = JointGoals(self.robot, self.strategy, feedback.q)
        self.phase_start = feedback.time
        self._begin_can(0, feedback.time)
        self._enter(Phase.PICK_APPROACH, feedback)

    # --- the cycle ----------------------------------------------------------------------
    def decide(self, feedback: Feedback, base: EstimatorTracker) -> Decision:
        """This cycle's task: the F/T reading taken, the safety checked, the move advanced."""
        self.base = base
        self.sensing.update(feedback.wrench, base.chi_u[2], base.acceleration, self.phase in CONTACT_PHASES)
        t, phase = feedback.time, self.phase
        if phase not in (Phase.SAFE_HOLD, Phase.DONE):
            why = self.safety.violation(
                phase.value,
                t - self.phase_start,
                self.sensing.contact_force,
                phase in CARRYING,
                feedback.gripper_holding,
                self.sensing.missing,
                phase in PLACING,
                base.pose_sigma,
            )
            if why is not None:
                self._fail(feedback, why)
        phase = self.phase
        if phase in JOINT_MOVES:
            reference, rate = self.move.at(t)
            return Decision(None, qdot=rate + JOINT_MOVE_GAIN * (reference - feedback.q))
        controller = self.active
        if self.move is not None:
            self.move_speed = paced(self.move_speed, controller.solver.softened, self.dt)
            controller.constraints.track(*self.move.at(t, self.move_speed))
        return self._decision

    def conclude(self, feedback: Feedback, result: CycleResult | None) -> Status:
        """The transitions, on the solved task's outputs (``result``; None after a joint-space move)."""
        t, s, phase = feedback.time, self.strategy, self.phase
        if result is None:
            if self.move.done() and np.abs(feedback.q - self.move.goal).max() < 0.01:
                self._enter(Phase.PICK_DESCEND if phase == Phase.RETURN else Phase.APPROACH, feedback)
            return self._status
        self.last = result
        elapsed = t - self.phase_start
        outputs = result.y
        travelled = abs(outputs[2] - self.phase_origin[2])
        contact_force = self.sensing.contact_force
        if phase == Phase.PICK_APPROACH and self.move.done() and self._close(outputs, self.move.goal):
            self._enter(Phase.PICK_DESCEND, feedback)
        elif phase == Phase.PICK_DESCEND:
            if feedback.gripper_holding:
                self.current.reach = outputs[2] - self.pick_places[self.current.index][2]
                self._enter(Phase.PICK_LIFT, feedback)
            elif travelled > self.height_range[1] - self.height_range[0] + 0.05:
                self._fail(feedback, f"no can to pick within {travelled:.3f} m of descent")
        elif phase == Phase.PICK_LIFT and self.move.done():
            if not feedback.gripper_holding:
                self._fail(feedback, "the can was lost while lifting")
            elif not self.base.started:
                self._fail(feedback, "no base estimate: no camera frame has arrived")
            else:
                if self.stand_posture is None:
                    self.stand_posture = feedback.q.copy()
                self._enter(Phase.TRANSPORT, feedback)
        elif phase == Phase.APPROACH and self.move.done() and self._close(outputs, self.move.goal):
            if self.descent_goal is not None:
                self.move = self._approach_move(self.move.goal, self.descent_goal, t)
                self.descent_goal = None
            else:
                self._enter(Phase.CONTACT_Z, feedback)
        elif phase == Phase.CONTACT_Z:
            if contact_force[2] < s.contact_force_z:
                self._enter(Phase.CONTACT_Y, feedback)
            elif travelled > s.search_distance_z:
                self._fail(feedback, f"no z contact within {s.search_distance_z} m")
        elif phase in (Phase.CONTACT_Y, Phase.CONTACT_X):
            axis, name = (1, "y") if phase == Phase.CONTACT_Y else (0, "x")
            if elapsed < s.sliding_window:
                self.sliding_samples += 1
                self.sliding_force += (contact_force - self.sliding_force) / self.sliding_samples
            elif abs(contact_force[axis] - self.sliding_force[axis]) > s.contact_force_xy:
                self._enter(Phase.CONTACT_X if phase == Phase.CONTACT_Y else Phase.RELEASE, feedback)
            elif abs(outputs[axis] - self.phase_origin[axis]) > s.search_distance_xy:
                self._fail(feedback, f"no {name} contact within {s.search_distance_xy} m")
        elif phase == Phase.RELEASE and not feedback.gripper_holding and elapsed > 0.2:
            self._enter(Phase.RETRACT, feedback)
        elif phase == Phase.RETRACT and self.move.done():
            following = self.current.index + 1
            if following < len(self.pick_places):
                self._begin_can(following, t)
                self._enter(Phase.RETURN, feedback)
            else:
                self.outcome = "ok"
                self._enter(Phase.DONE, feedback)
        return self._status

    # --- the states ---------------------------------------------------------------------
    def _begin_can(self, index: int, t: float) -> None:
        self.current = CanRecord(index=index, start_time=t)
        self.cans.append(self.current)

    def _enter(self, phase: Phase, feedback: Feedback) -> None:
        t = feedback.time
        self.transitions.append((t, phase.value))
        log.info("t=%.3f can %d: %s", t, self.current.index if self.current else -1, phase.value)
        self.phase, self.phase_start, self.paper_state = phase, t, PAPER_STATE[phase]
        self._set_up(phase, feedback)
        # What a task-space cycle decides, and the status, change only here (built once per state).
        force = self.sensing.force_on_f2 if phase in CONTACT_PHASES else None
        self._decision = Decision(self.active, uses_base=self.active is self.place, force=force)
        self._status = Status(
            phase,
            self.paper_state,
            self.current.index,
            self.sensing.contact_force,
            self.gripper_on,
            self.finished,
            self.outcome,
        )

    def _set_up(self, phase: Phase, feedback: Feedback) -> None:
        """The constraints and the move of the state just entered."""
        t, s = feedback.time, self.strategy
        if phase == Phase.SAFE_HOLD:
            # Stop searching and rise a little with the task that was running (the can stays held).
            y = self._outputs(self.active, feedback)
            hold_all(self.active, y, s)
            goal = y.copy()
            goal[2] += s.retract_height
            self.move = MinJerk(y, goal, t, 1.0)
        elif phase == Phase.RETURN:
            # The stand is fixed to the arm's base: the pick task needs no base pose.
            goal = self._pick_approach_goal(self.goals.pick_outputs(self.stand_posture))
            self.move = MinJerk(feedback.q, self.goals.solve_pick(goal, self.stand_posture), t, s.transport_time)
        elif phase == Phase.TRANSPORT:
            search, hover = self._search_and_hover()
            # The hover configuration solved from one that holds the can's bottom approach_clearance
            # above the plate: the approach's descent then stays in one family of solutions, away
            # from the limits near the plate. (Solved from the lower search start itself, the
            # family changed for some base poses, and the joint-space path from the stand swept
            # the held can through the plate's border: 2 cans lost in 100 episodes, none before.)
            above_search = search.copy()
            above_search[2] += s.approach_clearance - s.search_clearance
            chi_u = self.base.chi_u
            self.move = MinJerk(
                feedback.q,
                self.goals.solve_place(hover, chi_u, self.goals.solve_place(above_search, chi_u)),
                t,
                s.transport_time,
            )
        elif phase in (Phase.PICK_APPROACH, Phase.PICK_DESCEND, Phase.PICK_LIFT):
            self.active = self.pick
            y = self._outputs(self.pick, feedback)
            self.phase_origin[:] = y
            place = self.pick_places[self.current.index]
            if phase == Phase.PICK_APPROACH:
                self.move = MinJerk(y, self._pick_approach_goal(y), t, s.transport_time)
                hold_all(self.pick, y, s)
            elif phase == Phase.PICK_DESCEND:
                self.gripper_on = True
                hold_all(self.pick, y, s)
                self.pick.constraints.set("z", VelocityConstraint(-s.pick_speed))
                self.move = None
            else:
                # High enough that the held can (at most the largest height) clears the cans still standing.
                goal = y.copy()
                goal[2] = place[2] + 2 * self.height_range[1] + s.lift_height
                self.move = MinJerk(y, goal, t, s.lift_time)
                hold_all(self.pick, y, s)
        else:
            self._enter_place_phase(phase, feedback)

    def _enter_place_phase(self, phase: Phase, feedback: Feedback) -> None:
        t, s = feedback.time, self.strategy
        self.active = self.place
        y = self._outputs(self.place, feedback)
        self.phase_origin[:] = y
        if phase == Phase.APPROACH:
            search, hover = self._search_and_hover()
            self.move = self._approach_move(y, unwrapped(hover, y), t)
            self.descent_goal = unwrapped(search, y)
            hold_all(self.place, y, s)
        elif phase == Phase.CONTACT_Z:
            self.sensing.tare_now()
            self.move = None
            hold_all(self.place, y, s)
            self.place.constraints.set("z", VelocityConstraint(-s.search_speed_z))
        elif phase in (Phase.CONTACT_Y, Phase.CONTACT_X):
            self.sliding_force[:] = 0.0
            self.sliding_samples = 0
        if phase == Phase.CONTACT_Y:
            self.place.constraints.set(
                "z", ForceConstraint(force_reference=-s.force_reference_z, M=s.impedance_mass, D=s.force_damping)
            )
            self.place.constraints.set("y", VelocityConstraint(-s.search_speed_xy))
        elif phase == Phase.CONTACT_X:
            self.place.constraints.set(
                "y", ForceConstraint(force_reference=s.hold_force_xy, M=s.impedance_mass, D=s.force_damping)
            )
            self.place.constraints.set("x", VelocityConstraint(-s.search_speed_xy))
        elif phase == Phase.RELEASE:
            self.place.constraints.set("x", impedance(s, y[0]))
            self.current.placed_position = y[:3].copy()
            self.current.release_time = t
            self.gripper_on = False
        elif phase == Phase.RETRACT:
            hold_all(self.place, y, s)
            goal = y.copy()
            # Up to where the transport came down from: the joint-space return starts above every can.
            goal[2] = max(y[2] + s.retract_height, self._hover_height())
            self.move = MinJerk(y, goal, t, s.lift_time)
        elif phase == Phase.DONE:
            hold_all(self.place, y, s)
            self.move = None

    def _fail(self, feedback: Feedback, why: str) -> None:
        log.warning("t=%.3f can %d: %s; safe hold", feedback.time, self.current.index, why)
        self.current.failure = why
        self.outcome = why
        self._enter(Phase.SAFE_HOLD, feedback)

    # --- where the moves go -------------------------------------------------------------
    def _approach_move(self, start: np.ndarray, goal: np.ndarray, t: float) -> MinJerk:
        """A state-2 move in f1 at approach_speed on average: the level leg is often only the few
        centimetres the base drove during the transport, the descent a dozen."""
        distance = math.dist(start[:3], goal[:3])
        return MinJerk(start, goal, t, max(MIN_APPROACH_TIME, distance / self.strategy.approach_speed))

    def _pick_approach_goal(self, y: np.ndarray) -> np.ndarray:
        """Pick outputs above the current can's place, the cup clear of the tallest can; the TCP's yaw
        as in the pick outputs ``y``, the angles within pi of them."""
        place = self.pick_places[self.current.index]
        above = place[2] + self.height_range[1] + self.strategy.approach_clearance
        return unwrapped(np.array([place[0], place[1], above, y[3], *POINT_DOWN]), y)

    def _outputs(self, controller: TaskController, feedback: Feedback) -> np.ndarray:
        """The live task's outputs at the feedback's joints (the place task with the base at chi_u)."""
        chi_u = self.base.chi_u if controller is self.place else None
        return controller.chain.update(controller.chain.full_configuration(feedback.q, chi_u)).y.copy()

    def _search_start(self) -> np.ndarray:
        """Above the plate, beyond the wall at x = 0 and beyond the previous can (or the wall y = 0)."""
        s = self.strategy
        clear = self.radius_max + s.approach_margin
        previous = [c.placed_position for c in self.cans if c.placed_position is not None]
        y = clear if not previous else previous[-1][1] + self.radius_max + clear
        # Reached straight down from the hover height, inside the borders, with the can's bottom
        # search_clearance above the plate: the guarded z search is short.
        z = self.current.reach + s.search_clearance
        return np.array([clear, y, z])

    def _search_and_hover(self) -> tuple[np.ndarray, np.ndarray]:
        """Place outputs where state 2 ends (the search start, TCP pointing down) and above it at the hover height."""
        search = np.r_[self._search_start(), 0.0, POINT_DOWN]
        hover = search.copy()
        hover[2] = self._hover_height()
        return search, hover

    def _hover_height(self) -> float:
        """TCP height in f1 at which the held can's bottom clears the tallest can that may stand on the plate."""
        return 2 * self.height_range[1] + self.strategy.approach_clearance

    @staticmethod
    def _close(outputs: np.ndarray, goal: np.ndarray, tolerance: float = 0.005) -> bool:
        return bool(np.abs(outputs[:3] - goal[:3]).max() < tolerance)
