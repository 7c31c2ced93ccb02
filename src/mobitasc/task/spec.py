"""The iTaSC task specification: which frames close the loop, which coordinates are what.

One kinematic chain closes the loop w -> o1 -> f1 -> f2 -> o2 -> w. All six feature
coordinates chi_f sit between f1 and f2:

    chi_f = (x, y, z, phi, theta, psi)

the position of f2 in f1 (m) and the ZYX Euler angles of f2's orientation in f1 (rad,
R = Rz(phi) Ry(theta) Rx(psi), see :mod:`mobitasc.spatial`). o1 -> f1 and f2 -> o2 are rigid.
The robot's joints are split into controlled joints q (the solver commands their velocities),
uncertainty coordinates chi_u (not controlled, not exactly known: the base pose from the
estimator), and the rest, which are treated as fixed (zero velocity).
Outputs y are a subset of chi_f (y = C_f chi_f, C_q = 0).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mobitasc.errors import TaskSpecError
from mobitasc.robots import Robot

FEATURE_NAMES = ("x", "y", "z", "phi", "theta", "psi")
ROTATIONAL = frozenset(("phi", "theta", "psi"))


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    """A task on a robot, by frame and joint names.

    Attributes:
        robot: the robot description.
        o1, o2: object frames (o1 on the manipulated object's carrier, o2 on the robot flange).
        f1, f2: feature frames, rigidly attached to o1 and o2 (same parent joint).
        controlled_joints: joints whose velocity the solver commands (q).
        uncertain_joints: joints that are uncertainty coordinates (chi_u), estimated, not commanded.
        outputs: feature coordinates used as outputs y, by name (``FEATURE_NAMES``) in any order.
        output_weights: one positive weight per output (used where outputs must be traded off:
            damped solutions near singularities and infeasible QPs). Default 1.
        joint_weights: one positive weight per controlled joint, the W of min qdot' W qdot:
            a larger weight moves less. Default 1.
    """

    robot: Robot
    o1: str
    f1: str
    o2: str
    f2: str
    controlled_joints: tuple[str, ...]
    uncertain_joints: tuple[str, ...] = ()
    outputs: tuple[str, ...] = FEATURE_NAMES
    output_weights: tuple[float, ...] | None = None
    joint_weights: tuple[float, ...] | None = None

    def __post_init__(self):
        model = self.robot.model
        parents = {}
        for field in ("o1", "f1", "o2", "f2"):
            name = getattr(self, field)
            if not isinstance(name, str) or not model.existFrame(name):
                raise TaskSpecError(f"{field}: unknown frame {name!r} in robot {self.robot.name!r}")
            parents[field] = model.frames[model.getFrameId(name)].parentJoint
        for feature, obj in (("f1", "o1"), ("f2", "o2")):
            if parents[feature] != parents[obj]:
                raise TaskSpecError(
                    f"{feature}: frame {getattr(self, feature)!r} must be rigidly attached to {obj} "
                    f"{getattr(self, obj)!r} (same parent joint)"
                )
        for field in ("controlled_joints", "uncertain_joints"):
            names = tuple(getattr(self, field))
            object.__setattr__(self, field, names)
            for name in names:
                if not model.existJointName(name):
                    raise TaskSpecError(f"{field}: unknown joint {name!r} in robot {self.robot.name!r}")
            if len(set(names)) != len(names):
                raise TaskSpecError(f"{field}: a joint is named twice in {names}")
        if not self.controlled_joints:
            raise TaskSpecError("controlled_joints: at least one joint must be controlled")
        shared = set(self.controlled_joints) & set(self.uncertain_joints)
        if shared:
            raise TaskSpecError(f"uncertain_joints: {sorted(shared)} are also controlled joints")
        outputs = tuple(self.outputs)
        object.__setattr__(self, "outputs", outputs)
        if not outputs:
            raise TaskSpecError("outputs: at least one output is needed")
        for name in outputs:
            if name not in FEATURE_NAMES:
                raise TaskSpecError(
                    f"outputs: unknown feature coordinate {name!r}; allowed: {', '.join(FEATURE_NAMES)}"
                )
        if len(set(outputs)) != len(outputs):
            raise TaskSpecError(f"outputs: a feature coordinate is named twice in {outputs}")
        object.__setattr__(self, "output_weights", _weights("output_weights", self.output_weights, len(outputs)))
        object.__setattr__(
            self, "joint_weights", _weights("joint_weights", self.joint_weights, len(self.controlled_joints))
        )

    @property
    def output_feature_indices(self) -> np.ndarray:
        """Index into chi_f of each output."""
        return np.array([FEATURE_NAMES.index(name) for name in self.outputs], dtype=int)

    def output_index(self, output: str | int) -> int:
        """Position of an output in y, by name or by index (range-checked)."""
        if isinstance(output, str):
            if output not in self.outputs:
                raise TaskSpecError(
                    f"output: {output!r} is not an output of this task; outputs: {', '.join(self.outputs)}"
                )
            return self.outputs.index(output)
        index = int(output)
        if not 0 <= index < len(self.outputs):
            raise TaskSpecError(f"output: index {index} out of range 0..{len(self.outputs) - 1}")
        return index


def _weights(field: str, values, count: int) -> tuple[float, ...]:
    if values is None:
        return (1.0,) * count
    values = tuple(float(v) for v in values)
    if len(values) != count:
        raise TaskSpecError(f"{field}: expected {count} values, got {len(values)}")
    for index, value in enumerate(values):
        if not np.isfinite(value) or value <= 0.0:
            raise TaskSpecError(f"{field}[{index}]: weight must be finite and > 0, got {value}")
    return values
