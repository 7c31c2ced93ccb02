"""The base: exact path following, commanded twists under limits, paths within their limits."""

import math

import numpy as np
import pytest

from mobitasc.interface import Command
from mobitasc.robots import ARM_JOINTS, BASE_JOINTS
from mobitasc.sim import (
    FigureEight,
    FigureEightConfig,
    RandomPathConfig,
    RandomSmoothPath,
    SimConfig,
    SimRobot,
)
from mobitasc.sim.paths import ShuttleConfig, ShuttlePath, path_extremes

ZERO = np.zeros(7)


def mujoco_base(world):
    return world.data.qpos[world.scene.base_qpos].copy(), world.data.qvel[world.scene.base_dof].copy()


def test_base_follows_the_figure_eight_exactly():
    robot = SimRobot(SimConfig(), seed=0)
    robot.start()
    world = robot.world
    out = np.empty((3, 3))
    for _ in range(600):
        robot.exchange(Command(qdot=ZERO))
    # Truth and MuJoCo's base joints hold the path's state at the feedback time.
    world.path.state(world.time, out)
    qpos, qvel = mujoco_base(world)
    assert np.array_equal(world.truth().base_pose, out[0])
    assert np.array_equal(qpos, out[0]) and np.array_equal(qvel, out[1])
    # The plate rides on the base: its pose is the description's at the true base pose.
    q = world.description_q()
    q[world.robot.joint_indices(BASE_JOINTS)] = qpos
    plate = world.robot.frame_pose(q, "plate")
    assert np.abs(plate.translation - world.data.xpos[world.scene.plate_body]).max() < 1e-9


def test_commanded_twist_under_acceleration_limits():
    robot = SimRobot(SimConfig(path="none"), seed=0)
    robot.start()
    world = robot.world
    twist = np.array([0.2, -0.1, 0.3])
    accelerations, speeds = [], []
    for _ in range(500):
        robot.exchange(Command(qdot=ZERO, base_twist=twist))
        accelerations.append(world.drive.state[2].copy())
        speeds.append(world.truth().base_twist)
    accelerations = np.array(accelerations)
    assert np.hypot(accelerations[:, 0], accelerations[:, 1]).max() <= 0.5 + 1e-12
    assert np.abs(accelerations[:, 2]).max() <= 1.0 + 1e-12
    assert np.hypot(accelerations[:, 0], accelerations[:, 1]).max() > 0.4  # the limit is what binds first
    assert np.abs(speeds[-1] - twist).max() < 1e-5
    # Too fast is clipped to the drive's limits.
    robot.exchange(Command(qdot=ZERO, base_twist=np.array([3.0, 0.0, 2.0])))
    assert np.allclose(world.drive.target, [0.6, 0.0, 0.5])


def test_arm_on_base_moves_with_the_base():
    robot = SimRobot(SimConfig(arrangement="arm_on_base"), seed=0)
    robot.start()
    world = robot.world
    assert world.path is None
    for _ in range(400):
        feedback = robot.exchange(Command(qdot=ZERO, base_twist=np.array([0.1, 0.05, 0.2])))
    truth = world.truth()
    assert np.linalg.norm(truth.base_pose[:2]) > 0.05
    q = world.robot.neutral()
    q[world.robot.joint_indices(ARM_JOINTS)] = feedback.q
    q[world.robot.joint_indices(BASE_JOINTS)] = mujoco_base(world)[0]
    tcp = world.robot.frame_pose(q, "tcp_l")
    assert np.abs(tcp.homogeneous - truth.tcp).max() < 1e-9
    # The arm holds its pose on the accelerating base within a few mrad.
    assert np.abs(feedback.q - world.home).max() < 5e-3


def test_figure_eight_default_limits_and_refusal():
    path = FigureEight()
    speed, accel, _, _ = path_extremes(path, 12.0)
    assert 0.1 < speed <= 0.3 and accel <= 0.5
    out = path.state(0.0, np.empty((3, 3)))
    assert np.allclose(out[0], [0.42, 0.22, 0.0]) and np.allclose(out[1:], 0.0)
    with pytest.raises(ValueError, match="figure_eight.period"):
        FigureEight(FigureEightConfig(period=2.0))


def test_random_paths_seeded_and_within_limits():
    config = RandomPathConfig()
    a = RandomSmoothPath(config, np.random.default_rng(3))
    b = RandomSmoothPath(config, np.random.default_rng(3))
    c = RandomSmoothPath(config, np.random.default_rng(4))
    out_a, out_b, out_c = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    differ = False
    for t in np.linspace(0.0, 60.0, 301):
        a.state(t, out_a)
        b.state(t, out_b)
        c.state(t, out_c)
        assert np.array_equal(out_a, out_b)
        differ |= not np.allclose(out_a, out_c)
        assert np.abs(out_a[0, :2] - config.center).max() <= config.radius + 1e-12
    assert differ
    speed, accel, yaw_rate, _ = path_extremes(a, 60.0)
    assert speed <= config.speed_limit and accel <= config.accel_limit and yaw_rate <= config.yaw_rate_limit
    assert speed > 0.2 * config.speed_limit  # and it does move


