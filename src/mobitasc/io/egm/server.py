"""The robot side of EGM, for tests and simulation: an ABB controller stand-in around any robot.

:class:`EgmRobotServer` wraps a :class:`~mobitasc.interface.RobotInterface` (the MuJoCo world, or a
kinematic fake in the tests) and behaves as the robot controller does in joint-velocity mode
(``\\PosCorrGain:=0``):

- every control period it reads the robot's feedback and sends an ``EgmRobot`` (degrees, the
  7-axis mapping of :mod:`mobitasc.io.egm.link`) to the controller, with the side-channel records
  of the same cycle sent just before it;
- it then reads its UDP queue until the next cycle; the newest valid ``EgmSensor`` speed
  reference is applied for the next period, and without a new one the last reference is kept;
- it takes datagrams only from the controller's EGM and side ports (the address it sends to),
  within each kind's size bound and a forward sequence-number window, and clamps speed
  references to ``speed_limit`` as the robot controller does; the rest is counted and logged at
  most once a second (:mod:`mobitasc.io.egm.screening`);
- a reading it cannot put on the wire (a non-finite time stamp) is counted and dropped, and the
  session goes on; non-finite readings themselves travel as they are (NaN is a double);
- with no valid ``EgmSensor`` for ``comm_timeout`` (``\\CommTimeout``) it ends the session and
  stops the robot;
- with ``faults`` (a :class:`~mobitasc.io.egm.faults.LinkFaultInjector`) it loses the datagrams that
  the scenario's link faults lose, both ways, before they are sent or handled (the robot's
  ``contact_time`` attribute, if it has one, is the origin of a ``contact`` trigger).

It runs as its own process with :func:`serve` (give it a picklable robot factory, e.g. to a
``multiprocessing`` spawn context) or from the command line::

    python -m mobitasc.io.egm.server --robot package.module:factory --duration 10
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import logging
import math
import select
import socket
import threading
import time
import typing
from collections.abc import Callable

import numpy as np

from mobitasc.interface import Command, Feedback, RobotInterface
from mobitasc.io.egm import side_channel
from mobitasc.io.egm.codec import (
    EgmDecodeError,
    EgmSensor,
    ForceLayout,
)
from mobitasc.io.egm.mapping import IRB14000_SPEED_LIMIT, N_ARM_JOINTS
from mobitasc.io.egm.messages import feedback_message, speed_reference
from mobitasc.io.egm.screening import (
    MAX_EGM_DATAGRAM,
    SEQNO_WINDOW,
    Peer,
    RejectLog,
    clamp_speed,
    read_datagram,
    seqno_newer,
    seqno_step,
)

if typing.TYPE_CHECKING:  # the simulator's import stays out of a bare server
    from mobitasc.io.egm.faults import LinkFaultInjector

__all__ = ["EgmRobotServer", "EgmServerStats", "serve"]

log = logging.getLogger(__name__)

_DRAIN_BUDGET = 0.0005  # s spent reading one socket before the cycle's deadline is looked at again


@dataclasses.dataclass
class EgmServerStats:
    """What the robot side sent, received and dropped, and why the session ended."""

    cycles: int = 0  # EgmRobot datagrams sent
    sensor_received: int = 0
    sensor_accepted: int = 0  # valid and newer than the last one
    sensor_foreign: int = 0  # from another address or port than the controller's EGM port
    sensor_oversize: int = 0  # longer than MAX_EGM_DATAGRAM: not decoded
    sensor_malformed: int = 0
    sensor_invalid: int = 0  # decoded, but no usable 7-axis finite speedRef
    sensor_stale: int = 0
    sensor_seqno_jump: int = 0  # a sequence number more than SEQNO_WINDOW ahead
    sensor_clamped: int = 0  # accepted references with a joint above speed_limit, applied clamped
    side_received: int = 0
    side_accepted: int = 0
    side_foreign: int = 0
    side_oversize: int = 0
    side_malformed: int = 0
    side_stale: int = 0  # side commands not newer than the last one (or past the window)
    unencodable: int = 0  # feedback records that could not be put on the wire (dropped)
    send_errors: int = 0
    overruns: int = 0  # cycles that started more than a period late
    # Lost by injected link faults: EgmRobot and EgmSensor datagrams, side records either way.
    lost_to_controller: int = 0
    lost_to_robot: int = 0
    side_lost: int = 0
    outage_cycles: int = 0  # cycles whose EgmRobot an egm_outage lost
    outage_stopped_cycles: int = 0  # of those, cycles run with a zero speed reference
    lost_by_fault: dict = dataclasses.field(default_factory=dict)  # datagrams lost, by fault kind
    ended_by: str = ""  # "duration", "stop_event" or "comm_timeout"


class EgmRobotServer:
    """An ABB robot controller stand-in that drives ``robot`` from EGM speed references."""

    def __init__(
        self,
        robot: RobotInterface,
        *,
        controller_host: str = "127.0.0.1",
        controller_egm_port: int = 6510,
        controller_side_port: int | None = 6520,
        bind_host: str = "127.0.0.1",
        egm_port: int = 0,
        side_port: int = 0,
        comm_timeout: float = 1.0,
        force_layout: ForceLayout = ForceLayout.RW_6_07,
        on_sensor: Callable[[float, np.ndarray], None] | None = None,
        on_cycle: Callable[[float, int], None] | None = None,
        faults: LinkFaultInjector | None = None,
        speed_limit=IRB14000_SPEED_LIMIT,
    ):
        if not (math.isfinite(comm_timeout) and comm_timeout > 0):
            raise ValueError(f"comm_timeout = {comm_timeout!r} must be a positive number of seconds")
        self.robot = robot
        self.controller_egm = (controller_host, controller_egm_port)
        self.controller_side = None if controller_side_port is None else (controller_host, controller_side_port)
        # The controller answers from the ports it listens on: those are the only sources taken.
        self._controller = Peer(controller_host, controller_egm_port)
        self._controller_side = Peer(controller_host, controller_side_port)
        self._rejects = RejectLog(log, "EGM robot")
        self.speed_limit = None if speed_limit is None else np.asarray(speed_limit, dtype=np.float64)
        if self.speed_limit is not None and not (
            self.speed_limit.shape == (N_ARM_JOINTS,) and np.all(np.isfinite(self.speed_limit) & (self.speed_limit > 0))
        ):
            raise ValueError(f"speed_limit = {speed_limit!r} must be {N_ARM_JOINTS} positive rad/s or None")
        self.comm_timeout = comm_timeout
        self.force_layout = force_layout
        # Observers for tests and timing: (perf_counter time, qdot rad/s) of each accepted
        # reference, and (perf_counter time, seqno) of each EgmRobot sent.
        self.on_sensor = on_sensor
        self.on_cycle = on_cycle
        self.stats = EgmServerStats()
        self.faults = faults
        self._robot_time = 0.0  # the current cycle's robot time, the link faults' clock
        self._egm_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._egm_sock.bind((bind_host, egm_port))
        self._side_sock = None
        if self.controller_side is not None:
            self._side_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self._side_sock.bind((bind_host, side_port))
        # One byte over each kind's bound: a longer datagram is seen as oversized after a short copy.
        self._buffers = {self._egm_sock: bytearray(MAX_EGM_DATAGRAM + 1)}
        if self._side_sock is not None:
            self._buffers[self._side_sock] = bytearray(side_channel.MAX_COMMAND_SIZE + 1)
        self._qdot = np.zeros(N_ARM_JOINTS)
        self._sensor_seqno: int | None = None
        self._base_twist: np.ndarray | None = None
        self._gripper_on: bool | None = None
        self._side_seqno: int | None = None
        self._last_heard = 0.0

    @property
    def egm_address(self) -> tuple[str, int]:
        return self._egm_sock.getsockname()

    @property
    def side_address(self) -> tuple[str, int] | None:
        return None if self._side_sock is None else self._side_sock.getsockname()

    def run(self, duration: float | None = None, stop_event: threading.Event | None = None) -> EgmServerStats:
        """Serve one EGM session; ends after ``duration`` s, on ``stop_event`` or on CommTimeout."""
        if duration is not None and not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration = {duration!r} must be a positive number of seconds or None")
        period = self.robot.control_period
        socks = [self._egm_sock] + ([self._side_sock] if self._side_sock is not None else [])
        feedback = self.robot.start()
        if self.faults is not None:
            self.faults.reset()
        t0 = time.perf_counter()
        self._last_heard = t0
        cycle_start = t0
        seqno = 0
        try:
            while True:
                outage = self._send_feedback(seqno, feedback, cycle_start - t0) == "egm_outage"
                seqno = (seqno + 1) & 0xFFFFFFFF
                next_cycle = cycle_start + period
                self._receive_until(socks, next_cycle)
                if outage:
                    self.stats.outage_cycles += 1
                    self.stats.outage_stopped_cycles += not self._qdot.any()
                now = time.perf_counter()
                if stop_event is not None and stop_event.is_set():
                    self.stats.ended_by = "stop_event"
                    break
                if duration is not None and now - t0 >= duration:
                    self.stats.ended_by = "duration"
                    break
                if now - self._last_heard > self.comm_timeout:
                    self.stats.ended_by = "comm_timeout"
                    log.warning("no EgmSensor for %.3f s: CommTimeout ends the session", now - self._last_heard)
                    break
                if now - next_cycle > period:
                    # Lost time is skipped, not caught up with a burst of cycles.
                    self.stats.overruns += 1
                    next_cycle = now
                cycle_start = next_cycle
                command = Command(qdot=self._qdot.copy(), base_twist=self._base_twist, gripper_on=self._gripper_on)
                feedback = self.robot.exchange(command)
        finally:
            self.robot.stop()
            if self.faults is not None:
                self.stats.lost_by_fault = dict(self.faults.counts)
        return self.stats

    def close(self) -> None:
        self._egm_sock.close()
        if self._side_sock is not None:
            self._side_sock.close()

    # -- receive path (public so that tests and fuzzers can feed datagrams directly) ---------

    def handle_sensor_datagram(self, data: bytes, addr: tuple[str, int]) -> bool:
        """Take one datagram from the EGM socket; True if it became the current speed reference."""
        self.stats.sensor_received += 1
        qdot, reason = None, "foreign"
        if self._controller.matches(addr):
            qdot, reason = self._reference_or_reason(data)
        if reason:
            setattr(self.stats, f"sensor_{reason}", getattr(self.stats, f"sensor_{reason}") + 1)
            if reason != "stale":  # stale ones are ordinary reordering on a busy host
                self._rejects.note(f"EgmSensor {reason}", addr)
            return False
        qdot, clamped = clamp_speed(qdot, self.speed_limit)
        if clamped:
            self.stats.sensor_clamped += 1
            self._rejects.note("over-speed EgmSensor", addr, "clamped to speed_limit")
        self._qdot = qdot
        self._last_heard = time.perf_counter()
        self.stats.sensor_accepted += 1
        if self.on_sensor is not None:
            self.on_sensor(self._last_heard, qdot.copy())
        return True

    def handle_side_datagram(self, data: bytes, addr: tuple[str, int]) -> bool:
        """Take one side-channel datagram; True if it was a newer command from the controller."""
        record = side_channel.screen(
            data, addr, self._controller_side, side_channel.SideCommand, self.stats, self._rejects
        )
        if record is None:
            return False
        if self._side_seqno is not None and not seqno_newer(record.seqno, self._side_seqno):
            self.stats.side_stale += 1
            return False
        self._side_seqno = record.seqno
        self._base_twist = record.base_twist
        if record.gripper_on is not None:
            self._gripper_on = record.gripper_on
        self.stats.side_accepted += 1
        return True

    # -- internals ---------------------------------------------------------------------------

    def _reference_or_reason(self, data: bytes) -> tuple[np.ndarray | None, str]:
        """A newer speed reference (rad/s) in a datagram, or None and why it is refused."""
        if len(data) > MAX_EGM_DATAGRAM:
            return None, "oversize"
        try:
            msg = EgmSensor.decode(data, self.force_layout)
        except EgmDecodeError:
            return None, "malformed"
        qdot = speed_reference(msg)
        if qdot is None:
            return None, "invalid"
        seqno = msg.header.seqno if msg.header is not None else None
        if seqno is not None and self._sensor_seqno is not None:
            step = seqno_step(seqno, self._sensor_seqno)
            if step == 0 or step >= 1 << 31:
                return None, "stale"
            if step > SEQNO_WINDOW:
                return None, "seqno_jump"
        if seqno is not None:
            self._sensor_seqno = seqno
        return qdot, ""

    def _receive_until(self, socks, deadline: float) -> None:
        while (remaining := deadline - time.perf_counter()) > 0:
            readable, _, _ = select.select(socks, [], [], remaining)
            for sock in readable:
                egm = sock is self._egm_sock
                handler = self.handle_sensor_datagram if egm else self.handle_side_datagram
                until = time.perf_counter() + _DRAIN_BUDGET
                # An ICMP 'port unreachable' while the controller is not up yet also ends the drain.
                while (datagram := read_datagram(sock, self._buffers[sock])) is not None:
                    if not self._lose("to_robot", "egm" if egm else "side"):
                        handler(*datagram)
                    if time.perf_counter() > until:
                        break

    def _lose(self, direction: str, channel: str) -> str | None:
        """The link fault that loses this datagram (counted), or None."""
        if self.faults is None:
            return None
        kind = self.faults.lose(direction, channel, self._robot_time, getattr(self.robot, "contact_time", None))
        if kind is not None:
            if channel == "side":
                self.stats.side_lost += 1
            elif direction == "to_robot":
                self.stats.lost_to_robot += 1
            else:
                self.stats.lost_to_controller += 1
        return kind

    def _send_feedback(self, seqno: int, feedback: Feedback, elapsed: float) -> str | None:
        """Send the cycle's side records and EgmRobot; the link fault that lost the EgmRobot, if one did."""
        self._robot_time = feedback.time
        try:
            wire = feedback_message(seqno, feedback, elapsed, self.force_layout).encode(self.force_layout)
        except ValueError as error:  # EgmEncodeError: a non-finite feedback time, say
            wire = None
            self.stats.unencodable += 1
            self._rejects.note("unencodable EgmRobot", self.controller_egm, str(error))
        try:
            if self._side_sock is not None:
                # Sent first, so the records of a cycle are queued when its EgmRobot arrives.
                for record in side_channel.feedback_records(
                    seqno, self._wire_measurements(feedback.measurements), feedback.wrench, feedback.gripper_holding
                ):
                    if not self._lose("to_controller", "side"):
                        self._side_sock.sendto(record.encode(), self.controller_side)
            lost = self._lose("to_controller", "egm")
            if lost is None and wire is not None:
                t_send = time.perf_counter()
                self._egm_sock.sendto(wire, self.controller_egm)
                if self.on_cycle is not None:
                    self.on_cycle(t_send, seqno)
        except OSError as exc:
            lost = None
            self.stats.send_errors += 1
            log.debug("EGM feedback send failed: %s", exc)
        self.stats.cycles += 1
        return lost

    def _wire_measurements(self, measurements) -> list:
        """The measurements the side channel can carry: non-finite values travel, non-finite times cannot."""
        kept = []
        for m in measurements:
            if math.isfinite(m.t_capture) and math.isfinite(m.t_arrival):
                kept.append(m)
            else:
                self.stats.unencodable += 1
                self._rejects.note(
                    "unencodable measurement", self.controller_side, f"{m.sensor} with a non-finite time"
                )
        return kept


