"""The simulator's kernels (mobitasc.sim._kernels) against plain numpy / MuJoCo references, bit for bit."""

import math

import mujoco
import numpy as np
import pytest

from mobitasc.sim import _kernels as K
from mobitasc.sim._kernels import warp_kernel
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


@pytest.mark.parametrize("cone", ["pyramidal", "elliptic"])
def test_robot_contacts_kernel_matches_mj_contact_force(cone):
    model = mujoco.MjModel.from_xml_string(f"""
    <mujoco><option cone="{cone}"/>
      <worldbody><geom type="plane" size="1 1 .1"/>
        <body pos="0 0 .05"><freejoint/><geom type="box" size=".05 .05 .05" condim="3"/></body>
        <body pos=".3 0 .05"><freejoint/><geom type="sphere" size=".05" condim="1"/></body>
      </worldbody></mujoco>""")
    data = mujoco.MjData(model)
    data.qvel[0] = 0.3  # sliding: friction forces in the tangent directions
    for _ in range(20):
        mujoco.mj_step(model, data)
    n = data.ncon
    assert n > 1
    robot = np.array([False, True, True])  # the box and the sphere against the plane (geom1)
    index, sign, forces = np.zeros(n, np.intp), np.zeros(n), np.zeros((n, 3, 1))
    c = data.contact
    k = K.robot_contacts_kernel(c.geom, c.efc_address, c.dim, c.friction, data.efc_force, n, robot, -1,
                                cone == "pyramidal", index, sign, forces)
    assert k == n and np.all(sign == 1.0)
    wrench = np.zeros(6)
    for i in range(n):
        mujoco.mj_contactForce(model, data, i, wrench)
        assert np.array_equal(forces[i, :, 0], wrench[:3])
    assert np.any(forces[:, 1:] != 0.0)
