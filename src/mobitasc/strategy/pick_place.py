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
in the gripper), and the episode reports why.
"""

from __future__ import annotations

import dataclasses
import enum
import logging
import math

import numpy as np

from mobitasc._kernels import SENSED_SIZE, sense_kernel, sensed_views
from mobitasc.estimation import BaseEstimator
from mobitasc.interface import Command, Feedback
from mobitasc.robots import ARM_JOINTS
from mobitasc.experiments.scenario import Scenario
from mobitasc.spatial import wrap_angle
from mobitasc.task.objectives import Manipulability, PlaneClearance, PreferredPosture
from mobitasc.task import CycleResult, ForceConstraint, ImpedanceConstraint, PIConstraint, TaskController, TaskSpec, VelocityConstraint
from mobitasc.task.presets import shelf_corner_task

log = logging.getLogger(__name__)

POINT_DOWN = (0.0, math.pi)  # theta, psi of the TCP pointing down (f2 z opposite to the reference z)
BASE_SENSORS = ("imu", "wheel", "camera")
TARE_TIME = 1.0  # s: out of contact the tare follows the plate reading this slowly, so a collision still shows
IK_STEP, IK_ITERATIONS, IK_TOLERANCE = 0.01, 2000, 1e-4  # s, -, m: the place task iterated on the model
MOVE_MIN_SPEED, MOVE_RESUME_TIME = 0.1, 0.1  # -, s: a slowed Cartesian move's clock (see PickAndPlace.step)
MIN_APPROACH_TIME = 0.25  # s: the shortest state-2 move (it also turns the TCP with the base's heading)
ESTIMATOR_PERIOD = 0.01  # s: the base estimate the controller uses is refreshed at the IMU rate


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
    Phase.RETURN: 1, Phase.PICK_APPROACH: 1, Phase.PICK_DESCEND: 1, Phase.PICK_LIFT: 1, Phase.TRANSPORT: 2, Phase.APPROACH: 2, Phase.CONTACT_Z: 3,
    Phase.CONTACT_Y: 4, Phase.CONTACT_X: 5, Phase.RELEASE: 6, Phase.RETRACT: 6, Phase.SAFE_HOLD: 0, Phase.DONE: 6,
}


CONTACT_PHASES = (Phase.CONTACT_Z, Phase.CONTACT_Y, Phase.CONTACT_X, Phase.RELEASE)
CARRYING = (Phase.TRANSPORT, Phase.APPROACH, Phase.CONTACT_Z, Phase.CONTACT_Y, Phase.CONTACT_X)  # the can must be held
PLACING = (Phase.APPROACH, *CONTACT_PHASES, Phase.RETRACT)  # the phases that need the base estimate


class MinJerk:
    """A minimum-jerk move between two vectors over ``duration`` s, on its own clock (started at t0)."""

    def __init__(self, start, goal, t0: float, duration: float):
        self.start, self.goal = np.asarray(start, float), np.asarray(goal, float)
        self.duration = max(duration, 1e-6)
        self._delta = self.goal - self.start
        self._clock, self._last = 0.0, t0  # s of the move done; when the clock was last advanced

    def at(self, t: float, speed: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """Advance the clock to time t at ``speed`` (1: real time, 0: held); the position and rate then."""
        self._clock = min(self._clock + speed * (t - self._last), self.duration)
        self._last = t
        s = self._clock / self.duration
        shape = s**3 * (10 - 15 * s + 6 * s * s)
        rate = speed * 30 * s * s * (1 - s) ** 2 / self.duration if 0.0 < s < 1.0 else 0.0
        return self.start + shape * self._delta, rate * self._delta

    def done(self) -> bool:
        return self._clock >= self.duration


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
    """The strategy: turns each cycle's feedback into a command."""

    def __init__(self, scenario: Scenario, robot_description):
        self.scenario = scenario
        self.strategy = scenario.strategy
        self.dt = scenario.sim.control_period
        robot = robot_description
        # Picking: the TCP relative to the arm's base frame (the stand does not move).
        self.pick = TaskController(
            TaskSpec(robot, o1="yumi_body", f1="yumi_body", o2="link_7_l", f2="tcp_l", controlled_joints=ARM_JOINTS),
            solver="qp",
        )
        # Placing: the TCP relative to the plate corner f1; the base pose is the uncertainty coordinate.
        self.place = TaskController(shelf_corner_task(robot), solver="qp")
        self.elbow = PlaneClearance(
            self.place.chain, "elbow_l", "plate", point=[0.0, 0.0, self.strategy.elbow_clearance], normal=[0, 0, 1],
            min_distance=0.0, gain=2.0,
        )
        self.place.add_objective(self.elbow)
        self.place.add_objective(PreferredPosture(self.place.chain, self.strategy.posture, self.strategy.posture_gain))
        if self.strategy.manipulability_gain > 0:
            self.place.add_objective(Manipulability(self.place.chain, "tcp_l", self.strategy.manipulability_gain))
        self.plate_mass = robot.link_mass("plate")  # what the F/T sensor carries
        cans = scenario.sim.scene.cans
        self.radius_max = cans.radius_range[1]
        self.height_range = cans.height_range
        stand = scenario.sim.scene.stand  # given relative to the arm's base: the pick task's f1
        self.pick_places = [
            np.array([stand.center[0] + (i - 0.5 * (cans.count - 1)) * cans.spacing, stand.center[1], stand.top]) for i in range(cans.count)
        ]
        self.estimator: BaseEstimator | None = None
        # What _sense keeps from cycle to cycle, views of one buffer for its compiled step (sense_kernel).
        self._sensed = np.zeros(SENSED_SIZE)
        views = sensed_views(self._sensed)
        self.chi_u = views["chi_u"]  # the base pose the controller uses (smoothed estimate)
        self.estimate = views["estimate"]  # the estimator's latest base pose
        self.chi_u_dot = views["chi_u_dot"]
        self.base_acceleration = views["base_acceleration"]
        self.next_estimate = 0.0
        self.force = views["force"]  # low-pass plate force (plate frame), N, inertia-compensated
        self._ft_last = views["ft_last"]  # the last three finite F/T forces: a median drops single spikes
        self._ft_last[:] = np.nan
        self._ft_count = 0
        self._no_wrench = np.empty(0)
        tau = self.strategy.force_filter
        self._force_alpha = 1.0 if tau <= 0 else min(1.0, self.dt / tau)
        self._tare_gain = min(1.0, self.dt / TARE_TIME)
        tau = self.strategy.pose_smoothing
        self._pose_gain = 1.0 if tau <= 0 else min(1.0, self.dt / tau)
        self.ft_missing = 0  # consecutive cycles without a finite F/T reading
        self.pose_sigma = math.inf  # m, the base estimate's position uncertainty (1 sigma)
        self.tare = views["tare"]
        self.contact_force = views["contact_force"]  # tared plate force (plate frame), N: what the can (or a collision) puts on the plate
        self.force_on_f2 = views["force_on_f2"]
        self.sliding_force = np.zeros(3)  # mean force while an xy search slides, before any contact: friction
        self.sliding_samples = 0
        self.phase = Phase.PICK_APPROACH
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
        self.active = self.pick
        self.last: CycleResult | None = None
        self.stand_posture: np.ndarray | None = None  # arm joints above the stand, after the first lift

    # --- sensors -> estimator -------------------------------------------------------------
    def start(self, feedback: Feedback) -> None:
        self.phase_start = feedback.time
        # Picking keeps the arm near the shape it starts in (above the stand): without a pull in the
        # null space the far cans drive the elbow into its limit, and the transport gets stuck there.
        self.pick.add_objective(PreferredPosture(self.pick.chain, feedback.q, self.strategy.posture_gain))
        self._begin_can(0, feedback.time)
        self._enter(Phase.PICK_APPROACH, feedback)

    def _sense(self, feedback: Feedback) -> None:
        for measurement in feedback.measurements:
            if measurement.sensor not in BASE_SENSORS:
                continue
            if self.estimator is None:
                # The filter starts from the first camera frame: the only absolute pose there is.
                if measurement.sensor == "camera" and np.all(np.isfinite(measurement.values)):
                    self.estimator = BaseEstimator(
                        self.scenario.estimator, self.scenario.estimator_method,
                        initial_pose=tuple(measurement.values), initial_time=measurement.t_capture,
                    )
                    self.chi_u[:] = measurement.values
                    self.estimate[:] = measurement.values
                continue
            self.estimator.push(measurement)
        if self.estimator is not None and feedback.time >= self.next_estimate - 1e-9:
            state = self.estimator.estimate(feedback.time)
            self.estimate[:2], self.estimate[2] = state.position, state.yaw
            self.chi_u_dot[:2], self.chi_u_dot[2] = state.velocity, state.yaw_rate
            self.base_acceleration[:] = state.acceleration
            self.pose_sigma = math.sqrt(max(state.covariance[0, 0], state.covariance[1, 1]))
            self.next_estimate = feedback.time + ESTIMATOR_PERIOD
        # The rest is one compiled call. Each camera frame corrects the estimate by a step; the
        # controller follows the estimate's rate at once and its corrections over pose_smoothing
        # seconds, so that a step does not jerk a can that is in contact. The F/T reading: the
        # median of the last three finite forces (drops single spikes), plus the plate's inertia
        # that the sensor also feels (reading -m a, added back in plate axes), low-passed; out of
        # contact, drift and what the inertia compensation misses go into the tare (slowly: a
        # sudden push does not). The contact force is the tared force; the force the environment
        # puts on f2 (the can) is minus the plate's share.
        wrench = feedback.wrench
        count = sense_kernel(
            self._no_wrench if wrench is None else np.asarray(wrench, dtype=float), self._sensed, self._ft_count, self.plate_mass,
            self._force_alpha, 0.0 if self.phase in CONTACT_PHASES else self._tare_gain, self._pose_gain, self.dt,
            self.estimator is not None,
        )
        if count < 0:
            self.ft_missing += 1
        else:
            self.ft_missing, self._ft_count = 0, count

    # --- constraints per phase ----------------------------------------------------------
    def _impedance(self, reference: float | None = None, rate: float = 0.0) -> ImpedanceConstraint:
        s = self.strategy
        return ImpedanceConstraint(M=s.impedance_mass, D=s.impedance_damping, K=s.impedance_stiffness, reference=reference, reference_rate=rate)

    def _rotation(self, reference: float | None = None) -> PIConstraint:
        return PIConstraint(kp=self.strategy.rotation_kp, ki=self.strategy.rotation_ki, reference=reference)

    def _hold_all(self, controller: TaskController, references) -> None:
        for name, value in zip(controller.spec.outputs, references):
            controller.constraints.set(name, self._impedance(value) if name in ("x", "y", "z") else self._rotation(value))

    def _begin_can(self, index: int, t: float) -> None:
        self.current = CanRecord(index=index, start_time=t)
        self.cans.append(self.current)

    def _enter(self, phase: Phase, feedback: Feedback) -> None:
        t = feedback.time
        self.transitions.append((t, phase.value))
        log.info("t=%.3f can %d: %s", t, self.current.index if self.current else -1, phase.value)
        self.phase, self.phase_start = phase, t
        s = self.strategy
        if phase == Phase.SAFE_HOLD:
            # Stop searching and rise a little with the task that was running (the can stays held).
            y = self._outputs(self.active, feedback)
            self._hold_all(self.active, y)
            goal = y.copy()
            goal[2] += s.retract_height
            self.move = MinJerk(y, goal, t, 1.0)
        elif phase == Phase.RETURN:
            # The stand is fixed to the arm's base: the pick task needs no base pose.
            self.move = MinJerk(feedback.q, self._solve(self.pick, self._pick_approach_goal(self._outputs_at(self.pick, self.stand_posture)), self.stand_posture), t, s.transport_time)
        elif phase == Phase.TRANSPORT:
            search, hover = self._search_and_hover()
            # The hover configuration solved from one that holds the can's bottom approach_clearance
            # above the plate: the approach's descent then stays in one family of solutions, away
            # from the limits near the plate. (Solved from the lower search start itself, the
            # family changed for some base poses, and the joint-space path from the stand swept
            # the held can through the plate's border: 2 cans lost in 100 episodes, none before.)
            above_search = search.copy()
            above_search[2] += s.approach_clearance - s.search_clearance
            self.move = MinJerk(feedback.q, self._solve_place(hover, self._solve_place(above_search)), t, s.transport_time)
        elif phase in (Phase.PICK_APPROACH, Phase.PICK_DESCEND, Phase.PICK_LIFT):
            self.active = self.pick
            y = self._outputs(self.pick, feedback)
            self.phase_origin[:] = y
            place = self.pick_places[self.current.index]
            if phase == Phase.PICK_APPROACH:
                self.move = MinJerk(y, self._pick_approach_goal(y), t, s.transport_time)
                self._hold_all(self.pick, y)
            elif phase == Phase.PICK_DESCEND:
                self.gripper_on = True
                self._hold_all(self.pick, y)
                self.pick.constraints.set("z", VelocityConstraint(-s.pick_speed))
                self.move = None
            else:
                # High enough that the held can (at most the largest height) clears the cans still standing.
                goal = y.copy()
                goal[2] = place[2] + 2 * self.height_range[1] + s.lift_height
                self.move = MinJerk(y, goal, t, s.lift_time)
                self._hold_all(self.pick, y)
        else:
            self.active = self.place
            y = self._outputs(self.place, feedback)
            self.phase_origin[:] = y
            if phase == Phase.APPROACH:
                search, hover = self._search_and_hover()
                self.move = self._approach_move(y, self._unwrapped(hover, y), t)
                self.descent_goal = self._unwrapped(search, y)
                self._hold_all(self.place, y)
            elif phase == Phase.CONTACT_Z:
                self.tare[:] = self.force  # the plate's reading just before the can touches it
                self.move = None
                self._hold_all(self.place, y)
                self.place.constraints.set("z", VelocityConstraint(-s.search_speed_z))
            elif phase in (Phase.CONTACT_Y, Phase.CONTACT_X):
                self.sliding_force[:] = 0.0
                self.sliding_samples = 0
            if phase == Phase.CONTACT_Y:
                self.place.constraints.set("z", ForceConstraint(force_reference=-s.force_reference_z, M=s.impedance_mass, D=s.force_damping))
                self.place.constraints.set("y", VelocityConstraint(-s.search_speed_xy))
            elif phase == Phase.CONTACT_X:
                self.place.constraints.set("y", ForceConstraint(force_reference=s.hold_force_xy, M=s.impedance_mass, D=s.force_damping))
                self.place.constraints.set("x", VelocityConstraint(-s.search_speed_xy))
            elif phase == Phase.RELEASE:
                self.place.constraints.set("x", self._impedance(y[0]))
                self.current.placed_position = y[:3].copy()
                self.current.release_time = t
                self.gripper_on = False
            elif phase == Phase.RETRACT:
                self._hold_all(self.place, y)
                goal = y.copy()
                # Up to where the transport came down from: the joint-space return starts above every can.
                goal[2] = max(y[2] + s.retract_height, self._hover_height())
                self.move = MinJerk(y, goal, t, s.lift_time)
            elif phase == Phase.DONE:
                self._hold_all(self.place, y)
                self.move = None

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
        return self._unwrapped(np.array([place[0], place[1], above, y[3], *POINT_DOWN]), y)

    def _solve_place(self, goal: np.ndarray, start: np.ndarray | None = None) -> np.ndarray:
        """Arm joints that put the place outputs at ``goal`` for the base where it is estimated now,
        solved from ``start`` (default the preferred posture): see :meth:`_solve`."""
        q = np.array(self.strategy.posture if start is None else start, dtype=float)
        return self._solve(self.place, self._unwrapped(goal, self._outputs_at(self.place, q)), q)

    def _solve(self, controller: TaskController, goal: np.ndarray, start: np.ndarray) -> np.ndarray:
        """Arm joints that put ``controller``'s outputs at ``goal`` (angles within pi of those at ``start``).

        The task itself (same constraints, limits and null-space objectives; the place task with
        the base standing where it is estimated now) iterated on the model from ``start``, so the
        solution lies in its family. Falls back to the last configuration when the iterations end
        before the tolerance.
        """
        q = np.array(start, dtype=float)
        self._hold_all(controller, goal)
        chi_u, chi_u_dot = (self.chi_u, np.zeros(3)) if controller is self.place else (None, None)
        for _ in range(IK_ITERATIONS):
            result = controller.step(q, chi_u, chi_u_dot, None, IK_STEP)
            if np.abs(result.y[:3] - goal[:3]).max() < IK_TOLERANCE:
                break
            q += result.qdot * IK_STEP
        return q

    def _outputs_at(self, controller: TaskController, q: np.ndarray) -> np.ndarray:
        chi_u = self.chi_u if controller is self.place else None
        return controller.chain.update(controller.chain.full_configuration(q, chi_u)).y.copy()

    def _outputs(self, controller: TaskController, feedback: Feedback) -> np.ndarray:
        return self._outputs_at(controller, feedback.q)

    @staticmethod
    def _unwrapped(goal: np.ndarray, start: np.ndarray) -> np.ndarray:
        """The goal's angles moved by whole turns to lie within pi of the start (shortest way)."""
        goal = goal.copy()
        for i in (3, 4, 5):
            goal[i] = start[i] + wrap_angle(goal[i] - start[i])
        return goal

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

    def _fail(self, feedback: Feedback, why: str) -> None:
        log.warning("t=%.3f can %d: %s; safe hold", feedback.time, self.current.index, why)
        self.current.failure = why
        self.outcome = why
        self._enter(Phase.SAFE_HOLD, feedback)

    # --- the cycle ----------------------------------------------------------------------
    def step(self, feedback: Feedback) -> Command:
        self._sense(feedback)
        t, s = feedback.time, self.strategy
        elapsed = t - self.phase_start
        phase = self.phase
        if phase not in (Phase.SAFE_HOLD, Phase.DONE):
            fx, fy, fz = self.contact_force.tolist()
            peak = max(abs(fx), abs(fy), abs(fz))
            if peak > s.safety_force:
                self._fail(feedback, f"force {peak:.1f} N above the safety limit {s.safety_force} N")
            elif phase in CARRYING and not feedback.gripper_holding:
                self._fail(feedback, f"the can was lost in {phase.value}")
            elif self.ft_missing >= s.ft_loss_cycles:
                self._fail(feedback, f"F/T reading lost for {self.ft_missing} cycles")
            elif phase in PLACING and self.pose_sigma > s.pose_sigma_limit:
                self._fail(feedback, f"base estimate lost: position sigma {1000 * self.pose_sigma:.0f} mm above {1000 * s.pose_sigma_limit:.0f} mm")
            elif elapsed > s.state_timeout:
                self._fail(feedback, f"timeout in {phase.value} after {elapsed:.1f} s")
        phase = self.phase
        if phase in (Phase.RETURN, Phase.TRANSPORT):  # joint-space moves: the robot's own position control
            reference, rate = self.move.at(t)
            if self.move.done() and np.abs(feedback.q - self.move.goal).max() < 0.01:
                if phase == Phase.RETURN:
                    self._enter(Phase.PICK_DESCEND, feedback)
                else:
                    self._enter(Phase.APPROACH, feedback)
            return Command(qdot=rate + 5.0 * (reference - feedback.q), gripper_on=self.gripper_on)
        controller = self.active
        if self.move is not None:
            # A move the arm cannot follow (the solver had to relax the outputs last cycle: a
            # singularity or the joint limits ahead) slows down, else the outputs drift off the path:
            # its clock runs at half the speed per relaxed cycle (never below MOVE_MIN_SPEED, so it
            # still ends), and takes up real time again over MOVE_RESUME_TIME.
            if controller.solver.softened:
                self.move_speed = max(MOVE_MIN_SPEED, 0.5 * self.move_speed)
            else:
                self.move_speed = min(1.0, self.move_speed + self.dt / MOVE_RESUME_TIME)
            controller.constraints.track(*self.move.at(t, self.move_speed))
        chi_u = self.chi_u if controller is self.place else None
        chi_u_dot = self.chi_u_dot if controller is self.place else None
        force = self.force_on_f2 if phase in CONTACT_PHASES else None
        result = self.last = controller.step(feedback.q, chi_u, chi_u_dot, force, self.dt)
        outputs = result.y
        travelled = abs(outputs[2] - self.phase_origin[2])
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
            elif self.estimator is None:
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
            if self.contact_force[2] < s.contact_force_z:
                self._enter(Phase.CONTACT_Y, feedback)
            elif travelled > s.search_distance_z:
                self._fail(feedback, f"no z contact within {s.search_distance_z} m")
        elif phase in (Phase.CONTACT_Y, Phase.CONTACT_X):
            axis, name = (1, "y") if phase == Phase.CONTACT_Y else (0, "x")
            if elapsed < s.sliding_window:
                self.sliding_samples += 1
                self.sliding_force += (self.contact_force - self.sliding_force) / self.sliding_samples
            elif abs(self.contact_force[axis] - self.sliding_force[axis]) > s.contact_force_xy:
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
        return Command(qdot=result.qdot, gripper_on=self.gripper_on)

    @staticmethod
    def _close(outputs: np.ndarray, goal: np.ndarray, tolerance: float = 0.005) -> bool:
        return bool(np.abs(outputs[:3] - goal[:3]).max() < tolerance)

    @property
    def finished(self) -> bool:
        return self.phase in (Phase.DONE, Phase.SAFE_HOLD)
