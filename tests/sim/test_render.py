"""Offscreen frames of the default scene: lit and coloured, not dark grey; the dressing leaves the physics alone."""

import os
import subprocess
import sys

import mujoco
import numpy as np
import pytest

from mobitasc.errors import RenderError
from mobitasc.robots import ARM_JOINTS, load_arrangement
from mobitasc.sim import SceneConfig, SimConfig, SimWorld, build_scene, gl_backend
from mobitasc.sim import scene as scene_module
from mobitasc.sim.render import OffscreenRenderer, TrackingCamera

# ITU-R BT.601 luma of 8-bit RGB.
LUMA = np.array([0.299, 0.587, 0.114])


def _frames(world, count=3):
    renderer = OffscreenRenderer(world.model, 320, 240)
    try:
        frames = []
        for azimuth in np.linspace(0.0, 240.0, count):  # the scene from three sides
            renderer.camera.camera.azimuth = 150.0 + azimuth
            frames.append(renderer.render(world.data).copy())
        return frames
    finally:
        renderer.close()


@pytest.fixture(scope="module")
def world():
    world = SimWorld(SimConfig(), seed=0)
    mujoco.mj_forward(world.model, world.data)
    return world


def test_frames_of_the_default_scene_are_bright_and_have_contrast(world):
    for frame in _frames(world):
        assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
        luma = frame @ LUMA
        # The undressed scene (default grey under the headlight) gave mean 34, std 13.
        assert 80.0 < luma.mean() < 230.0
        assert luma.std() > 30.0
        # Colour, not grey: the cans' red, orange and green, the base's blue.
        spread = frame.max(axis=2).astype(int) - frame.min(axis=2)
        assert (spread > 100).mean() > 0.01


def test_the_camera_keeps_the_plate_and_the_arm_in_the_picture():
    world = SimWorld(SimConfig(), seed=0)
    model, data = world.model, world.data
    lower, upper = model.jnt_range[[model.joint(n).id for n in ARM_JOINTS]].T
    rng = np.random.default_rng(5)
    half = np.tan(np.radians(0.5 * model.vis.global_.fovy))
    for _ in range(4):  # the arm stretched out anywhere in its joint ranges
        data.qpos[world.scene.arm_qpos] = rng.uniform(0.8 * lower, 0.8 * upper)
        mujoco.mj_forward(model, data)
        camera = TrackingCamera(model)
        view = mujoco.MjvScene(model, maxgeom=2000)
        option = mujoco.MjvOption()
        mujoco.mjv_updateScene(model, data, option, None, camera.update(data), mujoco.mjtCatBit.mjCAT_ALL, view)
        eye = view.camera[0]
        forward, up = np.array(eye.forward), np.array(eye.up)
        right = np.cross(forward, up)
        arm = [model.jnt_bodyid[model.joint(name).id] for name in ARM_JOINTS]
        for body in [model.body("plate").id, model.body("tcp_l").id, *arm]:
            offset = data.xpos[body] - np.array(eye.pos)
            depth = offset @ forward
            assert depth > 0.0
            # Inside the frame (4:3) with room to spare.
            assert abs(offset @ up) / depth < 0.9 * half and abs(offset @ right) / depth < 0.9 * half * 4 / 3


def test_the_dressing_is_visual_only(monkeypatch):
    robot = load_arrangement("arm_fixed")

    def trajectory():
        model = build_scene(robot, "arm_fixed", SceneConfig(), np.random.default_rng(3)).model
        data = mujoco.MjData(model)
        data.ctrl[:] = 0.3  # the servos swing the arm down onto the stand and the cans
        states = []
        for _ in range(400):
            mujoco.mj_step(model, data)
            states.append(np.concatenate([data.qpos, data.qvel, data.efc_force[: data.nefc]]))
        return np.concatenate(states)

    dressed = trajectory()
    monkeypatch.setattr(scene_module, "dress_scene", lambda spec, arm_links: None)
    bare = trajectory()
    assert np.array_equal(dressed, bare)


@pytest.fixture
def fresh_choice(monkeypatch):
    """The backend chosen anew, the environment restored afterwards."""
    monkeypatch.setattr(gl_backend, "_chosen", None)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)


def test_egl_is_chosen_where_it_starts(fresh_choice, monkeypatch):
    monkeypatch.setattr(gl_backend, "egl_works", lambda: True)
    assert gl_backend.choose_backend() == "egl"


def test_osmesa_is_the_fallback_where_egl_does_not_start(fresh_choice, monkeypatch):
    monkeypatch.setattr(gl_backend, "egl_works", lambda: False)
    monkeypatch.setattr(gl_backend, "osmesa_installed", lambda: True)
    assert gl_backend.choose_backend() == "osmesa"
    assert os.environ["MUJOCO_GL"] == os.environ["PYOPENGL_PLATFORM"] == "osmesa"


def test_without_egl_and_osmesa_the_error_says_what_to_install(fresh_choice, monkeypatch):
    monkeypatch.setattr(gl_backend, "egl_works", lambda: False)
    monkeypatch.setattr(gl_backend, "osmesa_installed", lambda: False)
    with pytest.raises(RenderError, match="no offscreen OpenGL: .* apt-get install"):
        gl_backend.choose_backend()


def test_mujoco_gl_in_the_environment_is_obeyed_or_refused(fresh_choice, monkeypatch):
    monkeypatch.setattr(gl_backend, "egl_works", lambda: pytest.fail("probed although MUJOCO_GL names a backend"))
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    assert gl_backend.choose_backend() == "osmesa"
    monkeypatch.setattr(gl_backend, "_chosen", None)
    monkeypatch.setenv("MUJOCO_GL", "wgl")
    with pytest.raises(RenderError, match=r"MUJOCO_GL = 'wgl': offscreen video needs one of egl, osmesa"):
        gl_backend.choose_backend()


def test_the_osmesa_fallback_renders_the_scene_too():
    # In a process of its own: PyOpenGL keeps the platform it first loaded for the process.
    child = """
import mujoco, numpy as np
from mobitasc.sim import SimConfig, SimWorld, gl_backend
from mobitasc.sim.render import OffscreenRenderer
world = SimWorld(SimConfig(), seed=0)
mujoco.mj_forward(world.model, world.data)
renderer = OffscreenRenderer(world.model, 160, 120)
luma = renderer.render(world.data) @ np.array([0.299, 0.587, 0.114])
print(gl_backend.choose_backend(), luma.mean(), luma.std())
"""
    env = {**os.environ, "MUJOCO_GL": "osmesa"}
    env.pop("PYOPENGL_PLATFORM", None)
    done = subprocess.run([sys.executable, "-c", child], env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    backend, mean, std = done.stdout.split()
    assert backend == "osmesa" and 80.0 < float(mean) < 230.0 and float(std) > 30.0
