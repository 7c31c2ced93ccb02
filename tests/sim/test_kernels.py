"""The simulator's kernels (mobitasc.sim._kernels) against their numpy definitions (in the modules that
own the maths) and MuJoCo, on random inputs: bit for bit where the definition does the same
operations, to rounding where it sums or rotates in another order."""

import math

import mujoco
import numpy as np
import pytest

from mobitasc.sim import _kernels as K
from mobitasc.sim import gripper, paths, safety, sensors, servo, step_inputs, truth, world
from mobitasc.sim.base_drive import BaseDriveConfig, WheelKinematics
from mobitasc.sim.paths import RandomPathConfig, RandomSmoothPath
from mobitasc.sim.sensors import _DrawBlock
from mobitasc.sim.servo import JointServo, ServoConfig


def _servo_inputs(rng, delay):
    limits = np.array([-np.linspace(1.0, 2.0, 7), np.linspace(1.0, 2.0, 7), np.full(7, 2.0)])
    ref = rng.standard_normal(7) * 3.0
    ref[rng.random(7) < 0.1] = np.nan
    state = [rng.standard_normal(7), rng.uniform(-1.0, 1.0, 7), np.empty((3, 7))]  # velocity, setpoint, rows
    return ref, rng.standard_normal((delay, 7)), int(rng.integers(max(delay, 1))), limits, np.arange(1, 4) / 3.0, state


@pytest.mark.parametrize("delay", [0, 3])
def test_servo_kernel_matches_its_definition(delay):
    rng = np.random.default_rng(3)
    for _ in range(500):
        ref, queue, head, limits, fractions, (velocity, setpoint, rows) = _servo_inputs(rng, delay)
        copies = [a.copy() for a in (ref, queue, velocity, setpoint, rows)]
        want = servo.servo_period(copies[0], copies[1], head, limits, fractions, 0.08, 0.004, 0.1, *copies[2:])
        got = K.servo_kernel(ref, queue, head, limits, fractions, 0.08, 0.004, 0.1, velocity, setpoint, rows)
        assert got == want and np.count_nonzero(np.isnan(copies[0])) == 0
        for a, b in zip((ref, queue, velocity, setpoint, rows), copies):
            assert np.array_equal(a, b)


def test_servo_keeps_the_limits():
    rng = np.random.default_rng(4)
    lower, upper = -np.linspace(1.0, 2.0, 7), np.linspace(1.0, 2.0, 7)
    joint_servo = JointServo(ServoConfig(delay_cycles=0), lower, upper, np.full(7, 2.0), 400.0, 40.0, 0.004, 2)
    joint_servo.reset(np.zeros(7))
    for _ in range(500):
        previous = joint_servo.velocity.copy()
        joint_servo.set_reference(rng.standard_normal(7) * 3.0)
        assert np.all(np.abs(joint_servo.velocity) <= joint_servo.vmax + 1e-12)
        assert np.all(np.abs(joint_servo.velocity - previous) <= joint_servo._dv + 1e-12)
        assert np.all((joint_servo.lower <= joint_servo.setpoint) & (joint_servo.setpoint <= joint_servo.upper))


def test_eased_time_kernel_matches_its_definition_and_differences():
    for t in np.linspace(-1.0, 6.0, 7001):
        g, dg, ddg = paths.eased_time(float(t), 1.0, 2.0)
        assert K.warp_kernel(float(t), 1.0, 2.0) == pytest.approx((g, dg, ddg), rel=1e-15, abs=1e-15)
        h = 1e-5
        assert dg == pytest.approx(
            (paths.eased_time(t + h, 1.0, 2.0)[0] - paths.eased_time(t - h, 1.0, 2.0)[0]) / (2 * h), abs=1e-8
        )
        assert ddg == pytest.approx(
            (paths.eased_time(t + h, 1.0, 2.0)[1] - paths.eased_time(t - h, 1.0, 2.0)[1]) / (2 * h), abs=1e-4
        )


def test_random_path_kernel_matches_its_definition():
    path = RandomSmoothPath(RandomPathConfig(), np.random.default_rng(5))
    c, got, want, shift = path.config, np.empty((3, 3)), np.empty((3, 3)), np.array([0.01, -0.02, 0.03])
    for t in np.linspace(0.0, 12.0, 3001):
        K.random_path_kernel(float(t), c.start_time, c.ramp_time, path._offset, path._terms, shift, got)
        paths.random_path_state(float(t), c.start_time, c.ramp_time, path._offset, path._terms, shift, want)
        assert np.allclose(got, want, rtol=1e-13, atol=1e-14)


