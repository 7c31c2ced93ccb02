"""The controller side of ABB EGM: a :class:`~mobitasc.interface.RobotInterface` over UDP.

The robot controller opens the exchange: every cycle it sends an ``EgmRobot`` to our port; we
answer each with an ``EgmSensor`` carrying joint speed references (``\\PosCorrGain:=0``, pure
velocity control) to the address the datagram came from.

Degrees and 7-axis joint order on the wire, radians inside: :mod:`mobitasc.io.egm.mapping`.

Reliability (the checks themselves: :mod:`mobitasc.io.egm.screening`):

- only datagrams from the robot's address and port (configured, pinned with :meth:`pin_robot`,
  or paired with the first valid datagram) are used; the rest are counted and logged, at most
  once a second; replies go to that address only;
- a datagram longer than its kind allows is not decoded, and decoding runs outside the lock, so
  a flood of large datagrams delays neither the control loop nor the watchdog;
- feedback is ordered by ``header.seqno`` within a forward window (serial arithmetic, so it
  survives the uint32 wrap): duplicates, older datagrams and jumps past the window are dropped and
  counted; when several arrive while the controller is busy, only the newest is handed over (the
  rest are counted as superseded);
- speed references above ``speed_limit`` are clamped before they are sent, and counted;
- a watchdog sends zero speed references when the control loop has not supplied a new command
  within ``control_period + watchdog_margin`` of the feedback it was given, and keeps sending
  them every period until commands come back. The robot would otherwise keep executing the
  last ``speedRef`` until its own ``\\CommTimeout`` (about 1 s). With ``feedback_watchdog`` set it
  also does so when the robot's feedback has been silent that long while the controller waits
  for it (feedback lost on the way: the robot must not run blind on the last reference).

One I/O thread receives both sockets and runs the watchdog, so the watchdog works while the
control loop is late. While the link is open, the interpreter's thread switch interval is
lowered to 0.5 ms so that thread gets the GIL within a fraction of a cycle even when the
control loop is busy in Python (a C extension that holds the GIL for longer still delays it).

The side channel (:mod:`mobitasc.io.egm.side_channel`) brings the measurements, the F/T wrench and
the gripper state, and takes the base twist and the gripper command, so that ``exchange`` returns
the same :class:`~mobitasc.interface.Feedback` as the in-process simulation. Without a side
channel (a bare ABB controller) measurements are empty and the wrench comes from
``EgmRobot.measuredForce`` when it carries six values.
"""

from __future__ import annotations

import logging
import select
import socket
import sys
import threading
import time

import numpy as np

from mobitasc.errors import LinkError
from mobitasc.interface import Command, Feedback, Measurement, RobotInterface
from mobitasc.io.egm import side_channel
from mobitasc.io.egm.codec import EgmDecodeError, EgmRobot
from mobitasc.io.egm.link_config import EgmLinkConfig, EgmLinkStats
from mobitasc.io.egm.mapping import N_ARM_JOINTS
from mobitasc.io.egm.messages import RobotSample, correction_message, robot_sample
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

__all__ = ["EgmRobotInterface", "EgmSessionLost"]

log = logging.getLogger(__name__)

_SWITCH_INTERVAL = 0.0005  # s, see the module docstring
_DRAIN_BUDGET = 0.0005  # s spent reading one socket per wake-up before the watchdog is looked at again
_SIDE_PENDING_LIMIT = 1024  # side records held for the controller (about 4 s of cycles)


class EgmSessionLost(LinkError):
    """No fresh feedback from the robot within ``feedback_timeout``; zero velocity was sent."""