def test_paths_are_consistent_derivatives():
    for path in (
        FigureEight(),
        RandomSmoothPath(RandomPathConfig(), np.random.default_rng(1)),
        ShuttlePath(),
    ):
        lo, hi, mid = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
        # 2.2: the shuttle's speed-up; 3.0: a cruise; 4.6 and 9.3: turnarounds.
        for t in (0.7, 2.2, 2.5, 3.0, 4.6, 9.3):
            h = 1e-5
            path.state(t - h, lo)
            path.state(t + h, hi)
            path.state(t, mid)
            assert np.abs((hi[0] - lo[0]) / (2 * h) - mid[1]).max() < 1e-8
            assert np.abs((hi[1] - lo[1]) / (2 * h) - mid[2]).max() < 1e-8


def test_shuttle_cruises_at_constant_velocity_within_its_limits():
    config = ShuttleConfig(direction=0.6, length=0.24, speed=0.1, accel=0.4, start_time=2.0)
    path = ShuttlePath(config)
    axis = np.array([math.cos(config.direction), math.sin(config.direction)])
    out = np.empty((3, 3))
    along, cruising_seen = [], 0
    for t in np.arange(0.0, 30.0, 0.002):
        path.state(float(t), out)
        offset = out[0, :2] - config.center
        along.append(offset @ axis)
        assert abs(offset[0] * axis[1] - offset[1] * axis[0]) < 1e-12  # on the line
        assert out[0, 2] == config.yaw and out[1, 2] == 0.0
        if path.cruising(float(t)):
            cruising_seen += 1
            assert np.allclose(np.abs(out[1, :2] @ axis), config.speed, atol=1e-12)
            assert np.abs(out[2]).max() == 0.0
        elif t > path.cycle_start:
            # Outside the cruises (once started) the base speeds up or turns around.
            assert np.hypot(*out[2, :2]) > 0.0
    assert cruising_seen > 0
    # The stroke fills the length; speed and acceleration peak at their settings.
    assert min(along) == pytest.approx(-0.5 * config.length, abs=1e-6)
    assert max(along) == pytest.approx(0.5 * config.length, abs=1e-6)
    speed, accel, yaw_rate, _ = path_extremes(path, 30.0, dt=0.001)
    assert speed == pytest.approx(config.speed, abs=1e-9) and yaw_rate == 0.0
    assert accel <= config.accel + 1e-12 and accel > 0.99 * config.accel
    # Cruise intervals: 1.7 s each, every half period, the first right after the speed-up.
    cruises = path.cruises(20.0)
    assert cruises[0][0] == pytest.approx(config.start_time + 2 * config.speed / config.accel)
    for start, end in cruises[:-1]:
        assert end - start == pytest.approx(path.cruise_time)
        assert path.cruising(start + 1e-6) and path.cruising(end - 1e-6)
        assert not path.cruising(end + 1e-6)
    assert path.cruise_time == pytest.approx(1.70, abs=0.01)
    assert cruises[-1][1] == 20.0


def test_shuttle_refusals_and_world_wiring():
    with pytest.raises(ValueError, match="shuttle.length"):
        ShuttlePath(ShuttleConfig(length=0.1, speed=0.2, accel=0.4))
    with pytest.raises(ValueError, match="shuttle.speed"):
        ShuttleConfig(speed=0.0)
    robot = SimRobot(SimConfig(path="shuttle", record=False), seed=0)
    robot.start()
    for _ in range(800):
        robot.exchange(Command(qdot=ZERO))
    world = robot.world
    assert isinstance(world.path, ShuttlePath)
    out = world.path.state(world.time, np.empty((3, 3)))
    assert np.array_equal(world.truth().base_pose, out[0])
    assert np.hypot(*world.truth().base_velocity[:2]) > 0.05  # 3.2 s: cruising


def test_stop_brings_arm_and_base_to_rest():
    robot = SimRobot(SimConfig(), seed=0)
    robot.start()
    for _ in range(500):
        robot.exchange(Command(qdot=np.full(7, 0.2)))
    robot.stop()
    truth = robot.world.truth()
    assert np.abs(truth.base_velocity).max() < 1e-6 and np.abs(truth.arm_qdot).max() < 1e-3
    assert math.isfinite(truth.time)
