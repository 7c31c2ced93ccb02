"""Sensor rates, delays, noise and biases, checked in the time stamps and against analytic truth."""

import itertools
import math

import numpy as np
import pytest

from mobitasc.interface import Command
from mobitasc.sim import (
    CameraConfig,
    CirclePath,
    FtConfig,
    ImuConfig,
    SimConfig,
    SimRobot,
    WheelEncoderConfig,
    WheelKinematics,
)
from mobitasc.sim.sensors import Camera, Imu, WheelEncoder

QUIET_IMU = ImuConfig(
    accel_noise=0,
    gyro_noise=0,
    accel_bias=0,
    gyro_bias=0,
    accel_bias_walk=0,
    gyro_bias_walk=0,
)
EXACT_WHEELS = WheelEncoderConfig(
    speed_noise=0,
    steer_noise=0,
    counts_per_rev=0,
    steer_counts_per_rev=0,
    radius_error=0,
)
ZERO = Command(qdot=np.zeros(7))


def run(robot, seconds):
    """Feedback times and the measurements delivered with each."""
    start = robot.start()
    out = [(start.time, [])]
    for _ in range(round(seconds / robot.control_period)):
        feedback = robot.exchange(ZERO)
        out.append((feedback.time, feedback.measurements))
    return out


def body(world_vector, psi):
    c, s = math.cos(psi), math.sin(psi)
    return np.array(
        [
            c * world_vector[0] + s * world_vector[1],
            -s * world_vector[0] + c * world_vector[1],
        ]
    )


@pytest.fixture(scope="module")
def default_run():
    robot = SimRobot(SimConfig(), seed=11)
    return robot, run(robot, 4.0)


def test_measurements_arrive_in_the_cycle_after_their_arrival_time(default_run):
    _, cycles = default_run
    previous = -math.inf
    for (t_prev, _), (t, measurements) in itertools.pairwise(cycles):
        arrivals = [m.t_arrival for m in measurements]
        assert arrivals == sorted(arrivals)
        for m in measurements:
            assert t_prev < m.t_arrival <= t + 1e-12 and m.t_capture <= m.t_arrival
            assert m.t_arrival >= previous
            previous = m.t_arrival


def by_sensor(cycles, sensor):
    return [m for _, ms in cycles for m in ms if m.sensor == sensor]


def test_imu_encoder_and_ft_rates_and_delays(default_run):
    robot, cycles = default_run
    for sensor, period, delay in (
        ("imu", 0.01, 0.002),
        ("wheel", 0.05, 0.01),
        ("ft", 0.004, 0.0),
    ):
        readings = by_sensor(cycles, sensor)
        captures = np.array([m.t_capture for m in readings])
        assert np.allclose(np.diff(captures), period, atol=1e-9), sensor
        assert np.allclose([m.t_arrival - m.t_capture for m in readings], delay, atol=1e-12), sensor
        assert len(readings) == pytest.approx(4.0 / period, abs=1), sensor
    # The F/T reading of a cycle is taken at its last physics step and comes with that cycle's feedback.
    for t, measurements in cycles[1:]:
        (ft,) = [m for m in measurements if m.sensor == "ft"]
        assert ft.t_capture == pytest.approx(t - robot.world.dt, abs=1e-12)


def test_camera_rate_delay_and_jitter_in_world(default_run):
    robot, cycles = default_run
    frames = by_sensor(cycles, "camera")
    delays = np.array([m.t_arrival - m.t_capture for m in frames])
    assert np.all((delays >= 0.1 - 1e-12) & (delays <= 0.4 + 1e-12))
    episode_delay = robot.world.truth().camera_delay
    assert np.all(np.abs(delays - episode_delay) <= 4 * 0.03 + 1e-9)
    gaps = np.diff([m.t_capture for m in frames])
    # Frames are about 1/3 s apart (or a multiple, where one was lost).
    assert np.all(np.abs(gaps / (1 / 3) - np.round(gaps / (1 / 3))) < 0.2)
    assert 8 <= len(frames) <= 13


