"""The MuJoCo scene agrees with the robot description, and its configuration is validated."""

import mujoco
import numpy as np
import pinocchio as pin
import pytest
from scipy.optimize import least_squares

from mobitasc.robots import ARM_JOINTS, load_arrangement
from mobitasc.sim import CanConfig, SceneConfig, SimConfig, SimWorld, build_scene
from mobitasc.sim.scene import rpy_quat
from mobitasc.spatial import rot_x, rot_y, rot_z


@pytest.mark.parametrize("arrangement", ["arm_fixed", "arm_on_base"])
def test_kinematics_match_pinocchio(arrangement):
    robot = load_arrangement(arrangement)
    scene = build_scene(robot, arrangement, SceneConfig(), np.random.default_rng(0))
    model = scene.model
    data = mujoco.MjData(model)
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(5):
        q = rng.uniform(
            np.maximum(robot.position_lower, -2.0),
            np.minimum(robot.position_upper, 2.0),
        )
        for name in robot.joint_names:
            data.qpos[model.jnt_qposadr[model.joint(name).id]] = q[robot.joint_index(name)]
        mujoco.mj_kinematics(model, data)
        for link, body in scene.link_body.items():
            pose = robot.frame_pose(q, link)
            worst = max(worst, np.abs(pose.translation - data.xpos[body]).max())
            worst = max(worst, np.abs(pose.rotation - data.xmat[body].reshape(3, 3)).max())
    assert len(scene.link_body) == len([f for f in robot.model.frames if f.type == pin.BODY]) - 1
    assert worst < 1e-9


def test_rpy_quaternion_is_urdf_convention():
    rpy = (0.9781, -0.5716, 2.3180)
    expected = rot_z(rpy[2]) @ rot_y(rpy[1]) @ rot_x(rpy[0])
    mat = np.empty(9)
    mujoco.mju_quat2Mat(mat, rpy_quat(rpy))
    assert np.allclose(mat.reshape(3, 3), expected, atol=1e-14)


def test_scene_contents_arm_fixed():
    world = SimWorld(SimConfig(path="none", initial_base_pose=(0.42, 0.22, 0.0)), seed=4)
    truth = world.truth()
    # The paper's setup: plate top at about 0.044 m above the arm's mounting surface.
    plate_top = truth.plate[2, 3] + 0.008
    assert plate_top == pytest.approx(0.0437, abs=1e-4)
    assert world.scene.floor_height == pytest.approx(-0.53)
    m = world.model
    assert m.opt.timestep == 0.002
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    assert m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC
    assert not m.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_MULTICCD
    # Nothing touches at the start but the cans on the stand and the floor.
    data = world.data
    touching = {
        tuple(
            sorted(
                (
                    m.body(m.geom_bodyid[c.geom[0]]).name,
                    m.body(m.geom_bodyid[c.geom[1]]).name,
                )
            )
        )
        for c in data.contact[: data.ncon]
    }
    assert touching <= {
        ("can_0", "pick_stand"),
        ("can_1", "pick_stand"),
        ("can_2", "pick_stand"),
    }


def test_cans_drawn_per_episode_within_ranges():
    config = SimConfig(scene=SceneConfig(cans=CanConfig(count=4)))
    sizes = []
    for seed in (0, 1):
        cans = SimWorld(config, seed=seed).scene.cans
        assert len(cans) == 4
        for can in cans:
            assert 0.030 <= can.radius <= 0.040 and 0.09 <= can.height <= 0.13 and can.mass == 0.35
        sizes.append([(c.radius, c.height) for c in cans])
    assert sizes[0] != sizes[1]


def test_pick_stand_cans_reachable_pointing_down():
    world = SimWorld(SimConfig(), seed=0)
    robot = world.robot
    arm = robot.joint_indices(ARM_JOINTS)
    lo, hi = robot.position_lower[arm], robot.position_upper[arm]
    frame = robot.frame_id("tcp_l")
    down = np.diag([1.0, -1.0, -1.0])
    margin = np.radians(10.0)
    rng = np.random.default_rng(0)
    for can in world.scene.cans:
        target = pin.SE3(down, can.position + [0.0, 0.0, 0.5 * can.height])

        def residual(x, target=target):
            q = robot.neutral()
            q[arm] = x
            pin.framesForwardKinematics(robot.model, robot.data, q)
            return pin.log6(robot.data.oMf[frame].actInv(target)).vector

        # A local solver: a few seeded starts, the pose counts as reachable if one converges.
        errors = []
        for _ in range(30):
            start = rng.uniform(lo + margin, hi - margin)
            solution = least_squares(
                residual,
                start,
                bounds=(lo + margin, hi - margin),
                xtol=1e-15,
                ftol=1e-15,
                gtol=1e-15,
            )
            errors.append(np.linalg.norm(residual(solution.x)))
            if errors[-1] < 1e-7:
                break
        assert min(errors) < 1e-7, (can.position, errors)


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: CanConfig(radius_range=(0.04, 0.03)), "cans.radius_range[1]"),
        (lambda: CanConfig(mass=-1.0), "cans.mass"),
        (lambda: SceneConfig(timestep=0.01), "scene.timestep"),
        (lambda: SimConfig(arrangement="arm_on_wall"), "arrangement"),
        (lambda: SimConfig(control_period=0.0045), "control_period"),
        (lambda: SimConfig(path="spiral"), "path"),
    ],
)
def test_bad_configuration_names_the_field(make, field):
    with pytest.raises(ValueError, match=field.replace("[", r"\[").replace("]", r"\]")):
        make()


def test_arm_home_outside_limits_is_refused():
    home = list(SimConfig().arm_home)
    home[1] = 1.5  # joint_2_l upper limit is 0.759 rad
    with pytest.raises(ValueError, match=r"arm_home\[joint_2_l\]"):
        SimWorld(SimConfig(arm_home=tuple(home)))
