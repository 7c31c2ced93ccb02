import pytest

from mobitasc.robots import ARM_JOINTS, BASE_JOINTS
from mobitasc.task import ConstraintBank, ForceConstraint, ImpedanceConstraint, PIConstraint, TaskSpec, TaskSpecError
from mobitasc.task.presets import shelf_corner_task


def spec(robot, **overrides):
    fields = dict(
        o1="plate",
        f1="plate_corner",
        o2="link_7_l",
        f2="tcp_l",
        controlled_joints=ARM_JOINTS,
        uncertain_joints=BASE_JOINTS,
    )
    fields.update(overrides)
    return TaskSpec(robot, **fields)


@pytest.mark.parametrize(
    "overrides,pattern",
    [
        (dict(f1="corner_of_nothing"), r"^f1: unknown frame 'corner_of_nothing'"),
        (dict(o2="flange"), r"^o2: unknown frame 'flange'"),
        (dict(f2="plate_corner"), r"^f2: frame 'plate_corner' must be rigidly attached to o2"),
        (dict(controlled_joints=("joint_9_l",)), r"^controlled_joints: unknown joint 'joint_9_l'"),
        (dict(uncertain_joints=("base_x", "joint_1_l")), r"^uncertain_joints: \['joint_1_l'\] are also controlled"),
        (dict(outputs=("x", "w")), r"^outputs: unknown feature coordinate 'w'"),
        (dict(output_weights=(1, 1, 1, 1, 1, 0)), r"^output_weights\[5\]: weight must be finite and > 0, got 0"),
        (dict(joint_weights=(1, 1, 1, -2, 1, 1, 1)), r"^joint_weights\[3\]: weight must be finite and > 0, got -2"),
        (dict(joint_weights=(1, 1)), r"^joint_weights: expected 7 values, got 2"),
    ],
)
def test_bad_specifications_name_the_field(arm_fixed, overrides, pattern):
    with pytest.raises(TaskSpecError, match=pattern):
        spec(arm_fixed, **overrides)


def test_output_index_out_of_range_and_unknown_output(arm_fixed):
    task = shelf_corner_task(arm_fixed, outputs=("x", "y", "z"))
    bank = ConstraintBank(task)
    with pytest.raises(TaskSpecError, match=r"^output: index 3 out of range 0..2"):
        bank.set(3, PIConstraint(kp=1.0))
    with pytest.raises(TaskSpecError, match=r"^output: 'phi' is not an output"):
        bank.set("phi", PIConstraint(kp=1.0))


@pytest.mark.parametrize(
    "build,pattern",
    [
        (lambda: ImpedanceConstraint(M=0.0, D=1.0, K=1.0), r"^M: 0.0 is not allowed; inertia must be > 0"),
        (lambda: ImpedanceConstraint(M=-1.0, D=1.0, K=1.0), r"^M: -1.0 is not allowed"),
        (lambda: ImpedanceConstraint(M=1.0, D=-1.0, K=1.0), r"^D: -1.0 is not allowed"),
        (lambda: ForceConstraint(force_reference=5.0, M=0.0, D=1.0), r"^M: 0.0 is not allowed"),
        (lambda: ForceConstraint(force_reference=float("nan"), M=1.0, D=1.0), r"^force_reference: nan is not allowed"),
        (lambda: PIConstraint(kp=-1.0), r"^kp: -1.0 is not allowed"),
    ],
)
def test_bad_controller_parameters_name_the_field(build, pattern):
    with pytest.raises(TaskSpecError, match=pattern):
        build()
