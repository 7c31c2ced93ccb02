"""Whole episodes: the same seed gives the same episode bit for bit; faults do not crash the world;
the sensor stream exports in the ``mobitasc estimate`` log format with the truth beside it."""

import csv

import numpy as np

from mobitasc.interface import Command
from mobitasc.io.logs.sensor_log import read_log
from mobitasc.sim import SimConfig, SimRobot
from mobitasc.sim.export import TRUTH_COLUMNS, export_episode

CONFIG = SimConfig(path="random")


def episode(robot, cycles=400):
    """A fingerprint of everything the controller sees plus the physical state."""
    feedback = robot.start()
    seen = [feedback.q.tobytes()]
    for k in range(cycles):
        qdot = 0.2 * np.sin(0.05 * k + np.arange(7))
        feedback = robot.exchange(Command(qdot=qdot, gripper_on=(k % 100 == 50) or None))
        seen.append(feedback.q.tobytes() + feedback.wrench.tobytes())
        seen.extend((m.sensor, m.t_capture, m.t_arrival, m.values.tobytes()) for m in feedback.measurements)
    seen.append(robot.world.data.qpos.tobytes() + robot.world.data.qvel.tobytes())
    return seen


def test_same_seed_same_episode_bit_for_bit():
    first = SimRobot(CONFIG, seed=21)
    a = episode(first)
    b = episode(SimRobot(CONFIG, seed=21))
    assert a == b
    # start() resets to the very same episode.
    assert episode(first) == a
    other = SimRobot(CONFIG, seed=22)
    assert episode(other) != a
    assert [c.radius for c in other.world.scene.cans] != [c.radius for c in first.world.scene.cans]


def test_non_finite_commands_do_not_crash_the_world():
    robot = SimRobot(SimConfig(), seed=1)
    robot.start()
    bad = np.full(7, np.nan)
    bad[3] = 0.1
    for _ in range(50):
        feedback = robot.exchange(Command(qdot=bad, base_twist=np.array([np.inf, 0.0, 0.0])))
    faults = [text for _, text in robot.world.faults]
    assert "non-finite joint velocity reference, used 0" in faults
    assert "non-finite base twist, used 0" in faults
    assert np.isfinite(feedback.q).all() and np.isfinite(feedback.wrench).all()
    assert np.isfinite(robot.world.truth().base_pose).all()


def test_export_reads_back_in_the_estimate_format(tmp_path):
    robot = SimRobot(SimConfig(), seed=8)
    robot.start()
    for _ in range(500):
        robot.exchange(Command(qdot=np.zeros(7)))
    world = robot.world
    log_path, truth_path = export_episode(world, tmp_path / "episode")
    back = read_log(log_path)
    expected = [m for m in world.log if m.sensor in ("imu", "wheel", "camera")]
    assert len(back) == len(expected) > 0
    for got, want in zip(back, expected):
        assert got.sensor == want.sensor and got.t_capture == want.t_capture and got.t_arrival == want.t_arrival
        assert np.array_equal(got.values, want.values)
    assert {m.sensor for m in back} == {"imu", "wheel", "camera"}
    with truth_path.open() as handle:
        rows = list(csv.reader(handle))
    assert tuple(rows[0]) == TRUTH_COLUMNS
    truth = np.array(rows[1:], dtype=float)
    assert len(truth) == 200 and np.allclose(np.diff(truth[:, 0]), 0.01)
    assert np.array_equal(truth, np.array(world.truth_log))
    # The truth beside the camera frames: each frame is the true pose at capture plus small errors.
    by_time = {round(row[0], 6): row for row in truth}
    for frame in (m for m in back if m.sensor == "camera"):
        row = by_time.get(round(frame.t_capture, 6))
        if row is not None:
            assert np.abs(frame.values - row[1:4]).max() < 0.03


def test_log_sample_matches_the_full_truth():
    robot = SimRobot(CONFIG, seed=3)
    robot.start()
    sample = np.empty(12)
    for k in range(60):
        robot.exchange(Command(qdot=0.2 * np.sin(0.05 * k + np.arange(7))))
    truth = robot.world.truth()
    corner = truth.plate_corner
    tcp = corner[:3, :3].T @ (truth.tcp[:3, 3] - corner[:3, 3])
    expected = [truth.time, *truth.wrench[:3], *truth.base_pose, *truth.base_velocity[:2], *tcp]
    assert np.allclose(robot.world.log_sample(sample), expected, rtol=0, atol=1e-12)
