"""The base's start pose drawn per episode: in its ranges, reproducible by seed, the nominal start at zero."""

import numpy as np
import pytest

from mobitasc.experiments.scenario import ScenarioError, load_scenario
from mobitasc.sim import SimConfig, SimWorld, StartPoseConfig

RANGES = StartPoseConfig(x_range=(-0.02, 0.03), y_range=(-0.01, 0.01), yaw_range=(-0.05, 0.0))


def _world(seed: int, start_pose: StartPoseConfig = RANGES, **kwargs) -> SimWorld:
    return SimWorld(SimConfig(**{"path": "random", "start_pose": start_pose, **kwargs}), seed=seed)


def test_drawn_offsets_lie_in_their_ranges():
    offsets = np.array([RANGES.draw(np.random.default_rng(seed)) for seed in range(2000)])
    for axis, (low, high) in enumerate((RANGES.x_range, RANGES.y_range, RANGES.yaw_range)):
        assert low <= offsets[:, axis].min() and offsets[:, axis].max() <= high
        # Uniform over the range: it is covered to its ends.
        assert offsets[:, axis].min() < low + 0.02 * (high - low)
        assert offsets[:, axis].max() > high - 0.02 * (high - low)


def test_start_pose_is_reproducible_by_seed_and_shifts_the_path():
    a, b, c = _world(5), _world(5), _world(6)
    assert np.array_equal(a.start_offset, b.start_offset)
    assert not np.allclose(a.start_offset, c.start_offset)
    nominal = _world(5, StartPoseConfig())
    assert not nominal.start_offset.any()
    # Only the start pose changes: the cans, the path and the sensors draw as without a range.
    assert [can.radius for can in a.scene.cans] == [can.radius for can in nominal.scene.cans]
    assert a.camera.delay == nominal.camera.delay and np.array_equal(a.ft.offset, nominal.ft.offset)
    expected = np.empty((3, 3))
    for t in (0.0, 1.0, 7.3):
        shifted, path = a.drive.prepare(t).copy(), nominal.drive.prepare(t).copy()
        assert np.array_equal(path, nominal.path.state(t, expected))  # zero ranges: the nominal start
        assert np.allclose(shifted[0], path[0] + a.start_offset, rtol=0, atol=1e-15)
        assert np.array_equal(shifted[1:], path[1:])
    # The reset returns to the same start; the truth shows it.
    a.reset()
    assert np.allclose(a.truth().base_pose, nominal.path.state(0.0, expected)[0] + a.start_offset, rtol=0, atol=1e-15)


def test_start_pose_without_a_path_offsets_the_initial_pose():
    world = _world(3, path="none", initial_base_pose=(0.42, 0.22, 0.1))
    assert np.allclose(world.truth().base_pose, np.array([0.42, 0.22, 0.1]) + world.start_offset, rtol=0, atol=1e-15)
    assert world.start_offset.any()


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (
            {"x_range": (0.05, 0.2)},
            r"start_pose\.x_range\[1\]: 0\.2 is not allowed; expected a number in \[-0\.1, 0\.1\] m",
        ),
        (
            {"y_range": (-0.2, 0.0)},
            r"start_pose\.y_range\[0\]: -0\.2 is not allowed; expected a number in \[-0\.1, 0\.1\] m",
        ),
        (
            {"yaw_range": (0.1, -0.1)},
            r"start_pose\.yaw_range\[1\]: -0\.1 is not allowed; expected at least start_pose\.yaw_range\[0\] = 0\.1",
        ),
        ({"x_range": (0.0,)}, r"start_pose\.x_range: expected a pair"),
    ],
)
def test_bad_ranges_name_the_field_and_the_range(kwargs, field):
    with pytest.raises(ValueError, match=field):
        StartPoseConfig(**kwargs)


def test_scenario_files_set_the_ranges():
    scenario = load_scenario(overrides=["sim.start_pose.x_range=[-0.01, 0.01]", "sim.start_pose.yaw_range=[0, 0]"])
    assert scenario.sim.start_pose.x_range == (-0.01, 0.01) and scenario.sim.start_pose.yaw_range == (0.0, 0.0)
    with pytest.raises(
        ScenarioError,
        match=r"sim\.start_pose\.y_range\[1\]: 0\.5 is not allowed; expected a number in \[-0\.1, 0\.1\] m",
    ):
        load_scenario(overrides=["sim.start_pose.y_range=[0, 0.5]"])