def test_camera_dropouts_and_delay_spread():
    camera = Camera(
        CameraConfig(rate=25.0, dropout=0.3, delay_jitter=0.05, period_jitter=0.002),
        marker_xy=(0.0, 0.0),
    )
    camera.reset(np.random.default_rng(5))
    state = np.zeros((3, 3))
    frames, captured, t = [], 0, 0.0
    while t < 400.0:
        t = math.ceil(camera.next_time / 0.001 - 1e-9) * 0.001
        captured += 1
        frame = camera.sample(t, state)
        if frame is not None:
            frames.append(frame)
    assert len(frames) / captured == pytest.approx(0.7, abs=0.02)
    assert captured / 400.0 == pytest.approx(25.0, rel=0.01)
    delays = np.array([f.t_arrival - f.t_capture for f in frames])
    assert delays.min() >= 0.1 - 1e-9 and delays.max() <= 0.4 + 1e-9
    assert np.median(delays) == pytest.approx(camera.delay, abs=0.01)
    # Processed in order: arrivals never go back in time.
    assert np.all(np.diff([f.t_arrival for f in frames]) >= 0)


def test_imu_equals_analytic_values_on_a_circle():
    radius, rate = 0.12, 0.6
    config = SimConfig(imu=QUIET_IMU, path="none")
    robot = SimRobot(config, seed=2, path=CirclePath(center=(0.42, 0.22), radius=radius, rate=rate))
    readings = by_sensor(run(robot, 1.0), "imu")
    values = np.array([m.values for m in readings])
    # Uniform circular motion, heading along the tangent: centripetal acceleration to the left.
    assert np.abs(values - [0.0, radius * rate**2, rate]).max() < 1e-12
    assert len(values) == 100


def test_imu_off_axis_mount_on_a_circle():
    # A rigid body turning about the circle's centre: every point circles it, a = -w^2 (p - c).
    radius, rate, mount = 0.2, -0.4, np.array([0.1, -0.05])
    path = CirclePath(center=(1.0, 2.0), radius=radius, rate=rate, phase=0.3)
    imu = Imu(QUIET_IMU, mount)
    imu.reset(np.random.default_rng(0))
    state = np.empty((3, 3))
    for t in np.linspace(0.0, 10.0, 17):
        path.state(t, state)
        psi = state[0, 2]
        c, s = math.cos(psi), math.sin(psi)
        point = state[0, :2] + [
            c * mount[0] - s * mount[1],
            s * mount[0] + c * mount[1],
        ]
        expected = body(-(rate**2) * (point - [1.0, 2.0]), psi)
        values = imu.sample(t, state).values
        assert np.abs(values[:2] - expected).max() < 1e-12 and values[2] == pytest.approx(rate, abs=1e-15)


def test_imu_bias_is_a_random_walk_and_noise_is_white():
    config = ImuConfig(
        accel_noise=0.0,
        gyro_noise=0.0,
        accel_bias=0.1,
        gyro_bias=0.01,
        accel_bias_walk=0.004,
        gyro_bias_walk=0.0005,
    )
    imu = Imu(config, (0.0, 0.0))
    imu.reset(np.random.default_rng(3))
    rest = np.zeros((3, 3))
    readings = np.array([imu.sample(k * 0.01, rest).values for k in range(20000)])
    steps = np.diff(readings, axis=0)
    assert np.std(steps[:, 0]) == pytest.approx(0.004 * math.sqrt(0.01), rel=0.05)
    assert np.std(steps[:, 2]) == pytest.approx(0.0005 * math.sqrt(0.01), rel=0.05)
    # Increments of a random walk are uncorrelated.
    assert abs(np.corrcoef(steps[:-1, 0], steps[1:, 0])[0, 1]) < 0.05
    noisy = Imu(
        ImuConfig(accel_bias=0.0, gyro_bias=0.0, accel_bias_walk=0.0, gyro_bias_walk=0.0),
        (0.0, 0.0),
    )
    noisy.reset(np.random.default_rng(4))
    values = np.array([noisy.sample(k * 0.01, rest).values for k in range(5000)])
    assert np.std(values, axis=0) == pytest.approx([0.02, 0.02, 0.002], rel=0.05)


