"""The simulated world: physics at 500 Hz, the controller's exchange every 4 ms, sensors at their rates.

:class:`SimWorld` owns the MuJoCo model and data, the base drive, the joint servo, the sensors and
the vacuum gripper (sim.gripper); what it writes before each physics step is sim.step_inputs', its
truth sim.truth's, its configuration sim.config's. :class:`SimRobot` is the :class:`~mobitasc.interface.RobotInterface` the
controller uses: it sees only :class:`~mobitasc.interface.Feedback` (arm joint positions, the
measurements whose arrival time has passed, the latest F/T reading, the vacuum flag). The truth
(:meth:`SimWorld.truth`, the truth log) is for tests and metrics and never reaches the controller.

The F/T reading is the wrench the plate puts on the sensor, in the plate frame, torque about the
sensor's top face: the plate's own weight reads fz = -m g, a can pressed down makes fz more
negative (the paper's contact threshold of -4 N), and the episode's offset is to be tared.
Physics steps at 2 ms (``scene.timestep``); in each 4 ms period the base state is written, sensors
that are due sample, and after the last step the F/T sensor and the gripper are read and the
measurements whose ``t_arrival`` has passed are delivered.

Usage::

    robot = SimRobot(SimConfig(arrangement="arm_fixed"), seed=7)
    feedback = robot.start()
    feedback = robot.exchange(Command(qdot=np.zeros(7)))
    truth = robot.world.truth()  # never given to the controller
    export_episode(robot.world, "runs/episode")  # LOG.csv and TRUTH.csv (mobitasc.sim.export)
"""

from __future__ import annotations

import heapq
import math
import sys

import mujoco
import numpy as np

from mobitasc.errors import SimConfigError
from mobitasc.fields import Range
from mobitasc.interface import Command, Feedback, Measurement, RobotInterface
from mobitasc.jit import choose
from mobitasc.robots import ARM_JOINTS, load_arrangement
from mobitasc.sim._kernels import all_finite, any_greater
from mobitasc.sim.base_drive import BaseDrive, WheelKinematics
from mobitasc.sim.config import HOME, PATHS, SimConfig
from mobitasc.sim.faults import FaultInjector
from mobitasc.sim.gripper import GripperConfig, VacuumGripper
from mobitasc.sim.paths import BasePath, make_path
from mobitasc.sim.safety import SafetyMonitor
from mobitasc.sim.scene import CAN_BITS, build_scene
from mobitasc.sim.sensors import Camera, ForceTorque, Imu, WheelEncoder, plate_wrench_step
from mobitasc.sim.servo import JointServo
from mobitasc.sim.step_inputs import StepInputs
from mobitasc.sim.truth import Truth, TruthReader

__all__ = ["HOME", "PATHS", "GripperConfig", "SimConfig", "SimRobot", "SimWorld", "Truth"]


def every_finite(values: np.ndarray) -> bool:
    return bool(np.isfinite(values).all())


def some_greater(a: np.ndarray, b: np.ndarray) -> bool:
    return bool((a > b).any())


_all_finite = choose(all_finite, every_finite)
_any_greater = choose(any_greater, some_greater)