def test_ft_kernel_matches_numpy_rounding():
    rng = np.random.default_rng(7)
    step = np.repeat((0.005, 0.000125), 3)
    for _ in range(2000):
        wrench, offset, noise, draws = (rng.standard_normal(6) * 3 for _ in range(4))
        expected = np.round((wrench + offset + noise * draws) / step) * step
        block = np.stack([rng.standard_normal(6), draws])
        params = np.stack([offset, noise, step])
        assert np.array_equal(K.ft_kernel(wrench, params, block, 1), expected)
        assert np.array_equal(sensors.ft_reading(wrench, params, block, 1), expected)
    raw = wrench + offset + noise * draws
    unrounded = np.stack([offset, noise, np.zeros(6)])
    assert np.array_equal(K.ft_kernel(wrench, unrounded, block, 1), raw)
    assert np.array_equal(sensors.ft_reading(wrench, unrounded, block, 1), raw)


def test_draw_block_rows_are_the_generators_calls():
    block, calls = _DrawBlock(np.random.default_rng(4), 6, rows=7), np.random.default_rng(4)
    for _ in range(30):  # several blocks
        row = block.next_row()
        assert np.array_equal(block.draws[row], calls.standard_normal(6))


def test_imu_kernels_match_their_definitions():
    rng = np.random.default_rng(8)
    mount, bias = np.array([0.1, -0.05]), rng.standard_normal(3)
    params = np.abs(rng.standard_normal((2, 3)))
    for _ in range(500):
        state, draws = rng.standard_normal((3, 3)), rng.standard_normal((3, 6))
        true_values = sensors.imu_true(state, mount, np.empty(3))
        assert np.allclose(K.imu_true_kernel(state, mount, np.empty(3)), true_values, rtol=1e-13, atol=1e-13)
        expected_bias = bias + params[1] * draws[2, 3:]
        definition_bias = bias.copy()
        expected = sensors.imu_reading(state, mount, definition_bias, params, draws, 2)
        assert np.allclose(K.imu_kernel(state, mount, bias, params, draws, 2), expected, rtol=1e-13, atol=1e-13)
        assert np.array_equal(bias, expected_bias) and np.array_equal(definition_bias, expected_bias)


def test_imu_true_values_are_the_mount_points_acceleration():
    # The mount's world position p(t) = base(t) + R(psi(t)) r, differentiated twice by finite differences.
    mount, h = np.array([0.1, -0.05]), 1e-4

    def position(t):
        psi = 0.3 + 0.5 * t + 0.2 * t * t
        c, s = math.cos(psi), math.sin(psi)
        return np.array([0.2 * t * t, -0.1 * t**3]) + np.array([[c, -s], [s, c]]) @ mount

    t = 0.7
    psi, w, alpha = 0.3 + 0.5 * t + 0.2 * t * t, 0.5 + 0.4 * t, 0.4
    state = np.array([[0.0, 0.0, psi], [0.0, 0.0, w], [0.4, -0.6 * t, alpha]])
    world_acc = (position(t + h) - 2 * position(t) + position(t - h)) / h**2
    c, s = math.cos(psi), math.sin(psi)
    expected = np.array([[c, s], [-s, c]]) @ world_acc
    values = sensors.imu_true(state, mount, np.empty(3))
    assert np.allclose(values[:2], expected, atol=1e-6) and values[2] == w


def test_plate_wrench_kernel_matches_its_definition():
    rng = np.random.default_rng(9)
    for _ in range(2000):
        cfrc, com, origin = rng.standard_normal(6), rng.standard_normal(3), rng.standard_normal(3)
        rot_t = rng.standard_normal(9).reshape(3, 3).T  # a transposed view, as of site_xmat
        expected = sensors.plate_wrench(cfrc, com, origin, rot_t, np.empty(6))
        assert np.array_equal(K.plate_wrench_kernel(cfrc, com, origin, rot_t, np.empty(6)), expected)


def test_log_kernel_matches_its_definition():
    rng = np.random.default_rng(10)
    for _ in range(500):
        wrench, state, tcp, corner = (
            rng.standard_normal(6),
            rng.standard_normal((3, 3)),
            rng.standard_normal(3),
            rng.standard_normal(3),
        )
        rot_t = rng.standard_normal(9).reshape(3, 3).T
        expected = np.concatenate([[1.5], wrench[:3], state[0], state[1, :2], rot_t @ (tcp - corner)])
        assert np.array_equal(truth.log_row(np.empty(12), 1.5, wrench, state, tcp, corner, rot_t), expected)
        assert np.array_equal(K.log_kernel(np.empty(12), 1.5, wrench, state, tcp, corner, rot_t), expected)


