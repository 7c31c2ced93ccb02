"""The arm's joint servo: delay, velocity and acceleration limits, joint limits, tracking lag."""

import numpy as np

from mobitasc.interface import Command
from mobitasc.sim import ServoConfig, SimConfig, SimRobot
from mobitasc.sim.servo import JointServo

LOWER, UPPER = np.array([-1.0, -2.0]), np.array([1.0, 0.5])
VMAX = np.array([3.0, 7.0])


def make(**kwargs):
    servo = JointServo(
        ServoConfig(**kwargs),
        LOWER,
        UPPER,
        VMAX,
        kp=400.0,
        kv=40.0,
        control_period=0.004,
        substeps=4,
    )
    servo.reset(np.zeros(2))
    return servo


def test_reference_is_delayed_by_the_configured_cycles():
    servo = make(delay_cycles=2, accel_limit=1000.0)
    used = [servo.set_reference(np.array([0.1, -0.2])) or servo.velocity.copy() for _ in range(4)]
    assert np.allclose(used[0], 0.0) and np.allclose(used[1], 0.0)
    assert np.allclose(used[2], [0.1, -0.2]) and np.allclose(used[3], [0.1, -0.2])


def test_velocity_and_acceleration_limits():
    servo = make(delay_cycles=0, accel_limit=50.0, velocity_scale=0.5)
    velocities = []
    for _ in range(100):
        servo.set_reference(np.array([10.0, -10.0]))
        velocities.append(servo.velocity.copy())
    velocities = np.array(velocities)
    assert np.abs(np.diff(velocities, axis=0)).max() <= 50.0 * 0.004 + 1e-12
    assert np.allclose(velocities[0], [0.2, -0.2])
    assert np.abs(velocities[:, 0]).max() <= 1.5 + 1e-12 and np.abs(velocities[:, 1]).max() <= 3.5 + 1e-12


def test_setpoint_stays_inside_joint_limits():
    servo = make(delay_cycles=0, accel_limit=1000.0, limit_margin=0.01)
    for _ in range(500):
        servo.set_reference(np.array([3.0, 3.0]))
        # The position setpoints of every substep (the controls less the velocity feed-forward).
        assert np.all(servo.rows - 0.1 * servo.velocity <= UPPER - 0.01 + 1e-12)
    assert np.allclose(servo.setpoint, UPPER - 0.01) and np.allclose(servo.velocity, 0.0)


def test_feed_forward_in_the_controls():
    servo = make(delay_cycles=0, accel_limit=1000.0)
    servo.set_reference(np.array([0.5, 0.0]))
    # Setpoint integrated per 1 ms substep plus (kv / kp) * qdot.
    assert np.allclose(servo.rows[:, 0], 0.5 * 0.001 * np.arange(1, 5) + 0.1 * 0.5)


def test_non_finite_reference_is_taken_as_zero_and_counted():
    servo = make(delay_cycles=0, accel_limit=1000.0)
    assert servo.set_reference(np.array([np.nan, 0.3])) == 1
    assert np.isfinite(servo.rows).all() and servo.velocity[0] == 0.0


def test_arm_tracks_a_velocity_profile_with_small_lag():
    robot = SimRobot(SimConfig(path="none", initial_base_pose=(0.42, 0.22, 0.0)), seed=0)
    feedback = robot.start()
    q0 = feedback.q.copy()
    world = robot.world
    lags, commanded = [], np.zeros(7)
    for k in range(500):
        t = k * 0.004
        qdot = 0.3 * np.sin(2 * np.pi * 0.5 * t) * np.array([1, -1, 1, 1, -1, 1, 1.0])
        feedback = robot.exchange(Command(qdot=qdot))
        lags.append(np.abs(feedback.q - world.servo.setpoint).max())
        commanded += qdot * 0.004
    # The arm follows the integrated reference (one cycle behind) within a few mrad.
    assert max(lags) < 3e-3 and np.mean(lags) < 1.5e-3
    assert np.abs(feedback.q - q0 - (commanded - qdot * 0.004)).max() < 3e-3
    assert world.faults == []
