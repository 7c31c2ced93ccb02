"""The simulator's configuration: everything that defines an episode besides the seed.

Each section is its part's own dataclass (sim.scene, sim.servo, sim.base_drive, sim.paths,
sim.sensors, sim.gripper, sim.faults); every number states its range, unit and meaning once, in
its field (:func:`mobitasc.fields.bounded`), and the section checks itself on construction.
"""

from __future__ import annotations

import dataclasses
import math

from mobitasc.errors import SimConfigError
from mobitasc.fields import bounded, check_fields
from mobitasc.robots import ARM_JOINTS, ARRANGEMENTS
from mobitasc.sim.base_drive import BaseDriveConfig, StartPoseConfig
from mobitasc.sim.faults import FaultsConfig
from mobitasc.sim.gripper import GripperConfig
from mobitasc.sim.paths import FigureEightConfig, RandomPathConfig, ShuttleConfig
from mobitasc.sim.scene import SceneConfig
from mobitasc.sim.sensors import CameraConfig, FtConfig, ImuConfig, WheelEncoderConfig
from mobitasc.sim.servo import ServoConfig

PATHS = ("auto", "figure_eight", "random", "shuttle", "none")
HOME = tuple(math.radians(a) for a in (0.0, -130.0, 30.0, 0.0, 40.0, 0.0, 135.0))  # rad, a pose clear of everything


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """Everything that defines an episode, besides the seed."""

    arrangement: str = "arm_fixed"  # one of mobitasc.robots.ARRANGEMENTS
    control_period: float = bounded(0.004, 0.001, 0.1, "s", "a whole number of physics steps")
    # The base's own path: "auto" is the figure-eight in arm_fixed and none (rest) in arm_on_base.
    path: str = "auto"
    figure_eight: FigureEightConfig = dataclasses.field(default_factory=FigureEightConfig)
    random_path: RandomPathConfig = dataclasses.field(default_factory=RandomPathConfig)
    shuttle: ShuttleConfig = dataclasses.field(default_factory=ShuttleConfig)
    initial_base_pose: tuple[float, float, float] = bounded(
        (0.0, 0.0, 0.0), -50.0, 50.0, "m, m, rad", "(x, y, psi), used without a path"
    )
    # The base's start drawn per episode around the nominal one (zero ranges: the nominal start).
    start_pose: StartPoseConfig = dataclasses.field(default_factory=StartPoseConfig)
    arm_home: tuple[float, ...] = HOME  # rad, initial arm joints, ARM_JOINTS order
    truth_rate: float = bounded(100.0, 1.0, 1000.0, "Hz", "rows of the truth log")
    record: bool = True  # keep the delivered measurements and the truth log (for export)
    scene: SceneConfig = dataclasses.field(default_factory=SceneConfig)
    servo: ServoConfig = dataclasses.field(default_factory=ServoConfig)
    base: BaseDriveConfig = dataclasses.field(default_factory=BaseDriveConfig)
    imu: ImuConfig = dataclasses.field(default_factory=ImuConfig)
    wheel: WheelEncoderConfig = dataclasses.field(default_factory=WheelEncoderConfig)
    camera: CameraConfig = dataclasses.field(default_factory=CameraConfig)
    ft: FtConfig = dataclasses.field(default_factory=FtConfig)
    gripper: GripperConfig = dataclasses.field(default_factory=GripperConfig)
    faults: FaultsConfig = dataclasses.field(default_factory=FaultsConfig)  # injected faults, none by default

    def __post_init__(self):
        if self.arrangement not in ARRANGEMENTS:
            raise SimConfigError(f"arrangement: {self.arrangement!r} is not one of {', '.join(ARRANGEMENTS)}")
        if self.path not in PATHS:
            raise SimConfigError(f"path: {self.path!r} is not one of {', '.join(PATHS)}")
        check_fields(self, "", SimConfigError)
        ratio = self.control_period / self.scene.timestep
        if abs(ratio - round(ratio)) > 1e-9 * ratio:
            raise SimConfigError(
                f"control_period: {self.control_period} must be a whole multiple of scene.timestep {self.scene.timestep}"
            )
        if len(self.arm_home) != len(ARM_JOINTS):
            raise SimConfigError(f"arm_home: expected {len(ARM_JOINTS)} joint angles, got {len(self.arm_home)}")
        if len(self.initial_base_pose) != 3:
            raise SimConfigError(f"initial_base_pose: expected (x, y, psi), got {self.initial_base_pose!r}")