def serve(
    robot_factory: Callable[[], RobotInterface],
    *,
    duration: float | None = None,
    stop_event=None,
    **server_kwargs,
) -> EgmServerStats:
    """Build the robot, serve one EGM session and return its counters (a process target)."""
    robot = robot_factory()
    server = EgmRobotServer(robot, **server_kwargs)
    try:
        return server.run(duration=duration, stop_event=stop_event)
    finally:
        server.close()


def _load_factory(spec: str) -> Callable[[], RobotInterface]:
    module_name, sep, attr = spec.partition(":")
    if not sep or not module_name or not attr:
        raise ValueError(f"--robot {spec!r} must look like 'package.module:factory'")
    return getattr(importlib.import_module(module_name), attr)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m mobitasc.io.egm.server",
        description="Serve EGM (robot side) for a simulated robot on loopback UDP.",
    )
    parser.add_argument("--robot", required=True, help="'package.module:factory' returning a RobotInterface")
    parser.add_argument("--controller-host", default="127.0.0.1")
    parser.add_argument("--controller-port", type=int, default=6510, help="controller's EGM port")
    parser.add_argument(
        "--controller-side-port", type=int, default=6520, help="controller's side-channel port; -1 for none"
    )
    parser.add_argument("--bind-host", default="127.0.0.1")
    parser.add_argument("--port", type=int, default=0, help="our EGM source port (0: any)")
    parser.add_argument("--side-port", type=int, default=0, help="our side-channel port (0: any)")
    parser.add_argument("--comm-timeout", type=float, default=1.0, help="s without EgmSensor that ends the session")
    parser.add_argument("--duration", type=float, default=None, help="s to serve at most")
    parser.add_argument("--pre-6-07", action="store_true", help="RobotWare < 6.07 force numbering")
    args = parser.parse_args(argv)
    try:
        factory = _load_factory(args.robot)
    except (ValueError, ImportError, AttributeError) as exc:
        parser.error(f"cannot load the robot factory: {exc}")
    logging.basicConfig(level=logging.INFO)
    stats = serve(
        factory,
        duration=args.duration,
        controller_host=args.controller_host,
        controller_egm_port=args.controller_port,
        controller_side_port=None if args.controller_side_port < 0 else args.controller_side_port,
        bind_host=args.bind_host,
        egm_port=args.port,
        side_port=args.side_port,
        comm_timeout=args.comm_timeout,
        force_layout=ForceLayout.RW_PRE_6_07 if args.pre_6_07 else ForceLayout.RW_6_07,
    )
    print(json.dumps(dataclasses.asdict(stats)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
