"""Physics against independent truth: F/T weights (m g), inertia under base acceleration, the gripper."""

import math

import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import least_squares

from mobitasc.interface import Command
from mobitasc.robots import ARM_JOINTS
from mobitasc.sim import FtConfig, GripperConfig, SimConfig, SimRobot
from mobitasc.sim.scene import GRAVITY

EXACT_FT = FtConfig(
    force_noise=0,
    torque_noise=0,
    force_offset=0,
    torque_offset=0,
    force_resolution=0,
    torque_resolution=0,
)
AT_REST = {"path": "none", "initial_base_pose": (0.42, 0.22, 0.0), "ft": EXACT_FT}
ZERO = Command(qdot=np.zeros(7))


def _urdf_mass(urdf, link):
    import xml.etree.ElementTree as ET

    element = next(e for e in ET.fromstring(urdf).iter("link") if e.get("name") == link)
    return float(element.find("inertial/mass").get("value"))


def settle(robot, seconds):
    feedback = None
    for _ in range(round(seconds / robot.control_period)):
        feedback = robot.exchange(ZERO)
    return feedback


def test_ft_reads_the_plate_weight():
    robot = SimRobot(SimConfig(**AT_REST), seed=1)
    robot.start()
    feedback = settle(robot, 0.3)
    plate_mass = _urdf_mass(robot.world.robot.urdf, "plate")
    assert plate_mass == pytest.approx(0.55 + 4 * 0.08)
    # The plate's weight pushes down on the sensor: fz = -m g; its centre of mass is on the axis.
    assert feedback.wrench[2] == pytest.approx(-plate_mass * GRAVITY, abs=1e-6)
    assert np.abs(feedback.wrench[[0, 1, 3, 4, 5]]).max() < 1e-6


def test_ft_reads_a_resting_can_weight_and_moment():
    robot = SimRobot(SimConfig(**AT_REST), seed=1)
    robot.start()
    world = robot.world
    can = world.scene.cans[0]
    plate = world.truth().plate
    offset = np.array([0.05, -0.03])
    adr = world.scene.can_qpos[0]
    # Stand can 0 on the plate, 1 mm above its top face, and let it settle.
    world.data.qpos[adr : adr + 3] = plate[:3, 3] + [
        offset[0],
        offset[1],
        0.008 + 0.5 * can.height + 0.001,
    ]
    before = world.truth().wrench
    feedback = settle(robot, 1.0)
    weight = can.mass * GRAVITY
    plate_weight = _urdf_mass(world.robot.urdf, "plate") * GRAVITY
    assert feedback.wrench[2] == pytest.approx(-plate_weight - weight, abs=2e-3)
    # The can presses at its contact patch centre: moment about the sensor origin r x F.
    assert feedback.wrench[3] == pytest.approx(-weight * offset[1], abs=2e-3)
    assert feedback.wrench[4] == pytest.approx(weight * offset[0], abs=2e-3)
    assert before[2] == pytest.approx(-plate_weight, abs=1e-6)


def test_ft_sees_the_plate_inertia_when_the_base_accelerates():
    robot = SimRobot(SimConfig(ft=EXACT_FT), seed=1)
    robot.start()
    world = robot.world
    plate_mass = _urdf_mass(world.robot.urdf, "plate")
    worst, peak = 0.0, 0.0
    for _ in range(750):
        robot.exchange(ZERO)
        truth = world.truth()
        psi = truth.base_pose[2]
        c, s = math.cos(psi), math.sin(psi)
        a = truth.base_acceleration
        a_body = np.array([c * a[0] + s * a[1], -s * a[0] + c * a[1]])
        # The sensor accelerates the plate with m a; the plate pushes back with -m a.
        worst = max(worst, np.abs(truth.wrench[:2] + plate_mass * a_body).max())
        peak = max(peak, np.abs(plate_mass * a_body).max())
    assert peak > 0.1
    assert worst < 0.01 * peak + 1e-3


