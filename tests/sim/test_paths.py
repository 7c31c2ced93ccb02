"""The random path's fast state() against independent evaluations; the drive's reuse of a path state."""

import math

import numpy as np
import pytest

from mobitasc.sim import BaseDrive, BaseDriveConfig, RandomPathConfig, RandomSmoothPath


def _reference(path: RandomSmoothPath, t: float) -> np.ndarray:
    """The documented path, vectorized: x = c + sum A (sin(w g + phi) - sin(phi)), chain rule through g."""
    c = path.config
    tau = t - c.start_time
    ramp = c.ramp_time
    if tau <= 0.0:
        g = dg = ddg = 0.0
    elif tau < ramp:
        g = 0.5 * tau - ramp / (2 * np.pi) * np.sin(np.pi * tau / ramp)
        dg = 0.5 * (1 - np.cos(np.pi * tau / ramp))
        ddg = 0.5 * np.pi / ramp * np.sin(np.pi * tau / ramp)
    else:
        g, dg, ddg = tau - 0.5 * ramp, 1.0, 0.0
    w, phi, a = path._w, path._phase, path._amp
    start = np.array([c.center[0], c.center[1], c.yaw])
    position = start + np.sum(a * (np.sin(w * g + phi) - np.sin(phi)), axis=1)
    d1 = np.sum(a * w * np.cos(w * g + phi), axis=1)  # d/dg
    d2 = -np.sum(a * w * w * np.sin(w * g + phi), axis=1)  # d2/dg2
    return np.array([position, d1 * dg, d1 * ddg + d2 * dg * dg])


@pytest.mark.parametrize("seed, terms, start_time", [(0, 4, 0.0), (1, 1, 0.5), (7, 12, 3.0)])
def test_random_path_matches_the_formula(seed, terms, start_time):
    config = RandomPathConfig(terms=terms, start_time=start_time, ramp_time=1.5)
    path = RandomSmoothPath(config, np.random.default_rng(seed))
    out = np.empty((3, 3))
    times = np.concatenate([np.linspace(0.0, 120.0, 4001), [start_time, start_time + 1.5, start_time + 0.75]])
    for t in times:
        assert np.abs(path.state(float(t), out) - _reference(path, float(t))).max() < 1e-13, t
    # It starts at rest at the configured pose.
    path.state(0.0, out)
    assert np.allclose(out[0], [*config.center, config.yaw], atol=1e-15) and not out[1:].any()


def test_random_path_derivatives_by_finite_differences():
    path = RandomSmoothPath(RandomPathConfig(terms=6), np.random.default_rng(5))
    lo, hi, mid = np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3))
    h = 1e-5
    # In the ramp, at its end and long after (large arguments of the sines).
    for t in np.concatenate([np.linspace(0.05, 1.95, 20), [2.0 + 3e-5], np.linspace(2.1, 300.0, 40)]):
        path.state(t - h, lo)
        path.state(t + h, hi)
        path.state(t, mid)
        assert np.abs((hi[0] - lo[0]) / (2 * h) - mid[1]).max() < 1e-8
        assert np.abs((hi[1] - lo[1]) / (2 * h) - mid[2]).max() < 1e-8


def test_drive_reuses_the_path_state_only_at_the_same_time():
    path = RandomSmoothPath(RandomPathConfig(), np.random.default_rng(2))
    drive = BaseDrive(BaseDriveConfig(), path, (0.0, 0.0, 0.0), 0.002)
    expected = np.empty((3, 3))
    for t in (0.0, 0.002, 0.002, 1.0, 1.0, 0.5, 3.3):
        assert np.array_equal(drive.prepare(t), path.state(t, expected)), t
    # A state written from outside is overwritten at the next new time, and after a reset.
    drive.state[:] = math.nan
    assert np.array_equal(drive.prepare(3.4), path.state(3.4, expected))
    drive.state[:] = math.nan
    drive.reset()
    assert np.array_equal(drive.prepare(0.0), path.state(0.0, expected))
