"""A kinematic stand-in for the simulated world, for the EGM link tests.

It integrates the commanded joint velocities exactly and produces a deterministic stream of
sensor readings at the paper's ratios (IMU every cycle, wheel encoders every 5th, camera every
25th with a 30 ms delay, F/T every cycle), so a test can compare what crossed the link with what
the robot produced.
"""

from __future__ import annotations

import numpy as np

from mobitasc.interface import Command, Feedback, Measurement, RobotInterface

HOME = np.deg2rad([0.0, -130.0, 30.0, 0.0, 40.0, 0.0, 135.0])  # the YuMi home pose, chain order


class KinematicArm(RobotInterface):
    control_period = 0.004

    def __init__(self, q0=HOME):
        self.q0 = np.array(q0, dtype=np.float64)
        self.applied: list[np.ndarray] = []  # qdot applied in each period
        self.feedbacks: list[Feedback] = []  # every feedback produced, in order
        self.stopped = False

    def start(self) -> Feedback:
        self.t = 0.0
        self.cycle = 0
        self.q = self.q0.copy()
        self.twist = np.zeros(3)
        self.base = np.zeros(3)
        self.holding = False
        return self._feedback()

    def exchange(self, command: Command) -> Feedback:
        qdot = np.asarray(command.qdot, dtype=np.float64)
        self.applied.append(qdot.copy())
        self.q = self.q + qdot * self.control_period
        if command.base_twist is not None:
            self.twist = np.asarray(command.base_twist, dtype=np.float64).copy()
        self.base = self.base + self.twist * self.control_period
        if command.gripper_on is not None:
            self.holding = command.gripper_on
        self.t = (self.cycle + 1) * self.control_period
        self.cycle += 1
        return self._feedback()

    def stop(self) -> None:
        self.stopped = True

    def _feedback(self) -> Feedback:
        t, k = self.t, self.cycle
        meas = [Measurement("imu", t, t, np.array([np.sin(t), np.cos(t), 0.1 * k]))]
        if k % 5 == 0:
            meas.append(Measurement("wheel", t, t, self.twist.copy()))
        if k % 25 == 0 and t >= 0.03:
            meas.append(Measurement("camera", t - 0.03, t, self.base.copy()))
        wrench = np.array([0.0, 0.0, -3.43 if self.holding else 0.0, 0.01 * k, 0.0, -0.02])
        meas.append(Measurement("ft", t, t, wrench.copy()))
        fb = Feedback(time=t, q=self.q.copy(), measurements=meas, wrench=wrench, gripper_holding=self.holding)
        self.feedbacks.append(fb)
        return fb


def make_kinematic_arm() -> KinematicArm:
    """A picklable factory for :func:`mobitasc.io.egm.server.serve` in a spawned process."""
    return KinematicArm()


def serve_recording(queue, **kwargs) -> None:
    """Serve a KinematicArm (a spawned process); put (stats, [(t, qdot) received], {seqno: t sent}) in ``queue``."""
    import dataclasses

    from mobitasc.io.egm.server import serve

    received, sent = [], {}
    stats = serve(
        make_kinematic_arm,
        on_sensor=lambda t, qd: received.append((t, qd)),
        on_cycle=lambda t, seqno: sent.__setitem__(seqno, t),
        **kwargs,
    )
    queue.put((dataclasses.asdict(stats), received, sent))