def test_finite_and_greater_kernels_match_their_definitions():
    rng = np.random.default_rng(15)
    for _ in range(200):
        values = rng.standard_normal(6)
        values[rng.random(6) < 0.1] = rng.choice([np.nan, np.inf, -np.inf])
        assert K.all_finite(values) == world.every_finite(values)
        a, b = rng.integers(0, 3, 5), rng.integers(0, 3, 5)
        assert K.any_greater(a, b) == world.some_greater(a, b)


def test_weld_force_kernel_matches_numpy():
    rng = np.random.default_rng(11)
    kind = 0
    for _ in range(500):
        n = 20
        efc_type, efc_id, efc_force = rng.integers(0, 3, n), rng.integers(0, 3, n), rng.standard_normal(n)
        rows = efc_force[(efc_type == kind) & (efc_id == 1)][:3]
        assert K.weld_force_kernel(efc_type, efc_id, efc_force, n, kind, 1) == np.linalg.norm(rows)
        assert gripper.weld_force(efc_type, efc_id, efc_force, n, kind, 1) == np.linalg.norm(rows)


def test_cup_kernel_matches_its_definition():
    rng = np.random.default_rng(12)
    heights = np.array([0.10, 0.12, 0.08])
    limits = np.array([0.005, 0.012, 0.2])
    found = 0
    for _ in range(3000):
        # Bodies 0 (TCP) and 1 (tool), cans 2-4: the TCP near some can's top face, the tool about upside down.
        xpos = rng.uniform(-0.2, 0.2, (5, 3))
        xmat = np.array([_rotation(rng, 0.25) for _ in range(5)])
        xmat[1] = (_rotation(rng, 0.25).reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])).ravel()
        can = rng.integers(2, 5)
        axis = xmat[can].reshape(3, 3)[:, 2]
        xpos[0] = xpos[can] + 0.5 * heights[can - 2] * axis + rng.normal(0.0, 0.006, 3)
        expected = gripper.can_at_cup(xpos, xmat, 0, 1, np.array([2, 3, 4]), 0.5 * heights, limits)
        assert K.cup_kernel(xpos, xmat, 0, 1, np.array([2, 3, 4]), 0.5 * heights, limits) == expected
        found += expected >= 0
    assert 100 < found < 2900  # both outcomes, near the limits


def _rotation(rng, scale):
    """A rotation matrix (flattened, as MuJoCo's xmat) by a random small rotation vector."""
    quat = np.empty(4)
    mujoco.mju_axisAngle2Quat(quat, rng.standard_normal(3), rng.normal(0.0, scale))
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat


def _contact_model(cone):
    model = mujoco.MjModel.from_xml_string(f"""
    <mujoco><option cone="{cone}"/>
      <worldbody><geom type="plane" size="1 1 .1"/>
        <body pos="0 0 .05"><freejoint/><geom type="box" size=".05 .05 .05" condim="3"/></body>
        <body pos=".3 0 .05"><freejoint/><geom type="sphere" size=".05" condim="1"/></body>
        <body pos="-.3 0 .05"><freejoint/><geom type="box" size=".05 .05 .05" condim="3"/></body>
      </worldbody></mujoco>""")
    data = mujoco.MjData(model)
    data.qvel[0] = 0.3  # sliding: friction forces in the tangent directions
    data.qvel[13] = -0.2
    for _ in range(20):
        mujoco.mj_step(model, data)
    return model, data


@pytest.mark.parametrize("cone", ["pyramidal", "elliptic"])
def test_contact_force_kernel_matches_mj_contact_force(cone):
    model, data = _contact_model(cone)
    assert data.ncon > 1
    c, force, wrench = data.contact, np.empty(3), np.zeros(6)
    tangential = False
    for i in range(data.ncon):
        K.contact_force_kernel(c.efc_address, c.dim, c.friction, data.efc_force, i, cone == "pyramidal", force)
        mujoco.mj_contactForce(model, data, i, wrench)
        assert np.array_equal(force, wrench[:3])
        definition = safety.contact_force(
            c.efc_address, c.dim, c.friction, data.efc_force, i, cone == "pyramidal", np.empty(3)
        )
        assert np.allclose(definition, wrench[:3], rtol=1e-12, atol=1e-12)
        tangential |= bool(np.any(force[1:] != 0.0))
    assert tangential