def test_wheel_least_squares_recovers_the_twist():
    kinematics = WheelKinematics(((0.22, 0.18), (0.22, -0.18), (-0.22, 0.18), (-0.22, -0.18)), 0.075)
    rng = np.random.default_rng(7)
    steer = np.zeros(4)
    for _ in range(50):
        twist = rng.uniform([-0.6, -0.6, -0.5], [0.6, 0.6, 0.5])
        speeds, steer = kinematics.wheel_states(twist, steer)
        assert np.all(np.abs(np.diff(steer)) < 2 * math.pi)
        assert np.abs(kinematics.twist_from_wheels(speeds, steer) - twist).max() < 1e-12
    # Reversing: the wheels turn back instead of steering round by pi.
    forward_speeds, forward_steer = kinematics.wheel_states(np.array([0.3, 0.0, 0.0]), np.zeros(4))
    back_speeds, back_steer = kinematics.wheel_states(np.array([-0.3, 0.0, 0.0]), forward_steer)
    assert np.allclose(back_steer, forward_steer) and np.allclose(back_speeds, -forward_speeds)
    # A standing wheel keeps its angle.
    _, kept = kinematics.wheel_states(np.zeros(3), np.full(4, 0.7))
    assert np.allclose(kept, 0.7)


def truth_twists(robot, readings):
    rows = {round(row[0], 6): row for row in robot.world.truth_log}
    out = []
    for m in readings:
        row = rows[round(m.t_capture, 6)]
        out.append([*body(row[4:6], row[3]), row[6]])
    return np.array(out)


def test_wheel_encoder_twist_in_world_exact_and_noisy():
    exact = SimRobot(SimConfig(wheel=EXACT_WHEELS), seed=5)
    readings = by_sensor(run(exact, 4.0), "wheel")
    values = np.array([m.values for m in readings])
    truth = truth_twists(exact, readings)
    assert np.abs(truth[:, :2]).max() > 0.05  # the base does move
    assert np.abs(values - truth).max() < 1e-12

    noisy = SimRobot(SimConfig(), seed=5)
    readings = by_sensor(run(noisy, 4.0), "wheel")
    error = np.array([m.values for m in readings]) - truth_twists(noisy, readings)
    # Noise 0.75 mm/s per wheel, quantization 1.2 mm/s, radius errors 0.2 %.
    assert np.abs(error[:, :2]).max() < 0.004 and np.abs(error[:, 2]).max() < 0.02
    assert np.abs(error).max() > 1e-5  # and they are not exact


def test_wheel_radius_error_is_a_scale_bias():
    kinematics = WheelKinematics(((0.22, 0.18), (0.22, -0.18), (-0.22, 0.18), (-0.22, -0.18)), 0.075)
    config = WheelEncoderConfig(
        speed_noise=0,
        steer_noise=0,
        counts_per_rev=0,
        steer_counts_per_rev=0,
        radius_error=0.01,
    )
    encoder = WheelEncoder(config, kinematics)
    encoder.reset(np.random.default_rng(1))
    twist = np.array([0.2, 0.0, 0.0])
    measured = encoder.sample(0.0, twist).values
    # With true radii R_i the wheels turn at v / R_i; the LS with the nominal R scales by R / R_i.
    assert measured[0] == pytest.approx(0.2 * np.mean(0.075 / encoder.radii), rel=1e-9)


def test_ft_offset_and_noise():
    config = SimConfig(
        path="none",
        initial_base_pose=(0.42, 0.22, 0.0),
        ft=FtConfig(force_resolution=0.0, torque_resolution=0.0),
    )
    robot = SimRobot(config, seed=9)
    readings = by_sensor(run(robot, 2.0), "ft")[50:]
    truth = robot.world.truth()
    values = np.array([m.values for m in readings])
    assert np.mean(values, axis=0) - truth.wrench == pytest.approx(
        truth.ft_offset, abs=4 * 0.02 / math.sqrt(len(values))
    )
    assert np.std(values[:, :3], axis=0) == pytest.approx([0.02] * 3, rel=0.15)
    assert np.abs(truth.ft_offset[:3]).max() > 0.01  # an offset the controller has to tare
