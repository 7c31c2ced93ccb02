"""The pick-and-place strategy's settings: the ``strategy`` section of a scenario."""

from __future__ import annotations

import dataclasses
import math

from mobitasc.errors import ScenarioError
from mobitasc.fields import bounded, check_fields


@dataclasses.dataclass(frozen=True)
class StrategyConfig:
    """The six-state pick-and-place strategy (paper Fig. 5). Forces are the plate's F/T reading
    in the plate frame (N): pressing down on the plate reads negative z. Measured effects of the
    values are in docs/results.md."""

    contact_force_z: float = bounded(-4.0, -20.0, -0.5, "N", "state 3 -> 4 when the z force falls below it")
    contact_force_xy: float = bounded(
        2.0,
        0.5,
        20.0,
        "N",
        "states 4 -> 5 and 5 -> 6 when |force| along the search rises this far above its sliding level",
    )
    hold_force_xy: float = bounded(
        1.0, 0.1, 10.0, "N", "the can is held against its y neighbour (or the wall) by force while x searches"
    )
    sliding_window: float = bounded(
        0.3, 0.05, 2.0, "s", "at the start of an xy search, over which its sliding force level (friction) is averaged"
    )
    force_reference_z: float = bounded(-5.0, -20.0, -0.5, "N", "z force regulated from state 4 on")
    search_speed_z: float = bounded(0.01, 0.002, 0.1, "m/s", "speed of the guarded z search")
    search_speed_xy: float = bounded(0.01, 0.002, 0.1, "m/s", "speed of the guarded x and y searches")
    search_distance_z: float = bounded(0.15, 0.005, 0.3, "m", "travel before a z search gives up")
    search_distance_xy: float = bounded(0.25, 0.005, 0.5, "m", "travel before an xy search gives up")
    approach_clearance: float = bounded(
        0.02,
        0.005,
        0.2,
        "m",
        "the held can's bottom clears the tallest can on the plate while hovering in state 2 (and the cup the tallest can on the stand before the guarded pick)",
    )
    search_clearance: float = bounded(
        0.008,
        0.002,
        0.1,
        "m",
        "between the held can's bottom and the plate top where state 2 ends and the guarded z search starts",
    )
    approach_margin: float = bounded(
        0.01, 0.0, 0.2, "m", "from the walls (beyond the largest can radius) where state 2 ends"
    )
    transport_time: float = bounded(
        2.0,
        0.5,
        30.0,
        "s",
        "each long move: the return to the stand, the approach above a can there, the state-2 joint-space move",
    )
    approach_speed: float = bounded(
        0.15,
        0.01,
        1.0,
        "m/s",
        "mean speed of each state-2 move in f1 (level to above the search start, then down to it)",
    )
    lift_time: float = bounded(
        1.0, 0.2, 30.0, "s", "the vertical lift after the pick and the retract after the release"
    )
    impedance_mass: float = bounded(1.0, 0.0, 100.0, "kg", "M of the position impedances", low_open=True)
    impedance_damping: float = bounded(60.0, 0.0, 1e4, "N s/m", "D of the position impedances")
    impedance_stiffness: float = bounded(900.0, 0.0, 1e5, "N/m", "K of the position impedances")
    force_damping: float = bounded(
        150.0,
        0.0,
        1e5,
        "N s/m",
        "D of the force controllers: a velocity error e of the base estimate biases the force by D e",
        low_open=True,
    )
    rotation_kp: float = bounded(8.0, 0.0, 100.0, "1/s", "PI on the Euler angles, proportional gain")
    rotation_ki: float = bounded(2.0, 0.0, 100.0, "1/s^2", "PI on the Euler angles, integral gain")
    elbow_clearance: float = bounded(
        0.12, 0.0, 0.5, "m", "the elbow keeps this far above the plate's borders (null space)"
    )
    force_filter: float = bounded(0.02, 0.0, 1.0, "s", "time constant of the low-pass on the F/T reading")
    pose_smoothing: float = bounded(
        0.3, 0.0, 2.0, "s", "over which the controller takes up the estimator's pose corrections"
    )
    pick_speed: float = bounded(0.03, 0.002, 0.1, "m/s", "speed of the guarded descent onto the can at the stand")
    posture: tuple[float, ...] = bounded(
        tuple(math.radians(a) for a in (-33.8, -15.5, 68.0, 22.2, -108.9, -24.5, -42.1)),
        -2 * math.pi,
        2 * math.pi,
        "rad",
        "the arm's preferred posture (null space), 7 joints",
    )
    posture_gain: float = bounded(0.5, 0.0, 10.0, "1/s", "pull towards the preferred posture")
    manipulability_gain: float = bounded(
        0.2,
        0.0,
        10.0,
        "rad^2/s",
        "placing, the null space also climbs the arm's manipulability (log det), away from singular postures; 0: off",
    )
    ik_settle_time: float = bounded(
        3.0,
        0.0,
        20.0,
        "s",
        "a joint-space move's solve goes on this long on the model once at its goal, settling the null space",
    )
    lift_height: float = bounded(
        0.06,
        0.01,
        0.3,
        "m",
        "the lifted can's bottom clears the tallest can on the stand (the transport that follows can dip)",
    )
    retract_height: float = bounded(
        0.05, 0.01, 0.3, "m", "the TCP rises at least this after the release (and in a safe hold)"
    )
    state_timeout: float = bounded(15.0, 1.0, 300.0, "s", "the longest any one state may last")
    safety_force: float = bounded(25.0, 1.0, 200.0, "N", "any F/T force above it stops the can: retract and hold")
    ft_loss_cycles: int = bounded(
        5, 1, 1000, "cycles", "control cycles without a finite F/T reading before a safe hold", integer=True
    )
    pose_sigma_limit: float = bounded(
        0.02, 0.001, 1.0, "m", "base position uncertainty (1 sigma) above which placing stops: safe hold"
    )

    def __post_init__(self):
        check_fields(self, "strategy", ScenarioError)
        if len(self.posture) != 7:
            raise ScenarioError(f"strategy.posture: {self.posture!r} must be 7 joint angles within [-2 pi, 2 pi] rad")
