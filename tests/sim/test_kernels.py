"""The simulator's kernels (mobitasc.sim._kernels) against plain numpy / MuJoCo references, bit for bit."""

import math

import mujoco
import numpy as np
import pytest

from mobitasc.sim import _kernels as K
from mobitasc.sim._kernels import warp_kernel
from mobitasc.sim.base_drive import BaseDriveConfig, WheelKinematics
from mobitasc.sim.paths import RandomPathConfig, RandomSmoothPath
from mobitasc.sim.sensors import _DrawBlock
from mobitasc.sim.servo import JointServo, ServoConfig


def _servo_reference(servo, ref, state):
    """The numpy servo update the kernel replaces."""
    velocity, setpoint = state
    ref = np.where(np.isfinite(ref), ref, 0.0)
    target = np.minimum(np.maximum(ref, -servo.vmax), servo.vmax)
    v = np.minimum(np.maximum(target, velocity - servo._dv), velocity + servo._dv)
    end = np.minimum(np.maximum(setpoint + v * servo.period, servo.lower), servo.upper)
    v = (end - setpoint) / servo.period
    rows = servo._fractions[:, None] * (v * servo.period) + (setpoint + servo._ff * v)
    return v, end, rows


def test_servo_kernel_matches_numpy():
    rng = np.random.default_rng(3)
    lower, upper = -np.linspace(1.0, 2.0, 7), np.linspace(1.0, 2.0, 7)
    servo = JointServo(ServoConfig(delay_cycles=0), lower, upper, np.full(7, 2.0), 400.0, 40.0, 0.004, 2)
    servo.reset(np.zeros(7))
    for _ in range(500):
        ref = rng.standard_normal(7) * 3.0
        ref[rng.random(7) < 0.05] = np.nan
        expected = _servo_reference(servo, ref, (servo.velocity.copy(), servo.setpoint.copy()))
        bad = servo.set_reference(ref)
        assert bad == int(np.count_nonzero(~np.isfinite(ref)))
        for got, want in zip((servo.velocity, servo.setpoint, servo.rows), expected):
            assert np.array_equal(got, want)


def test_random_path_kernel_matches_python_loop():
    path = RandomSmoothPath(RandomPathConfig(), np.random.default_rng(5))
    c, out = path.config, np.empty((3, 3))
    for t in np.linspace(0.0, 12.0, 3001):
        g, dg, ddg = warp_kernel(float(t), c.start_time, c.ramp_time)
        expected = np.empty((3, 3))
        for i in range(3):
            position, rate, curvature = path._offset[i], 0.0, 0.0
            for w, phase, a, aw, aww in zip(*path._terms[:, i]):
                s = math.sin(w * g + phase)
                position += a * s
                rate += aw * math.cos(w * g + phase)
                curvature += aww * s
            expected[:, i] = position, rate * dg, rate * ddg - curvature * (dg * dg)
        assert np.array_equal(path.state(float(t), out), expected)


def test_ft_kernel_matches_numpy_rounding():
    rng = np.random.default_rng(7)
    step = np.repeat((0.005, 0.000125), 3)
    for _ in range(2000):
        wrench, offset, noise, draws = (rng.standard_normal(6) * 3 for _ in range(4))
        expected = np.round((wrench + offset + noise * draws) / step) * step
        block = np.stack([rng.standard_normal(6), draws])
        assert np.array_equal(K.ft_kernel(wrench, np.stack([offset, noise, step]), block, 1), expected)
    raw = wrench + offset + noise * draws
    assert np.array_equal(K.ft_kernel(wrench, np.stack([offset, noise, np.zeros(6)]), block, 1), raw)


def test_draw_block_rows_are_the_generators_calls():
    block, calls = _DrawBlock(np.random.default_rng(4), 6, rows=7), np.random.default_rng(4)
    for _ in range(30):  # several blocks
        row = block.next_row()
        assert np.array_equal(block.draws[row], calls.standard_normal(6))


def test_imu_kernel_matches_numpy():
    rng = np.random.default_rng(8)
    mount, bias = np.array([0.1, -0.05]), rng.standard_normal(3)
    params = np.abs(rng.standard_normal((2, 3)))
    for _ in range(500):
        state, draws = rng.standard_normal((3, 3)), rng.standard_normal((3, 6))
        expected = K.imu_true_kernel(state, mount, np.empty(3)) + bias + params[0] * draws[2, :3]
        expected_bias = bias + params[1] * draws[2, 3:]
        assert np.array_equal(K.imu_kernel(state, mount, bias, params, draws, 2), expected)
        assert np.array_equal(bias, expected_bias)