@pytest.mark.parametrize("cone", ["pyramidal", "elliptic"])
@pytest.mark.parametrize("held", [-1, 3])
def test_robot_contact_force_kernel_matches_numpy(cone, held):
    model, data = _contact_model(cone)
    robot = np.array([False, True, True, False])  # the box and the sphere (and the held box, geom 3)
    c, wrench, total = data.contact, np.zeros(6), np.zeros(3)
    for i in range(data.ncon):
        g1, g2 = c.geom[i]
        first, second = robot[g1] or g1 == held, robot[g2] or g2 == held
        if first != second:
            mujoco.mj_contactForce(model, data, i, wrench)
            world = c.frame[i].reshape(3, 3).T @ wrench[:3]
            total = total + world if second else total - world
    arguments = (
        c.geom,
        c.efc_address,
        c.dim,
        c.friction,
        c.frame,
        data.efc_force,
        data.ncon,
        robot,
        held,
        cone == "pyramidal",
    )
    assert K.robot_contact_force_kernel(*arguments) == np.linalg.norm(total) > 0.0
    assert safety.robot_contact_force(*arguments) == pytest.approx(np.linalg.norm(total), rel=1e-12)


def test_joint_limit_kernel_matches_its_definition():
    rng = np.random.default_rng(16)
    address, lower, upper = np.array([1, 3, 4, 6]), np.full(4, -0.5), np.full(4, 0.5)
    at_limit, definition_at_limit = np.zeros(4, bool), np.zeros(4, bool)
    hits = 0
    for _ in range(500):
        qpos = rng.uniform(-0.7, 0.7, 8)
        got = K.joint_limit_kernel(qpos, address, lower, upper, at_limit)
        assert got == safety.joint_limit_hits(qpos, address, lower, upper, definition_at_limit)
        assert np.array_equal(at_limit, definition_at_limit)
        hits += got
    assert hits > 0


def _quantize(value, step):
    return np.round(value / step) * step if step > 0.0 else value


@pytest.mark.parametrize("steps", [(0.003, 0.0004), (0.0, 0.0)])
def test_encoder_kernel_matches_numpy(steps):
    kinematics = WheelKinematics(BaseDriveConfig().wheel_positions, 0.075)
    rng = np.random.default_rng(13)
    radii = 0.075 * (1.0 + 0.002 * rng.standard_normal(4))
    settings = np.array([0.075, 0.01, steps[0], 0.002, steps[1]])
    steer, expected_steer = np.zeros(4), np.zeros(4)
    for k in range(2000):
        twist = rng.standard_normal(3) * 0.3 if k % 10 else np.zeros(3)  # at rest now and then: angles kept
        draws = rng.standard_normal((2, 8))
        # The numpy steps of WheelEncoder.sample that the kernel replaces.
        speeds, expected_steer[:] = kinematics.wheel_states(twist, expected_steer)
        speeds *= 0.075 / radii
        expected = kinematics.twist_from_wheels(
            _quantize(speeds + 0.01 * draws[1, :4], steps[0]),
            _quantize(expected_steer + 0.002 * draws[1, 4:], steps[1]),
        )
        v = kinematics.contact_velocities(twist)
        direction = np.arctan2(v[:, 1], v[:, 0])
        definition_steer = steer.copy()
        definition = sensors.encoder_reading(v, direction, definition_steer, radii, settings, kinematics.pinv, draws, 1)
        values = K.encoder_kernel(v, direction, steer, radii, settings, kinematics.pinv, draws, 1)
        assert np.array_equal(values, expected) and np.array_equal(steer, expected_steer)
        assert np.allclose(definition, expected, rtol=1e-12, atol=1e-13) and np.array_equal(
            definition_steer, expected_steer
        )


@pytest.mark.parametrize("write", [K.step_kernel, step_inputs.step_inputs])
def test_step_inputs_write_the_base_and_the_controls(write):
    rng = np.random.default_rng(14)
    state, rows = rng.standard_normal((3, 3)), rng.standard_normal((2, 4))
    qpos, qvel, acc, ctrl = np.zeros(8), np.zeros(7), np.zeros(7), np.zeros(6)
    write(state, qpos, qvel, acc, np.array([0, 1, 5]), np.array([0, 2, 3]), ctrl, np.array([1, 2, 4, 5]), rows, 1)
    assert np.array_equal(qpos[[0, 1, 5]], state[0]) and np.count_nonzero(qpos) == 3
    assert np.array_equal(qvel[[0, 2, 3]], state[1]) and np.array_equal(acc[[0, 2, 3]], state[2])
    assert np.array_equal(ctrl[[1, 2, 4, 5]], rows[1]) and np.count_nonzero(ctrl) == 4


@pytest.mark.parametrize("force", [K.base_force_kernel, step_inputs.base_force])
def test_base_force_is_mass_times_acceleration_plus_bias_on_the_base_rows(force):
    rng = np.random.default_rng(17)
    mass_acc, bias, applied = rng.standard_normal(7), rng.standard_normal(7), np.zeros(7)
    force(mass_acc, bias, applied, np.array([0, 2, 3]))
    assert np.array_equal(applied[[0, 2, 3]], mass_acc[[0, 2, 3]] + bias[[0, 2, 3]]) and np.count_nonzero(applied) == 3
