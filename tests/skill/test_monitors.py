"""Every monitor kind against a signal whose crossing is known: recorded forces where the controller
switched, and synthetic ramps, steps and stops."""

import pathlib

import numpy as np
import pytest

from mobitasc.skill.monitors import (
    After,
    All,
    Any,
    At,
    CycleView,
    Event,
    Flag,
    ForceAbove,
    ForceBelow,
    ForceChangesBy,
    Moved,
    Not,
    Still,
)

DT = 0.004
RECORDED = pathlib.Path(__file__).with_name("data") / "contact_can0.csv"


def recorded_contact():
    """Seed 0's first can from contact_z to its release: time, the state each cycle ended in, forces."""
    table = np.genfromtxt(RECORDED, delimiter=",", names=True, dtype=None, encoding="utf-8", skip_header=2)
    return table["t"], table["state"], np.column_stack([table["fx"], table["fy"], table["fz"]])


def first_firing(monitor, forces, times, entry, y=None):
    """Replay cycles after the state's entry row; the row at which the monitor first holds."""
    view = CycleView()
    view.dt = DT
    for k in range(entry + 1, len(times)):
        view.elapsed = times[k] - times[entry]
        view.force = forces[k]
        if y is not None:
            view.y = y[k]
        if hasattr(monitor, "update"):
            monitor.update(view)
        if monitor.check(view):
            return k
    return None


def test_a_force_below_fires_where_the_recorded_z_search_found_the_plate():
    t, state, force = recorded_contact()
    entry = int(np.flatnonzero(state == "contact_z")[0])
    switch = int(np.flatnonzero(state == "contact_y")[0])
    assert first_firing(ForceBelow(2, -4.0), force, t, entry) == switch


@pytest.mark.parametrize(("state", "axis", "following"), [("contact_y", 1, "contact_x"), ("contact_x", 0, "release")])
def test_a_force_change_over_the_sliding_level_fires_where_the_recorded_search_found_contact(state, axis, following):
    t, states, force = recorded_contact()
    entry = int(np.flatnonzero(states == state)[0])
    switch = int(np.flatnonzero(states == following)[0])
    # The log's times are rounded to the millisecond: the sample 0.3 s in, which the run's clock put
    # just inside the 0.3 s window, is counted as the run counted it.
    window = 0.3 + DT / 2
    monitor = ForceChangesBy(axis, 2.0, window)
    assert first_firing(monitor, force, t, entry) == switch
    # The level is the mean force over the window (the friction of the sliding can).
    inside = (t[entry + 1 :] - t[entry]) < window
    assert monitor.samples == 75 and monitor.level == pytest.approx(force[entry + 1 :][inside, axis].mean())


def test_a_force_change_never_fires_inside_its_window():
    times = np.arange(0, 1.0, DT)
    forces = np.zeros((len(times), 3))
    forces[10:, 1] = 5.0  # a step at 40 ms: inside the window, so it is part of the level
    assert first_firing(ForceChangesBy(1, 2.0, 0.3), forces, times, 0) is None


def test_a_force_above_fires_on_the_first_sample_past_it():
    times = np.arange(0, 1.0, DT)
    forces = np.zeros((len(times), 3))
    forces[:, 0] = np.linspace(0, 10, len(times))
    crossing = int(np.flatnonzero(forces[:, 0] > 6.0)[0])
    assert first_firing(ForceAbove(0, 6.0), forces, times, 0) == crossing


def test_moved_and_at_fire_where_an_output_ramp_crosses():
    times = np.arange(0, 2.0, DT)
    y = np.zeros((len(times), 6))
    y[:, 1] = 0.05 - 0.01 * times  # a search in -y at 1 cm/s
    view = CycleView()
    view.entry = y[0]
    moved, at = Moved(1, 0.005), At(1, 0.042, 0.0005)
    fired = {"moved": None, "at": None}
    for k in range(len(times)):
        view.y = y[k]
        for name, monitor in (("moved", moved), ("at", at)):
            if fired[name] is None and monitor.check(view):
                fired[name] = k
    assert fired["moved"] == int(np.flatnonzero(np.abs(y[:, 1] - 0.05) > 0.005)[0])
    assert fired["at"] == int(np.flatnonzero(np.abs(y[:, 1] - 0.042) <= 0.0005)[0])


def test_still_fires_once_the_outputs_have_been_slow_for_its_time():
    times = np.arange(0, 2.0, DT)
    x = np.minimum(times, 1.0) * 0.02  # moves at 2 cm/s, stops at 1 s
    y = np.zeros((len(times), 6))
    y[:, 0] = x
    monitor = Still([0], 0.002, 0.3)
    fired = first_firing(monitor, np.zeros((len(times), 3)), times, 0, y)
    assert times[fired] == pytest.approx(1.0 + 0.3, abs=2 * DT)
    # A stop that does not last long enough does not count.
    y[:, 0] = np.where((times > 0.5) & (times < 0.7), 0.01, 0.02 * times)
    assert first_firing(Still([0], 0.002, 0.3), np.zeros((len(times), 3)), times, 0, y) is None


def test_after_and_event_and_the_flags():
    view = CycleView()
    view.elapsed = 0.2
    assert not After(0.2).check(view)
    view.elapsed = 0.204
    assert After(0.2).check(view)
    assert not Event("go").check(view)
    view.events.add("go")
    assert Event("go").check(view)
    for attribute in ("holding", "base_known", "items_left", "move_done", "reached"):
        setattr(view, attribute, True)
        assert Flag(attribute, True).check(view) and not Flag(attribute, False).check(view)


def test_combinations_follow_their_logic():
    view = CycleView()
    true, false = Flag("holding", True), Flag("holding", False)
    view.holding = True
    assert All([true, true]).check(view) and not All([true, false]).check(view)
    assert Any([false, true]).check(view) and not Any([false, false]).check(view)
    assert Not(false).check(view) and not Not(true).check(view)