def test_plate_wrench_kernel_matches_numpy():
    rng = np.random.default_rng(9)
    for _ in range(2000):
        cfrc, com, origin = rng.standard_normal(6), rng.standard_normal(3), rng.standard_normal(3)
        rot_t = rng.standard_normal(9).reshape(3, 3).T  # a transposed view, as of site_xmat
        torque = cfrc[:3] + np.cross(com - origin, cfrc[3:])
        expected = np.concatenate([rot_t @ -cfrc[3:], rot_t @ -torque])
        assert np.array_equal(K.plate_wrench_kernel(cfrc, com, origin, rot_t, np.empty(6)), expected)


def test_log_kernel_matches_numpy():
    rng = np.random.default_rng(10)
    for _ in range(500):
        wrench, state, tcp, corner = rng.standard_normal(6), rng.standard_normal((3, 3)), rng.standard_normal(3), rng.standard_normal(3)
        rot_t = rng.standard_normal(9).reshape(3, 3).T
        expected = np.concatenate([[1.5], wrench[:3], state[0], state[1, :2], rot_t @ (tcp - corner)])
        assert np.array_equal(K.log_kernel(np.empty(12), 1.5, wrench, state, tcp, corner, rot_t), expected)


def test_weld_force_kernel_matches_numpy():
    rng = np.random.default_rng(11)
    kind = 0
    for _ in range(500):
        n = 20
        efc_type, efc_id, efc_force = rng.integers(0, 3, n), rng.integers(0, 3, n), rng.standard_normal(n)
        rows = efc_force[(efc_type == kind) & (efc_id == 1)][:3]
        assert K.weld_force_kernel(efc_type, efc_id, efc_force, n, kind, 1) == np.linalg.norm(rows)


def _can_at_cup_reference(xpos, xmat, tcp_body, tool_body, bodies, heights, limits):
    """The numpy look at the cup the kernel replaces."""
    tcp, tool_axis = xpos[tcp_body], xmat[tool_body].reshape(3, 3)[:, 2]
    for index, (body, height) in enumerate(zip(bodies, heights)):
        axis = xmat[body].reshape(3, 3)[:, 2]
        offset = tcp - (xpos[body] + 0.5 * height * axis)
        along = float(offset @ axis)
        lateral = float(np.linalg.norm(offset - along * axis))
        angle = math.acos(min(1.0, max(-1.0, -float(tool_axis @ axis))))
        if abs(along) <= limits[0] and lateral <= limits[1] and angle <= limits[2]:
            return index
    return -1


def test_cup_kernel_matches_numpy():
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
        expected = _can_at_cup_reference(xpos, xmat, 0, 1, [2, 3, 4], heights, limits)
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
    magnitude = K.robot_contact_force_kernel(c.geom, c.efc_address, c.dim, c.friction, c.frame, data.efc_force,
                                              data.ncon, robot, held, cone == "pyramidal")
    assert magnitude == np.linalg.norm(total) > 0.0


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
        values = K.encoder_kernel(v, np.arctan2(v[:, 1], v[:, 0]), steer, radii, settings, kinematics.pinv, draws, 1)
        assert np.array_equal(values, expected) and np.array_equal(steer, expected_steer)


def test_step_kernel_writes_the_base_and_the_controls():
    rng = np.random.default_rng(14)
    state, rows = rng.standard_normal((3, 3)), rng.standard_normal((2, 4))
    qpos, qvel, acc, ctrl = np.zeros(8), np.zeros(7), np.zeros(7), np.zeros(6)
    K.step_kernel(state, qpos, qvel, acc, np.array([0, 1, 5]), np.array([0, 2, 3]), ctrl, np.array([1, 2, 4, 5]), rows, 1)
    assert np.array_equal(qpos[[0, 1, 5]], state[0]) and np.count_nonzero(qpos) == 3
    assert np.array_equal(qvel[[0, 2, 3]], state[1]) and np.array_equal(acc[[0, 2, 3]], state[2])
    assert np.array_equal(ctrl[[1, 2, 4, 5]], rows[1]) and np.count_nonzero(ctrl) == 4