class Picker:
    """Moves the TCP, pointing down, along IK waypoints with joint-space P control."""

    def __init__(self, robot):
        self.robot, self.world = robot, robot.world
        description = self.world.robot
        self.description = description
        self.arm = description.joint_indices(ARM_JOINTS)
        self.frame = description.frame_id("tcp_l")
        self.lo, self.hi = (
            description.position_lower[self.arm],
            description.position_upper[self.arm],
        )
        self.q = np.radians([-40.0, -52.0, 102.0, -13.0, 23.0, 31.0, -126.0])
        self.feedback = robot.start()

    def ik(self, position):
        target = pin.SE3(np.diag([1.0, -1.0, -1.0]), np.asarray(position, float))
        q_full = self.world.description_q()

        def residual(x):
            q_full[self.arm] = x
            pin.framesForwardKinematics(self.description.model, self.description.data, q_full)
            return pin.log6(self.description.data.oMf[self.frame].actInv(target)).vector

        # A local solver: from the last solution first (so the waypoints stay on one branch),
        # then from seeded random starts.
        rng = np.random.default_rng(0)
        start = self.q
        for _ in range(20):
            solution = least_squares(
                residual,
                start,
                bounds=(self.lo + 0.05, self.hi - 0.05),
                xtol=1e-14,
                ftol=1e-14,
                gtol=1e-14,
            )
            if np.linalg.norm(residual(solution.x)) < 1e-7:
                self.q = solution.x
                return solution.x
            start = rng.uniform(self.lo + 0.3, self.hi - 0.3)
        raise AssertionError(f"no IK solution for {position}")

    def go(self, q_target, speed, tolerance):
        for _ in range(3000):
            error = q_target - self.feedback.q
            if np.abs(error).max() < tolerance:
                return
            self.feedback = self.robot.exchange(Command(qdot=np.clip(8.0 * error, -speed, speed)))
        raise AssertionError("the arm did not reach its waypoint")

    def line(self, start, end, steps):
        """IK waypoints on the segment start -> end, followed slowly (the TCP moves along the line)."""
        for fraction in np.linspace(0.0, 1.0, steps):
            self.go(
                self.ik(np.asarray(start) + fraction * (np.asarray(end) - start)),
                0.3,
                2e-3,
            )
        self.go(self.q, 0.3, 2e-4)


def pick_can(robot, index, lift=0.06):
    picker = Picker(robot)
    can = robot.world.scene.cans[index]
    top = can.position + [0.0, 0.0, 0.5 * can.height]
    picker.go(picker.ik(top + [0.0, 0.0, 0.06]), 1.0, 2e-4)
    picker.line(top + [0.0, 0.0, 0.06], top + [0.0, 0.0, 0.002], 8)
    picker.feedback = robot.exchange(Command(qdot=np.zeros(7), gripper_on=True))
    gripped = picker.feedback.gripper_holding
    picker.line(top + [0.0, 0.0, 0.002], top + [0.0, 0.0, lift], 8)
    return picker, gripped, top


def test_gripper_holds_lifts_and_releases():
    robot = SimRobot(SimConfig(path="none", initial_base_pose=(0.42, 0.22, 0.0)), seed=3)
    picker, gripped, _ = pick_can(robot, 1)
    world = robot.world
    start = world.scene.cans[1].position
    assert gripped
    truth = world.truth()
    assert picker.feedback.gripper_holding and truth.held_can == 1
    # Lifted with the TCP (the can hangs under the cup), and the weld carries its weight.
    assert truth.can_positions[1][2] - start[2] == pytest.approx(0.058, abs=2e-3)
    assert np.linalg.norm(truth.can_positions[1][:2] - start[:2]) < 2e-3
    assert world.holding_force() == pytest.approx(world.scene.cans[1].mass * GRAVITY, rel=0.02)
    feedback = robot.exchange(Command(qdot=np.zeros(7), gripper_on=False))
    assert not feedback.gripper_holding
    settle(robot, 0.6)
    # Dropped back onto the stand.
    assert world.truth().can_positions[1][2] == pytest.approx(start[2], abs=1e-3)
    assert [e for _, e in world.events] == ["gripped can 1", "released can 1"]


def test_gripper_lets_go_above_its_holding_force():
    config = SimConfig(
        path="none",
        initial_base_pose=(0.42, 0.22, 0.0),
        gripper=GripperConfig(holding_force_limit=2.0),
    )
    robot = SimRobot(config, seed=3)
    picker, gripped, _ = pick_can(robot, 1, lift=0.03)
    world = robot.world
    # Resting on the stand the weld carries nothing; lifting a 3.4 N can overloads the 2 N limit.
    assert gripped
    assert not picker.feedback.gripper_holding and world.truth().held_can is None
    assert world.events[-1][1].startswith("overload") and world.events[-1][1].endswith("dropped can 1")
    assert world.truth().can_positions[1][2] == pytest.approx(world.scene.cans[1].position[2], abs=2e-3)
