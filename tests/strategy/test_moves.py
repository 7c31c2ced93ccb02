"""The strategy's moves: a minimum-jerk path on its own clock."""

import pytest

from mobitasc.strategy.moves import MinJerk


def test_a_min_jerk_move_runs_on_its_own_clock():
    move = MinJerk([0.0, 1.0], [1.0, 3.0], t0=2.0, duration=2.0)
    position, rate = move.at(3.0)  # half way at real time: the closed form's midpoint
    assert position == pytest.approx([0.5, 2.0]) and rate == pytest.approx([0.9375, 1.875])
    position, rate = move.at(4.0, speed=0.5)  # a second at half speed: three quarters of the way
    s = 0.75
    assert position[0] == pytest.approx(s**3 * (10 - 15 * s + 6 * s * s))
    assert rate[0] == pytest.approx(0.5 * 30 * s * s * (1 - s) ** 2 / 2.0)
    assert not move.done()
    position, rate = move.at(10.0)
    assert move.done() and position == pytest.approx([1.0, 3.0]) and not rate.any()


def test_a_gap_in_the_clock_counts_as_its_longest_step():
    # Feedback lost for 0.5 s: the robot stood, so the move goes on from where it was.
    move = MinJerk([0.0], [1.0], t0=0.0, duration=2.0)
    move.at(0.5)
    held, _ = move.at(1.0, longest_step=0.006)  # 0.5 s later: 6 ms of the move, not 500
    plain = MinJerk([0.0], [1.0], t0=0.0, duration=2.0)
    plain.at(0.5)
    assert held == pytest.approx(plain.at(0.506)[0])
    assert move.at(1.004, longest_step=0.006)[0] == pytest.approx(plain.at(0.51)[0])  # a normal step in full
