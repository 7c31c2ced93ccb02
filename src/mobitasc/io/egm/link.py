"""The controller side of ABB EGM: a :class:`~mobitasc.interface.RobotInterface` over UDP.

The robot controller opens the exchange: every cycle it sends an ``EgmRobot`` to our port; we
answer each with an ``EgmSensor`` carrying joint speed references (``\\PosCorrGain:=0``, pure
velocity control) to the address the datagram came from.

Conventions at this boundary (and only here):

- degrees and deg/s on the wire, radians and rad/s inside;
- the 7-axis arm (IRB 14000): EGM carries six robot joints plus the elbow in
  ``externalJoints[0]``; the physical chain order, which is our arm-joint order
  (joint_1, joint_2, joint_7, joint_3, ..., joint_6), is
  ``[joints[0], joints[1], ext[0], joints[2], joints[3], joints[4], joints[5]]``.

Reliability:

- datagrams from any host but the configured robot (and port, if pinned) are ignored and counted;
- feedback is ordered by ``header.seqno`` (serial arithmetic, so it survives the uint32 wrap):
  duplicates and older datagrams are dropped and counted; when several arrive while the
  controller is busy, only the newest is handed over (the rest are counted as superseded);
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

import dataclasses
import logging
import math
import select
import socket
import sys
import threading
import time

import numpy as np

from mobitasc.errors import LinkError
from mobitasc.interface import Command, Feedback, Measurement, RobotInterface
from mobitasc.io.egm import side_channel
from mobitasc.io.egm.codec import (
    EgmDecodeError,
    EgmHeader,
    EgmJoints,
    EgmRobot,
    EgmSensor,
    EgmSpeedRef,
    ForceLayout,
    MessageType,
)

__all__ = [
    "N_ARM_JOINTS",
    "EgmLinkConfig",
    "EgmLinkStats",
    "EgmRobotInterface",
    "EgmSessionLost",
    "egm_to_joints",
    "joints_to_egm",
    "seqno_newer",
]

log = logging.getLogger(__name__)

N_ARM_JOINTS = 7
_MAX_DATAGRAM = 65535
_SWITCH_INTERVAL = 0.0005  # s, see the module docstring
_DRAIN_LIMIT = 256  # datagrams read per wake-up before the watchdog is looked at again
_SIDE_PENDING_LIMIT = 1024  # side records held for the controller (about 4 s of cycles)


def egm_to_joints(joints, external) -> np.ndarray:
    """EGM ``joints`` (6, deg) and ``externalJoints`` (>= 1, deg) -> arm joint positions (7, rad)."""
    j = np.asarray(joints, dtype=np.float64)
    e = np.asarray(external, dtype=np.float64)
    if j.shape != (6,) or e.ndim != 1 or e.size < 1:
        raise ValueError(f"need 6 robot joints and >= 1 external joint, got {j.shape} and {e.shape}")
    return np.deg2rad(np.array([j[0], j[1], e[0], j[2], j[3], j[4], j[5]]))


def joints_to_egm(q) -> tuple[list[float], list[float]]:
    """Arm joint values (7, rad or rad/s) -> EGM (``joints`` 6, ``externalJoints`` 1) in deg (or deg/s)."""
    d = np.rad2deg(np.asarray(q, dtype=np.float64))
    if d.shape != (N_ARM_JOINTS,):
        raise ValueError(f"need {N_ARM_JOINTS} arm joint values, got shape {d.shape}")
    return [d[0], d[1], d[3], d[4], d[5], d[6]], [d[2]]


def seqno_newer(a: int, b: int) -> bool:
    """Whether uint32 sequence number ``a`` comes after ``b`` (RFC 1982 serial arithmetic)."""
    return 0 < (a - b) % (1 << 32) < (1 << 31)


@dataclasses.dataclass(frozen=True)
class EgmLinkConfig:
    """Where the link listens and how strict it is. Ports 0 let the OS choose (tests)."""

    robot_host: str = "127.0.0.1"  # only datagrams from this host are accepted
    robot_port: int | None = None  # pin the robot's source port too; None accepts any
    bind_host: str = "127.0.0.1"
    egm_port: int = 6510  # the UDPUC remote port the robot sends EgmRobot to
    side_port: int | None = 6520  # the side channel (not 6511, abb_libegm's EGM port); None for a bare ABB controller
    control_period: float = 0.004  # s, EGM \SampleRate
    watchdog_margin: float = 0.001  # s past one period before the watchdog sends zero
    feedback_timeout: float = 0.1  # s without fresh feedback inside exchange ends the session
    start_timeout: float = 5.0  # s to wait for the first EgmRobot
    side_wait: float = 0.001  # s to wait for a cycle's side record after its EgmRobot
    feedback_watchdog: float | None = None  # s of feedback silence before the watchdog sends zero; None: off
    force_layout: ForceLayout = ForceLayout.RW_6_07

    def __post_init__(self):
        for name in ("control_period", "watchdog_margin", "feedback_timeout", "start_timeout"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"EgmLinkConfig.{name} = {value!r} must be a positive number of seconds")
        if self.feedback_watchdog is not None and not (
            math.isfinite(self.feedback_watchdog) and self.feedback_watchdog > 0
        ):
            raise ValueError(
                f"EgmLinkConfig.feedback_watchdog = {self.feedback_watchdog!r} must be a positive number of seconds or None"
            )
        if not (math.isfinite(self.side_wait) and self.side_wait >= 0):
            raise ValueError(f"EgmLinkConfig.side_wait = {self.side_wait!r} must be >= 0 s")
        for name in ("egm_port", "side_port", "robot_port"):
            value = getattr(self, name)
            if value is not None and not 0 <= value <= 65535:
                raise ValueError(f"EgmLinkConfig.{name} = {value} outside [0, 65535]")


@dataclasses.dataclass
class EgmLinkStats:
    """Counters of everything the link received, sent and dropped."""

    egm_received: int = 0  # datagrams read from the EGM socket
    egm_accepted: int = 0  # valid, in order, from the robot
    egm_foreign: int = 0  # from another address: ignored
    egm_malformed: int = 0  # did not decode as EgmRobot
    egm_invalid: int = 0  # decoded but unusable (no seqno, wrong joint count, non-finite, wrong mtype)
    egm_stale: int = 0  # duplicate or older sequence number
    egm_superseded: int = 0  # accepted, but a newer one arrived before the controller asked
    side_received: int = 0
    side_accepted: int = 0
    side_foreign: int = 0
    side_malformed: int = 0
    side_missing: int = 0  # feedback handed over before the side record of its cycle arrived
    side_dropped: int = 0  # oldest records discarded while the controller did not collect them
    sensor_sent: int = 0  # EgmSensor datagrams sent (commands and watchdog zeros)
    send_errors: int = 0
    watchdog_fires: int = 0  # missed deadlines (each stall counts once), feedback silences included
    watchdog_silence_fires: int = 0  # of those, the robot's feedback silent for feedback_watchdog
    watchdog_zeros_sent: int = 0


class EgmSessionLost(LinkError):
    """No fresh feedback from the robot within ``feedback_timeout``; zero velocity was sent."""


@dataclasses.dataclass
class _RobotSample:
    seqno: int
    time: float
    q: np.ndarray
    wrench: np.ndarray | None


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
        self._latest: _RobotSample | None = None
        self._latest_at = 0.0  # perf_counter() when _latest came
        self._delivered_seqno: int | None = None
        self._robot_addr: tuple[str, int] | None = None
        self._side_addr: tuple[str, int] | None = None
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
    def watchdog_deadline(self) -> float | None:
        """``time.perf_counter()`` by which the next command is due, or None when none is due."""
        with self._lock:
            return None if self._armed_since is None else self._armed_since + self._deadline_span

    @property
    def _deadline_span(self) -> float:
        return self.config.control_period + self.config.watchdog_margin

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
            if self._robot_addr is not None:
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

        Never raises on bad input: every rejection is counted in :attr:`stats`.
        """
        with self._lock:
            self.stats.egm_received += 1
            if not self._from_robot(addr):
                self.stats.egm_foreign += 1
                return False
            try:
                msg = EgmRobot.decode(data, self.config.force_layout)
            except EgmDecodeError:
                self.stats.egm_malformed += 1
                return False
            sample = _sample_from(msg)
            if sample is None:
                self.stats.egm_invalid += 1
                return False
            if self._latest is not None and not seqno_newer(sample.seqno, self._latest.seqno):
                self.stats.egm_stale += 1
                return False
            if self._latest is not None and self._latest.seqno != self._delivered_seqno:
                self.stats.egm_superseded += 1
            self._latest = sample
            self._latest_at = time.perf_counter()
            self._robot_addr = (addr[0], addr[1])
            self.stats.egm_accepted += 1
            self._fresh.notify_all()
            return True

    def handle_side_datagram(self, data: bytes, addr: tuple[str, int]) -> bool:
        """Take one side-channel datagram; True if it was a valid feedback record from the robot."""
        with self._lock:
            record = side_channel.screen(data, addr, self.config.robot_host, side_channel.SideFeedback, self.stats)
            if record is None:
                return False
            self._side_pending.append(record)
            if len(self._side_pending) > _SIDE_PENDING_LIMIT:
                # The controller has not collected them for seconds: keep the newest.
                del self._side_pending[0]
                self.stats.side_dropped += 1
            self._side_addr = (addr[0], addr[1])
            self.stats.side_accepted += 1
            self._fresh.notify_all()
            return True

    # -- internals ---------------------------------------------------------------------------

    def _from_robot(self, addr) -> bool:
        return addr[0] == self.config.robot_host and (
            self.config.robot_port is None or addr[1] == self.config.robot_port
        )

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
        if self._robot_addr is None:
            return
        self._sensor_seqno = (self._sensor_seqno + 1) & 0xFFFFFFFF
        joints, external = joints_to_egm(qdot)
        msg = EgmSensor(
            header=EgmHeader(seqno=self._sensor_seqno, tm=0, mtype=MessageType.MSGTYPE_CORRECTION),
            speedRef=EgmSpeedRef(joints=EgmJoints(joints), externalJoints=EgmJoints(external)),
        )
        try:
            self._egm_sock.sendto(msg.encode(self.config.force_layout), self._robot_addr)
            self.stats.sensor_sent += 1
            if self._side_sock is not None and self._side_addr is not None:
                record = side_channel.SideCommand.from_command(self._sensor_seqno, command)
                self._side_sock.sendto(record.encode(), self._side_addr)
        except OSError as exc:
            # A full buffer or an ICMP 'port unreachable' from a stopped robot: counted, not fatal.
            self.stats.send_errors += 1
            log.warning("EGM send failed: %s", exc)

    def _io_loop(self) -> None:
        # The side socket first: its records of a cycle are sent before the cycle's EgmRobot.
        socks = [self._wake_r] + ([self._side_sock] if self._side_sock is not None else []) + [self._egm_sock]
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
                for _ in range(_DRAIN_LIMIT):
                    try:
                        data, addr = sock.recvfrom(_MAX_DATAGRAM, socket.MSG_DONTWAIT)
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        # ICMP errors surface here on Linux (e.g. the robot side went away).
                        break
                    handler(data, addr)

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


def _sample_from(msg: EgmRobot) -> _RobotSample | None:
    """The usable content of an EgmRobot, or None when it lacks what the controller needs."""
    header, fb = msg.header, msg.feedBack
    if header is None or header.seqno is None:
        return None
    if header.mtype is not None and header.mtype is not MessageType.MSGTYPE_DATA:
        return None
    if fb is None or fb.joints is None or fb.externalJoints is None:
        return None
    if len(fb.joints.joints) != 6 or len(fb.externalJoints.joints) < 1:
        return None
    if fb.time is not None:
        t = fb.time.seconds()
    elif header.tm is not None:
        t = header.tm * 1e-3  # protocol V1.0 has no feedback time
    else:
        return None
    if not all(math.isfinite(x) for x in fb.joints.joints + fb.externalJoints.joints[:1]):
        return None
    q = egm_to_joints(fb.joints.joints, fb.externalJoints.joints)
    wrench = None
    force = msg.measuredForce.force if msg.measuredForce is not None else []
    if len(force) == 6 and all(math.isfinite(f) for f in force):
        wrench = np.array(force, dtype=np.float64)
    return _RobotSample(seqno=header.seqno, time=t, q=q, wrench=wrench)