class EgmRobotInterface(RobotInterface):
    """The controller's view of an ABB arm driven through EGM (plus the optional side channel).

    The sockets are bound on construction (so the robot side can be pointed at
    :attr:`egm_address` / :attr:`side_address` before :meth:`start`). One instance serves one
    session: ``start``, ``exchange`` ..., ``stop``.
    """

    def __init__(self, config: EgmLinkConfig | None = None):
        self.config = config or EgmLinkConfig()
        self.control_period = self.config.control_period
        self.stats = EgmLinkStats()
        self._lock = threading.Lock()
        self._fresh = threading.Condition(self._lock)  # notified on accepted EGM or side data
        self._egm_sock = _bound_socket(self.config.bind_host, self.config.egm_port)
        self._side_sock = None
        if self.config.side_port is not None:
            self._side_sock = _bound_socket(self.config.bind_host, self.config.side_port)
        # Robot state as last received (guarded by _lock).
        self._latest: RobotSample | None = None
        self._latest_at = 0.0  # perf_counter() when _latest came
        self._delivered_seqno: int | None = None
        self._robot = Peer(self.config.robot_host, self.config.robot_port)
        self._robot_side = Peer(self.config.robot_host, self.config.robot_side_port)
        self._rejects = RejectLog(log, "EGM link")
        self._speed_limit = None if self.config.speed_limit is None else np.array(self.config.speed_limit)
        self._side_pending: list[side_channel.SideFeedback] = []
        self._side_wrench: np.ndarray | None = None
        self._side_holding = False
        # Outgoing sequence number and watchdog (guarded by _lock).
        self._sensor_seqno = 0
        self._armed_since: float | None = None  # when the controller got feedback it has not answered
        self._zero_due: float | None = None  # next watchdog zero while stalled
        self._stalled = False
        # Wakes the I/O thread's select() when the watchdog is armed or the link stops.
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._io_thread: threading.Thread | None = None
        self._stop_io = threading.Event()
        self._saved_switch_interval: float | None = None
        self._closed = False

    # -- addresses and watchdog state --------------------------------------------------------

    @property
    def egm_address(self) -> tuple[str, int]:
        return self._egm_sock.getsockname()

    @property
    def side_address(self) -> tuple[str, int] | None:
        return None if self._side_sock is None else self._side_sock.getsockname()

    @property
    def robot_address(self) -> tuple[str, int] | None:
        """The robot's EGM address once its port is pinned or paired, else None."""
        return self._robot.address

    @property
    def robot_side_address(self) -> tuple[str, int] | None:
        """The robot's side-channel address once its port is pinned or paired, else None."""
        return self._robot_side.address

    @property
    def watchdog_deadline(self) -> float | None:
        """``time.perf_counter()`` by which the next command is due, or None when none is due."""
        with self._lock:
            return None if self._armed_since is None else self._armed_since + self._deadline_span

    @property
    def _deadline_span(self) -> float:
        return self.config.control_period + self.config.watchdog_margin

    def pin_robot(self, egm_port: int, side_port: int | None) -> None:
        """Accept datagrams only from these robot ports (on ``robot_host``); before :meth:`start`."""
        if self._io_thread is not None:
            raise RuntimeError("pin_robot() must come before start()")
        self._robot.port = egm_port
        self._robot_side.port = side_port

    # -- RobotInterface ----------------------------------------------------------------------

    def start(self) -> Feedback:
        if self._io_thread is not None or self._closed:
            raise RuntimeError("EgmRobotInterface serves one session: start() was already called")
        self._saved_switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(min(self._saved_switch_interval, _SWITCH_INTERVAL))
        self._io_thread = threading.Thread(target=self._io_loop, name="egm-link-io", daemon=True)
        self._io_thread.start()
        with self._lock:
            started = self._fresh.wait_for(lambda: self._latest is not None, timeout=self.config.start_timeout)
        if not started:
            self.stop()
            raise TimeoutError(
                f"no EgmRobot from {self.config.robot_host} on {self.egm_address} within "
                f"{self.config.start_timeout} s (start_timeout)"
            )
        with self._lock:
            return self._deliver_locked()

    def exchange(self, command: Command) -> Feedback:
        qdot = np.asarray(command.qdot, dtype=np.float64)
        if qdot.shape != (N_ARM_JOINTS,):
            raise ValueError(f"Command.qdot must have shape ({N_ARM_JOINTS},), got {qdot.shape}")
        if not np.all(np.isfinite(qdot)):
            raise ValueError(f"Command.qdot must be finite rad/s, got {qdot}")
        if command.base_twist is not None:
            twist = np.asarray(command.base_twist, dtype=np.float64)
            if twist.shape != (3,) or not np.all(np.isfinite(twist)):
                raise ValueError(f"Command.base_twist must be 3 finite values (vx, vy, wz), got {command.base_twist!r}")
        with self._lock:
            if self._latest is None or self._closed:
                raise RuntimeError("exchange() needs a started, open link")
            qdot, clamped = clamp_speed(qdot, self._speed_limit)
            if clamped:
                self.stats.speed_clamped += 1
                self._rejects.note("over-speed command", ("controller", "-"), "clamped to speed_limit")
            self._armed_since = None
            if self._stalled:
                self._stalled = False
                self._zero_due = None
                log.info("EGM commands resumed after a watchdog stop")
            self._send_locked(qdot, command)
            last = self._delivered_seqno
            if not self._fresh.wait_for(lambda: self._latest.seqno != last, timeout=self.config.feedback_timeout):
                self._send_locked(np.zeros(N_ARM_JOINTS), Command(qdot=np.zeros(N_ARM_JOINTS), base_twist=np.zeros(3)))
                raise EgmSessionLost(
                    f"no fresh EgmRobot from {self.config.robot_host} within {self.config.feedback_timeout} s "
                    f"(feedback_timeout); zero velocity sent"
                )
            return self._deliver_locked()

    def stop(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._armed_since = None
            if self._robot.address is not None:
                self._send_locked(np.zeros(N_ARM_JOINTS), Command(qdot=np.zeros(N_ARM_JOINTS), base_twist=np.zeros(3)))
            self._closed = True
        self._stop_io.set()
        self._wake_io()
        if self._io_thread is not None:
            self._io_thread.join(timeout=1.0)
        self._wake_r.close()
        self._wake_w.close()
        self._egm_sock.close()
        if self._side_sock is not None:
            self._side_sock.close()
        if self._saved_switch_interval is not None:
            sys.setswitchinterval(self._saved_switch_interval)
            self._saved_switch_interval = None

    # -- receive path (public so that tests and fuzzers can feed datagrams directly) ---------

    def handle_egm_datagram(self, data: bytes, addr: tuple[str, int]) -> bool:
        """Take one datagram from the EGM socket; True if it was accepted as fresh feedback.

        Never raises on bad input: every rejection is counted in :attr:`stats`. The datagram is
        decoded before the lock is taken, so that a slow decode holds up no one.
        """
        sample, reason = None, "foreign"
        if self._robot.matches(addr):
            sample, reason = self._sample_or_reason(data)
        with self._lock:
            self.stats.egm_received += 1
            if sample is not None and not self._robot.matches(addr):
                reason = "foreign"  # another port was paired while this one decoded
            elif sample is not None and self._latest is not None:
                step = seqno_step(sample.seqno, self._latest.seqno)
                if step == 0 or step >= 1 << 31:
                    reason = "stale"
                elif step > SEQNO_WINDOW:
                    reason = "seqno_jump"
            if reason:
                setattr(self.stats, f"egm_{reason}", getattr(self.stats, f"egm_{reason}") + 1)
            else:
                if self._latest is not None and self._latest.seqno != self._delivered_seqno:
                    self.stats.egm_superseded += 1
                self._robot.pair(addr)
                self._latest = sample
                self._latest_at = time.perf_counter()
                self.stats.egm_accepted += 1
                self._fresh.notify_all()
                return True
        if reason != "stale":  # stale ones are ordinary reordering on a busy host
            self._rejects.note(f"EgmRobot {reason}", addr)  # outside the lock: it may write a log line
        return False

    def handle_side_datagram(self, data: bytes, addr: tuple[str, int]) -> bool:
        """Take one side-channel datagram; True if it was a valid feedback record from the robot.

        Screened and decoded outside the lock: only the I/O thread receives, and it alone
        touches the side channel's receive counters and pairs its peer.
        """
        record = side_channel.screen(data, addr, self._robot_side, side_channel.SideFeedback, self.stats, self._rejects)
        if record is None:
            return False
        with self._lock:
            self._side_pending.append(record)
            if len(self._side_pending) > _SIDE_PENDING_LIMIT:
                # The controller has not collected them for seconds: keep the newest.
                del self._side_pending[0]
                self.stats.side_dropped += 1
            self.stats.side_accepted += 1
            self._fresh.notify_all()
            return True

    # -- internals ---------------------------------------------------------------------------

    def _sample_or_reason(self, data: bytes) -> tuple[RobotSample | None, str]:
        """The feedback in a datagram, or None and why it is refused ("oversize", "malformed", "invalid")."""
        if len(data) > MAX_EGM_DATAGRAM:
            return None, "oversize"
        try:
            msg = EgmRobot.decode(data, self.config.force_layout)
        except EgmDecodeError:
            return None, "malformed"
        sample = robot_sample(msg)
        return (None, "invalid") if sample is None else (sample, "")

    def _deliver_locked(self) -> Feedback:
        """Hand the newest feedback to the controller and arm the watchdog (lock held)."""
        sample = self._latest
        measurements: list[Measurement] = []
        if self._side_sock is not None:
            self._fresh.wait_for(lambda: self._side_complete(sample.seqno), timeout=self.config.side_wait)
            if not self._side_complete(sample.seqno):
                self.stats.side_missing += 1
            keep = []
            for record in self._side_pending:
                if record.seqno == sample.seqno or seqno_newer(sample.seqno, record.seqno):
                    measurements.extend(record.measurements)
                    if record.wrench is not None:
                        self._side_wrench = record.wrench
                    self._side_holding = record.gripper_holding
                else:
                    keep.append(record)
            self._side_pending = keep
            wrench = self._side_wrench
        else:
            wrench = sample.wrench
        self._delivered_seqno = sample.seqno
        self._armed_since = time.perf_counter()
        self._wake_io()  # the I/O thread may be sleeping without a deadline
        return Feedback(
            time=sample.time,
            q=sample.q.copy(),
            measurements=measurements,
            wrench=None if wrench is None else wrench.copy(),
            gripper_holding=self._side_holding,
        )

    def _side_complete(self, seqno: int) -> bool:
        return any(r.last and (r.seqno == seqno or seqno_newer(r.seqno, seqno)) for r in self._side_pending)

    def _wake_io(self) -> None:
        try:
            self._wake_w.send(b"\0")
        except (BlockingIOError, OSError):
            pass  # a wake-up is already pending, or the link is closing

    def _send_locked(self, qdot: np.ndarray, command: Command) -> None:
        """Send an EgmSensor with speed references (and the side command) to the robot (lock held)."""
        robot = self._robot.address
        if robot is None:
            return
        self._sensor_seqno = (self._sensor_seqno + 1) & 0xFFFFFFFF
        msg = correction_message(self._sensor_seqno, qdot)
        try:
            self._egm_sock.sendto(msg.encode(self.config.force_layout), robot)
            self.stats.sensor_sent += 1
            side = self._robot_side.address
            if self._side_sock is not None and side is not None:
                record = side_channel.SideCommand.from_command(self._sensor_seqno, command)
                self._side_sock.sendto(record.encode(), side)
        except OSError as exc:
            # A full buffer or an ICMP 'port unreachable' from a stopped robot: counted, not fatal.
            self.stats.send_errors += 1
            log.warning("EGM send failed: %s", exc)

    def _io_loop(self) -> None:
        # The side socket first: its records of a cycle are sent before the cycle's EgmRobot.
        socks = [self._wake_r] + ([self._side_sock] if self._side_sock is not None else []) + [self._egm_sock]
        # One byte over each kind's bound: a longer datagram is seen as oversized after a short copy.
        buffers = {self._egm_sock: bytearray(MAX_EGM_DATAGRAM + 1)}
        if self._side_sock is not None:
            buffers[self._side_sock] = bytearray(side_channel.MAX_FEEDBACK_SIZE + 1)
        while not self._stop_io.is_set():
            timeout = self._watchdog_step()
            try:
                readable, _, _ = select.select(socks, [], [], timeout)
            except (OSError, ValueError):
                return  # sockets closed by stop()
            for sock in readable:
                if sock is self._wake_r:
                    try:
                        self._wake_r.recv(4096)
                    except (BlockingIOError, OSError):
                        pass
                    continue
                handler = self.handle_egm_datagram if sock is self._egm_sock else self.handle_side_datagram
                until = time.perf_counter() + _DRAIN_BUDGET
                while (datagram := read_datagram(sock, buffers[sock])) is not None:
                    handler(*datagram)
                    if time.perf_counter() > until:
                        break

    def _watchdog_step(self) -> float:
        """Send zero velocity if a deadline passed; return how long the I/O loop may sleep."""
        now = time.perf_counter()
        with self._lock:
            silence = self._armed_since is None
            if silence:
                # The command is out and the controller waits for the robot's next feedback.
                if self.config.feedback_watchdog is None or self._latest is None or self._closed:
                    return 0.05  # nothing due (arming wakes the select); a bound for safety
                deadline = self._latest_at + self.config.feedback_watchdog
            else:
                deadline = self._armed_since + self._deadline_span
            if not self._stalled and now >= deadline:
                self._stalled = True
                self.stats.watchdog_fires += 1
                self.stats.watchdog_silence_fires += silence
                self._zero_due = now
                log.warning(
                    "%s by %.2f ms: sending zero velocity",
                    "robot feedback overdue" if silence else "control loop missed its deadline",
                    1e3 * (now - deadline),
                )
            if self._stalled:
                if now >= self._zero_due:
                    zero = np.zeros(N_ARM_JOINTS)
                    self._send_locked(zero, Command(qdot=zero, base_twist=np.zeros(3)))
                    self.stats.watchdog_zeros_sent += 1
                    self._zero_due = now + self.config.control_period
                return max(0.0, self._zero_due - now)
            return max(0.0, deadline - now)


def _bound_socket(host: str, port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((host, port))
    return sock
