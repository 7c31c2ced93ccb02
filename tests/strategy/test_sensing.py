"""The F/T front end: its compiled step against its numpy definition, and both against what the steps mean."""

import math

import numpy as np
import pytest

from mobitasc.spatial import planar_rotation
from mobitasc.strategy.sensing import STATE_SIZE, ForceSensing, plate_force, plate_force_kernel, state_views


def _fresh():
    state = np.zeros(STATE_SIZE)
    state_views(state)["last"][:] = np.nan
    return state


def test_the_kernel_equals_the_definition_on_random_readings():
    rng = np.random.default_rng(4)
    readings = [rng.normal(0.0, 3.0, 6) for _ in range(60)]
    readings[5] = np.empty(0)  # none came
    readings[9][2] = np.nan
    readings[13] = np.zeros(3)  # wrong length: no reading
    readings[20][:3] += (0.0, 0.0, 40.0)  # a spike
    kernel_state, definition_state, kernel_count, definition_count = _fresh(), _fresh(), 0, 0
    for k, wrench in enumerate(readings):
        yaw, (ax, ay) = rng.uniform(-math.pi, math.pi), rng.normal(0.0, 2.0, 2)
        tare_gain = 0.004 if k < 35 else 0.0  # the tare holds in contact
        got = plate_force_kernel(wrench, kernel_state, kernel_count, 1.3, yaw, ax, ay, 0.2, tare_gain)
        expected = plate_force(wrench, definition_state, definition_count, 1.3, yaw, ax, ay, 0.2, tare_gain)
        assert got == expected
        kernel_count = got if got >= 0 else kernel_count
        definition_count = expected if expected >= 0 else definition_count
        np.testing.assert_allclose(kernel_state, definition_state, rtol=0, atol=1e-12, equal_nan=True)
    views = state_views(kernel_state)
    np.testing.assert_array_equal(views["force_on_f2"][:3], -views["contact_force"])
    assert not views["force_on_f2"][3:].any()


@pytest.mark.parametrize("step", [plate_force, plate_force_kernel])
def test_a_spike_is_dropped_and_the_plate_inertia_added_back(step):
    state, count, mass, yaw, acceleration = _fresh(), 0, 1.3, 0.7, np.array([0.4, -1.1])
    reading = np.array([1.0, -2.0, 5.0, 0.0, 0.0, 0.0])
    inertia = mass * planar_rotation(yaw).T @ acceleration  # m a in plate axes
    for k in range(10):
        wrench = reading.copy()
        if k == 6:
            wrench[1] += 50.0
        count = step(wrench, state, count, mass, yaw, *acceleration, 1.0, 0.0)
        # alpha = 1, no tare motion: the force is the median reading plus the inertia, the spike gone.
        np.testing.assert_allclose(state_views(state)["force"], reading[:3] + [*inertia, 0.0], rtol=0, atol=1e-12)
    assert count == 10


def test_force_sensing_counts_missing_readings_and_tares_on_request():
    sensing = ForceSensing(plate_mass=1.0, dt=0.004, force_filter=0.02)
    assert sensing.alpha == pytest.approx(0.2) and sensing.tare_gain == pytest.approx(0.004)
    resting = np.array([0.0, 0.0, -9.8, 0.0, 0.0, 0.0])
    for _ in range(5):
        sensing.update(resting, 0.0, np.zeros(2), in_contact=False)
    assert sensing.readings == 5 and not sensing.contact_force.any()  # the first reading starts the tare
    sensing.update(None, 0.0, np.zeros(2), in_contact=False)
    sensing.update(np.full(6, np.nan), 0.0, np.zeros(2), in_contact=False)
    assert sensing.missing == 2 and sensing.readings == 5
    pressed = resting + [0.0, 0.0, -4.0, 0.0, 0.0, 0.0]
    for _ in range(200):  # in contact the tare holds: the whole push shows
        sensing.update(pressed, 0.0, np.zeros(2), in_contact=True)
    assert sensing.missing == 0
    assert sensing.contact_force[2] == pytest.approx(-4.0, abs=1e-6)
    sensing.tare_now()
    sensing.update(pressed, 0.0, np.zeros(2), in_contact=True)
    assert sensing.contact_force[2] == pytest.approx(0.0, abs=1e-6)
