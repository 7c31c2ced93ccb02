"""Offscreen frames of the MuJoCo world, from a camera that keeps the plate and the arm in view."""

from __future__ import annotations

import math

import mujoco
import numpy as np

from mobitasc.robots import ARM_JOINTS
from mobitasc.sim.gl_backend import gl_context
from mobitasc.sim.scene import PLATE_BODY, TCP_BODY

# The camera looks at the middle of the plate, the arm's links and the TCP from this bearing, back
# far enough that all of them are in the picture with MARGIN around them; it follows them with
# a first-order lag so that the view glides instead of jumping with each arm motion.
AZIMUTH = 150.0  # deg, from +x about +z: the stand and the plate side by side
ELEVATION = -25.0  # deg
MARGIN = 0.2  # m beyond the farthest of them from the middle, in the picture's height
MIN_DISTANCE = 1.2  # m
LAG = 0.5  # s, time constant of the camera's following


class TrackingCamera:
    """A free MuJoCo camera whose look-at point and distance follow the plate and the arm."""

    def __init__(self, model: mujoco.MjModel):
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.azimuth, self.camera.elevation = AZIMUTH, ELEVATION
        self.bodies = [model.body(PLATE_BODY).id, model.body(TCP_BODY).id]
        self.bodies += [int(model.jnt_bodyid[model.joint(name).id]) for name in ARM_JOINTS]  # the links' origins
        self._half_view = math.tan(math.radians(0.5 * model.vis.global_.fovy))
        self._time: float | None = None

    def target(self, data: mujoco.MjData) -> tuple[np.ndarray, float]:
        """Where the camera would look and from how far, were it not lagging."""
        points = data.xpos[self.bodies]
        middle = 0.5 * (points.min(axis=0) + points.max(axis=0))
        radius = float(np.linalg.norm(points - middle, axis=1).max())
        return middle, max(MIN_DISTANCE, (radius + MARGIN) / self._half_view)

    def update(self, data: mujoco.MjData) -> mujoco.MjvCamera:
        """Move the camera toward its target by the simulated time since the last update."""
        lookat, distance = self.target(data)
        if self._time is None:
            gain = 1.0
        else:
            gain = 1.0 - math.exp(-max(0.0, data.time - self._time) / LAG)
        self._time = data.time
        self.camera.lookat[:] += gain * (lookat - self.camera.lookat)
        self.camera.distance += gain * (distance - self.camera.distance)
        return self.camera


class OffscreenRenderer:
    """Frames of ``model`` (RGB, top row first), drawn in an offscreen OpenGL context of their own.

    The contact forces are drawn as MuJoCo's arrows (``vis.map.force`` m per N). ``samples`` is the
    multisampling of the frame buffer and ``shadows`` the lamp's shadows: the two costs of a frame
    in a software renderer.
    """

    def __init__(
        self, model: mujoco.MjModel, width: int = 640, height: int = 480, *, samples: int = 4, shadows: bool = False
    ):
        self.width, self.height = width, height
        self._gl = gl_context(width, height)
        # Visual settings only: the model's physics stays as it was.
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        model.vis.quality.offsamples = samples
        self._model = model
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._context)
        self._scene = mujoco.MjvScene(model, maxgeom=2000)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows
        self._option = mujoco.MjvOption()
        self._option.flags[mujoco.mjtVisFlag.mjVIS_CONTACTFORCE] = True
        self.camera = TrackingCamera(model)
        self._viewport = mujoco.MjrRect(0, 0, width, height)
        self._pixels = np.empty((height, width, 3), dtype=np.uint8)

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """The frame of ``data`` as it is (its positions as of its last step); a view valid until the next call."""
        self._gl.make_current()
        camera = self.camera.update(data)
        mujoco.mjv_updateScene(self._model, data, self._option, None, camera, mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._viewport, self._scene, self._context)
        mujoco.mjr_readPixels(self._pixels, None, self._viewport, self._context)
        return self._pixels[::-1]  # OpenGL's rows run bottom-up

    def close(self) -> None:
        if self._gl is not None:
            self._context.free()
            self._gl.free()
            self._gl = None