class SimWorld:
    """One episode of the simulated world, reproducible from its seed."""

    def __init__(
        self,
        config: SimConfig = SimConfig(),
        seed: int = 0,
        path: BasePath | None = None,
    ):
        self.config = config
        self.seed = seed
        self.robot = load_arrangement(config.arrangement)
        # One stream per random part, so that changing one part's use of randomness leaves the others.
        cans_seed, path_seed, *self._sensor_seeds = np.random.SeedSequence(seed).spawn(6)
        self.scene = build_scene(self.robot, config.arrangement, config.scene, np.random.default_rng(cans_seed))
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.dt = config.scene.timestep
        self.substeps = round(config.control_period / self.dt)
        self.control_period = config.control_period
        self.path = path if path is not None else make_path(config, np.random.default_rng(path_seed))
        # The stream after the world's six and the fault injector's (spawn key 6): theirs stay untouched.
        start_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(7,)))
        self.start_offset = config.start_pose.draw(start_rng)  # (x, y, yaw) from the nominal start
        self.drive = BaseDrive(
            config.base,
            self.path,
            config.initial_base_pose,
            self.dt,
            self.start_offset,
        )
        self.wheels = WheelKinematics(config.base.wheel_positions, config.base.wheel_radius)

        robot, scene = self.robot, self.scene
        arm = robot.joint_indices(ARM_JOINTS)
        home = np.array(config.arm_home, float)
        for name, value, lo, hi in zip(ARM_JOINTS, home, robot.position_lower[arm], robot.position_upper[arm]):
            allowed = Range(lo, hi, "rad")
            if not allowed.contains(value):
                raise SimConfigError(f"arm_home[{name}]: {value!r} is not allowed; expected {allowed.allowed()}")
        self.home = home
        self.servo = JointServo(
            config.servo,
            robot.position_lower[arm],
            robot.position_upper[arm],
            robot.velocity_limit[arm],
            config.scene.arm_kp,
            config.scene.arm_kv,
            config.control_period,
            self.substeps,
        )
        base_link = robot.frame_pose(robot.neutral(), "base_link")
        imu_xy = base_link.actInv(robot.frame_pose(robot.neutral(), "imu_link")).translation[:2]
        marker_xy = base_link.actInv(robot.frame_pose(robot.neutral(), "marker")).translation[:2]
        self.imu = Imu(config.imu, imu_xy)
        self.encoder = WheelEncoder(config.wheel, self.wheels)
        self.camera = Camera(config.camera, marker_xy)
        self.ft = ForceTorque(config.ft)
        self.injector = FaultInjector(config.faults, seed)
        self.safety = SafetyMonitor()

        self.gripper = VacuumGripper(config.gripper, self.model, self.data, scene)
        self.inputs = StepInputs(self.model, self.data, scene, self.servo.rows)

        # Index look-ups done once; the arm joints' addresses as slices where they are contiguous.
        self._aq = self._as_slice(scene.arm_qpos)
        self._ad = self._as_slice(scene.arm_dof)
        # MjData's arrays keep their buffers for its lifetime; each attribute read builds a new view.
        d = self.data
        self._qpos = d.qpos
        self._warning_number = d.warning.number
        # The F/T sensor's inputs (plate_wrench): the plate's cfrc_int row, the plate subtree's
        # centre of mass, the site's origin and its rotation transposed.
        plate_root = int(self.model.body_rootid[scene.plate_body])
        self._plate_cfrc = d.cfrc_int[scene.plate_body]
        self._plate_com = d.subtree_com[plate_root]
        self._ft_origin = d.site_xpos[scene.ft_site]
        self._ft_rot_t = d.site_xmat[scene.ft_site].reshape(3, 3).T
        self._truth = TruthReader(self)
        self._truth_every = max(1, round(1.0 / (config.truth_rate * self.dt)))
        self.reset()

    @staticmethod
    def _as_slice(index: np.ndarray):
        index = np.asarray(index, int)
        if len(index) and np.all(np.diff(index) == 1):
            return slice(int(index[0]), int(index[-1]) + 1)
        return index

    # ----------------------------------------------------------------- episode control
    def reset(self) -> None:
        """Back to the start of the episode: same cans, same path, same sensor draws."""
        m, d, scene = self.model, self.data, self.scene
        mujoco.mj_resetData(m, d)
        # Fresh generators from the same seed sequences: every reset replays the same draws.
        imu_rng, wheel_rng, camera_rng, ft_rng = (np.random.default_rng(s) for s in self._sensor_seeds)
        self.imu.reset(imu_rng)
        self.encoder.reset(wheel_rng)
        self.camera.reset(camera_rng)
        self.ft.reset(ft_rng)
        self.injector.reset(self)
        self.safety.reset(self)
        self.gripper.reset()
        self.drive.reset()
        d.qpos[self._aq] = self.home
        for can, adr, geom in zip(scene.cans, scene.can_qpos, scene.can_geom):
            d.qpos[adr : adr + 3] = can.position
            d.qpos[adr + 3 : adr + 7] = (1.0, 0.0, 0.0, 0.0)
            m.geom_conaffinity[geom] = CAN_BITS[1]
        self.servo.reset(self.home)
        self.inputs.write(self.drive.prepare(0.0), 0)
        mujoco.mj_forward(m, d)
        self.step_index = 0
        self.time = 0.0
        self._pending: list = []
        self._sequence = 0
        self.log: list[Measurement] = []  # delivered measurements, in arrival order (when recording)
        self.truth_log: list[tuple] = []  # (t, x, y, psi, vx, vy, wz, ax, ay, alpha), world
        self.faults: list[tuple[float, str]] = []  # runtime faults that the world survived
        self.wrench = None  # latest delivered F/T reading
        self.true_wrench = self.plate_wrench()
        self._warnings = d.warning.number.copy()
        # The step of each one's next sample: IMU, encoder, camera, truth row (never without recording).
        self._due = [
            *(self._step_of(s.next_time) for s in (self.imu, self.encoder, self.camera)),
            0 if self.config.record else sys.maxsize,
        ]
        self._next_event = 0

    # ----------------------------------------------------------------- the gripper's state
    @property
    def held_can(self) -> int | None:
        return self.gripper.held_can

    @property
    def gripper_on(self) -> bool:
        return self.gripper.on

    @property
    def events(self) -> list[tuple[float, str]]:
        """The gripper's events (time, text)."""
        return self.gripper.events

    def holding_force(self) -> float:
        """Norm of the weld's constraint force on the held can (N), 0 when nothing is held."""
        return self.gripper.holding_force()

    # ----------------------------------------------------------------- stepping
    def advance(self, command: Command) -> list[Measurement]:
        """Apply a command for one control period; returns the measurements that arrived in it."""
        if self.servo.set_reference(command.qdot):
            self.faults.append((self.time, "non-finite joint velocity reference, used 0"))
        if not self.drive.command(command.base_twist):
            self.faults.append((self.time, "non-finite base twist, used 0"))
        if command.gripper_on is not None:
            self.gripper.switch(bool(command.gripper_on), self.time)
        m, d, dt = self.model, self.data, self.dt
        drive, write_step = self.drive, self.inputs.write
        for k in range(self.substeps):
            t = self.step_index * dt
            state = drive.prepare(t)
            write_step(state, k)
            if self.step_index >= self._next_event:
                self._sample(t, state)
            mujoco.mj_step(m, d)
            drive.advance()
            self.step_index += 1
        self.time = self.step_index * dt
        self._check_physics()
        # The F/T reading uses the last step's dynamics (forces, accelerations): read it first.
        self._read_ft(self.time - dt)
        # Then bring positions to the end of the period, so that the feedback, the truth and the
        # gripper's look at the cup all see one instant. The base force waits for the next step,
        # whose write at this same time sets it (M and the bias are unchanged until then).
        self.inputs.write_base_state(drive.prepare(self.time))
        mujoco.mj_kinematics(m, d)
        self.gripper.update(self.time)
        self.injector.after_period(self)
        self.safety.observe(self)
        return self._deliver()

    def _step_of(self, t: float) -> int:
        return math.ceil(t / self.dt - 1e-9)

    def _sample(self, t: float, state: np.ndarray) -> None:
        k, due = self.step_index, self._due
        if k >= due[0]:
            self._push(self.imu.sample(t, state))
            due[0] = self._step_of(self.imu.next_time)
        if k >= due[1]:
            self._push(self.encoder.sample(t, self.drive.body_twist()))
            due[1] = self._step_of(self.encoder.next_time)
        if k >= due[2]:
            frame = self.camera.sample(t, state)
            if frame is not None:
                self._push(frame)
            due[2] = self._step_of(self.camera.next_time)
        if k >= due[3]:
            self.truth_log.append((t, *state.ravel().tolist()))
            due[3] = (k // self._truth_every + 1) * self._truth_every
        self._next_event = min(due)

    def _push(self, measurement: Measurement) -> None:
        if not _all_finite(measurement.values):
            self.faults.append((self.time, f"non-finite {measurement.sensor} reading dropped"))
            return
        # Injected faults act on the delivered stream: their NaNs reach the controller.
        measurement = self.injector.apply(measurement)
        if measurement is None:
            return
        heapq.heappush(self._pending, (measurement.t_arrival, self._sequence, measurement))
        self._sequence += 1

    def _deliver(self) -> list[Measurement]:
        arrived = []
        pending = self._pending
        while pending and pending[0][0] <= self.time + 1e-12:
            arrived.append(heapq.heappop(pending)[2])
        for measurement in arrived:
            if measurement.sensor == "ft":
                self.wrench = measurement.values
        if self.config.record:
            self.log.extend(arrived)
        return arrived

    def _check_physics(self) -> None:
        numbers = self._warning_number
        if _any_greater(numbers, self._warnings):
            names = [mujoco.mjtWarning(i).name for i in np.flatnonzero(numbers > self._warnings)]
            self.faults.append((self.time, f"MuJoCo warning {', '.join(names)}"))
            self._warnings = numbers.copy()

    # ----------------------------------------------------------------- F/T sensor
    def plate_wrench(self) -> np.ndarray:
        """True wrench the plate puts on the sensor (fx, fy, fz, tx, ty, tz) in the plate frame, torque about its origin.

        From MuJoCo's interaction force between the plate body and its parent (``cfrc_int``,
        a spatial force at the subtree's centre of mass in world axes) of the last physics step.
        """
        mujoco.mj_rnePostConstraint(self.model, self.data)
        return plate_wrench_step(self._plate_cfrc, self._plate_com, self._ft_origin, self._ft_rot_t, np.empty(6))

    def _read_ft(self, t_capture: float) -> None:
        wrench = self.plate_wrench()
        self.true_wrench = wrench
        self._push(self.ft.sample(t_capture, wrench))

    # ----------------------------------------------------------------- truth
    def truth(self) -> Truth:
        """The world's true state now (never given to the controller)."""
        return self._truth.read()

    def log_sample(self, out: np.ndarray) -> np.ndarray:
        """The few truths an episode logs each period, written into ``out`` (12 values): time; the true
        F/T force (3); base pose x, y, yaw and velocity x, y; the TCP position in the plate corner
        frame (3). The same values as from :meth:`truth`, without building all of it."""
        return self._truth.log_row(out)

    def description_q(self) -> np.ndarray:
        """The robot description's q (Pinocchio order) for the current MuJoCo state."""
        q = self.robot.neutral()
        q[self.robot.joint_indices(ARM_JOINTS)] = self.data.qpos[self._aq]
        q[self.robot.joint_indices(("base_x", "base_y", "base_yaw"))] = self.drive.state[0]
        return q

    def feedback(self, measurements: list[Measurement]) -> Feedback:
        return Feedback(
            time=self.time,
            q=self._qpos[self._aq].copy(),
            measurements=measurements,
            wrench=None if self.wrench is None else self.wrench.copy(),
            gripper_holding=self.held_can is not None,
        )


class SimRobot(RobotInterface):
    """The simulated robot behind the controller's :class:`RobotInterface`."""

    def __init__(
        self,
        config: SimConfig = SimConfig(),
        seed: int = 0,
        path: BasePath | None = None,
    ):
        self.world = SimWorld(config, seed, path)
        self.control_period = config.control_period
        self._zero = np.zeros(len(ARM_JOINTS))

    def start(self) -> Feedback:
        self.world.reset()
        return self.world.feedback([])

    def exchange(self, command: Command) -> Feedback:
        return self.world.feedback(self.world.advance(command))

    def stop(self, timeout: float = 3.0) -> None:
        """Command zero velocities until arm and base rest (at most ``timeout`` s of simulated time)."""
        world = self.world
        halt = Command(qdot=self._zero, base_twist=np.zeros(3))
        for _ in range(max(1, round(timeout / self.control_period))):
            world.advance(halt)
            moving = (
                np.abs(world.drive.state[1]).max() > 1e-6 or np.abs(world.data.qvel[world.scene.arm_dof]).max() > 1e-4
            )
            if not moving:
                break
