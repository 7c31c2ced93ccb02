"""The MuJoCo world that stands in for the robot: scene, drives, sensors and the robot interface."""

from mobitasc.io.logs.sensor_log import write_sensor_log
from mobitasc.sim.base_drive import (
    BaseDrive,
    BaseDriveConfig,
    StartPoseConfig,
    WheelKinematics,
)
from mobitasc.sim.config import SimConfig
from mobitasc.sim.export import export_episode, write_truth
from mobitasc.sim.gripper import GripperConfig
from mobitasc.sim.paths import (
    BasePath,
    CirclePath,
    FigureEight,
    FigureEightConfig,
    RandomPathConfig,
    RandomSmoothPath,
)
from mobitasc.sim.scene import CanConfig, SceneConfig, StandConfig, build_scene
from mobitasc.sim.sensors import CameraConfig, FtConfig, ImuConfig, WheelEncoderConfig
from mobitasc.sim.servo import ServoConfig
from mobitasc.sim.truth import Truth
from mobitasc.sim.world import SimRobot, SimWorld

__all__ = [
    "BaseDrive",
    "BaseDriveConfig",
    "BasePath",
    "CameraConfig",
    "CanConfig",
    "CirclePath",
    "FigureEight",
    "FigureEightConfig",
    "FtConfig",
    "GripperConfig",
    "ImuConfig",
    "RandomPathConfig",
    "RandomSmoothPath",
    "SceneConfig",
    "ServoConfig",
    "SimConfig",
    "SimRobot",
    "SimWorld",
    "StandConfig",
    "StartPoseConfig",
    "Truth",
    "WheelEncoderConfig",
    "WheelKinematics",
    "build_scene",
    "export_episode",
    "write_sensor_log",
    "write_truth",
]
