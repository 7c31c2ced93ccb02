"""A robot in a spawned process behind EGM, and the controller's end of the link in this one.

:class:`EgmRobotProcess` is a :class:`~mobitasc.interface.RobotInterface` for the controller: it
binds an :class:`~mobitasc.io.egm.link.EgmRobotInterface` on ephemeral loopback ports, spawns a
process that builds the robot from a picklable factory and serves it with
:class:`~mobitasc.io.egm.server.EgmRobotServer`, and then exchanges every cycle over UDP. A pipe
carries only the set-up and the end: the robot side's addresses (each end then accepts datagrams
from the other's ports only), the go, and what the robot side returns when the session ends (its server counters and, if the robot has a ``result()`` method,
that method's picklable return value, e.g. a simulator's truth for the metrics).

The session is held to time limits at every step, so that neither side waits forever on the other:
``ready_timeout`` for the process to start and build the robot, ``start_timeout`` for the first
``EgmRobot`` after the go, ``feedback_timeout`` for each cycle (then
:class:`~mobitasc.io.egm.link.EgmSessionLost`), and ``result_timeout`` for the robot side's result
after :meth:`EgmRobotProcess.finish`. The robot side ends on the stop :meth:`finish` signals, or
by itself on ``comm_timeout`` when the controller goes silent (a controller that died), and it
exits when its result cannot be delivered.

``faults`` (a :class:`~mobitasc.io.egm.faults.LinkFaultInjector`) travels to the robot side, whose
server loses the datagrams it loses; ``feedback_watchdog`` arms the link's watchdog on silent
feedback as well (:class:`~mobitasc.io.egm.link.EgmLinkConfig`).
"""

from __future__ import annotations

import dataclasses
import logging
import math
import multiprocessing
import os
import time
import traceback
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from mobitasc.errors import LinkError
from mobitasc.interface import Command, Feedback, RobotInterface
from mobitasc.io.egm.link import EgmRobotInterface
from mobitasc.io.egm.link_config import EgmLinkConfig, EgmLinkStats
from mobitasc.io.egm.server import EgmRobotServer
from mobitasc.processes import die_with_parent

if TYPE_CHECKING:
    from mobitasc.io.egm.faults import LinkFaultInjector

__all__ = ["EgmRobotProcess", "RobotProcessError", "RobotProcessResult"]

log = logging.getLogger(__name__)

_POLL = 0.2  # s between checks that the robot process is still alive while waiting on the pipe


class RobotProcessError(LinkError):
    """The robot process failed, died or did not answer in time."""


@dataclasses.dataclass
class RobotProcessResult:
    """How the robot side ended and what it returned."""

    result: Any = None  # the robot's result() (None when it has none, or it never came)
    server_stats: dict | None = None  # EgmServerStats as a dict (None when it never came)
    error: str | None = None  # the robot side's traceback, or why nothing came back
    exitcode: int | None = None  # the process's exit code (None if it had to be left running)
    link_stats: EgmLinkStats | None = None  # the controller side's counters

    @property
    def error_line(self) -> str | None:
        """The error in one line (a traceback's last), or None."""
        return None if self.error is None else _last_line(self.error)


class EgmRobotProcess(RobotInterface):
    """The robot ``robot_factory()`` builds, in a spawned process, driven over EGM on loopback.

    Construction spawns the process (it may take seconds to build its robot meanwhile);
    :meth:`start` waits until it is ready, tells it to go and returns the first feedback;
    :meth:`finish` ends the session and collects the robot side's result. One instance serves one
    session. ``robot_factory`` must be picklable (a module-level function or a
    ``functools.partial`` of one).
    """

    def __init__(
        self,
        robot_factory: Callable[[], RobotInterface],
        *,
        control_period: float = 0.004,
        feedback_timeout: float = 0.5,
        start_timeout: float = 10.0,
        ready_timeout: float = 60.0,
        result_timeout: float = 30.0,
        comm_timeout: float = 1.0,
        feedback_watchdog: float | None = None,
        faults: LinkFaultInjector | None = None,
    ):
        for name, value in (
            ("ready_timeout", ready_timeout),
            ("result_timeout", result_timeout),
            ("comm_timeout", comm_timeout),
        ):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"EgmRobotProcess.{name} = {value!r} must be a positive number of seconds")
        self.link = EgmRobotInterface(
            EgmLinkConfig(
                egm_port=0,
                side_port=0,
                control_period=control_period,
                feedback_timeout=feedback_timeout,
                start_timeout=start_timeout,
                feedback_watchdog=feedback_watchdog,
            )
        )
        self.control_period = control_period
        self.ready_timeout = ready_timeout
        self.result_timeout = result_timeout
        self.robot_egm_address: tuple[str, int] | None = None
        self.robot_side_address: tuple[str, int] | None = None
        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._stop = ctx.Event()
        self._report: tuple | None = None  # an early ("error", ...) from the robot side
        self._finished: RobotProcessResult | None = None
        self.process = ctx.Process(
            target=_robot_side,
            args=(
                os.getpid(),
                robot_factory,
                child,
                self.link.egm_address,
                self.link.side_address,
                self._stop,
                comm_timeout,
                ready_timeout,
                faults,
            ),
            name="mobitasc-egm-robot",
            daemon=True,  # never outlives the controller: stopped at its exit, killed with it (die_with_parent)
        )
        try:
            self.process.start()
        except BaseException:  # e.g. a factory that does not pickle: no session, no sockets left open
            self.link.stop()
            self._conn.close()
            raise
        finally:
            child.close()

    # -- RobotInterface ----------------------------------------------------------------------

    def start(self) -> Feedback:
        message = self._receive(self.ready_timeout, "ready")
        if message[0] != "ready":
            self._report = message
            raise RobotProcessError(f"the robot process failed before the start: {_last_line(message[1])}")
        self.robot_egm_address, self.robot_side_address = message[1], message[2]
        # Both ends now know each other's ports: the link takes datagrams from these alone (the
        # server already takes them only from the link's), so no other local process can steer.
        side = self.robot_side_address
        self.link.pin_robot(self.robot_egm_address[1], None if side is None else side[1])
        log.info("robot process ready: EGM from %s, side channel from %s", *message[1:3])
        self._conn.send(("go",))
        return self.link.start()

    def exchange(self, command: Command) -> Feedback:
        return self.link.exchange(command)

    def stop(self) -> None:
        self._stop.set()
        self.link.stop()

    # -- the end -----------------------------------------------------------------------------

    def finish(self) -> RobotProcessResult:
        """End the session (if it runs), collect the robot side's result and the process; idempotent."""
        if self._finished is not None:
            return self._finished
        # Stop first: the server ends at its next cycle without applying the link's closing zeros.
        self.stop()
        outcome = RobotProcessResult(link_stats=self.link.stats)
        try:
            message = self._report or self._receive(self.result_timeout, "its result")
        except RobotProcessError as error:
            outcome.error = str(error)
        else:
            if message[0] == "result":
                outcome.result, outcome.server_stats = message[1], message[2]
            elif message[0] == "error":
                outcome.error, outcome.result = message[1], message[2]
            else:
                outcome.error = f"unexpected message {message[0]!r} from the robot process"
        self.process.join(timeout=5.0)
        if self.process.is_alive():
            log.warning("the robot process did not exit: killing it")
            self.process.kill()
            self.process.join(timeout=5.0)
        outcome.exitcode = self.process.exitcode
        self._conn.close()
        self._finished = outcome
        return outcome

    def _receive(self, timeout: float, what: str) -> tuple:
        """The next message from the robot process; RobotProcessError if it dies or is silent."""
        deadline = time.monotonic() + timeout
        while True:
            try:
                if self._conn.poll(min(_POLL, max(0.0, deadline - time.monotonic()))):
                    return self._conn.recv()
            except (EOFError, OSError):
                pass  # the process closed its end: it is gone, see below
            if not self.process.is_alive():
                self.process.join(timeout=1.0)
                raise RobotProcessError(f"the robot process exited with code {self.process.exitcode} before {what}")
            if time.monotonic() >= deadline:
                raise RobotProcessError(f"no {what} from the robot process within {timeout} s")


def _robot_side(
    parent, factory, conn, controller_egm, controller_side, stop, comm_timeout: float, go_timeout: float, faults
) -> None:
    """The spawned process: build the robot, serve one EGM session, send back how it went."""
    die_with_parent(parent)
    robot = None
    try:
        robot = factory()
        server = EgmRobotServer(
            robot,
            controller_host=controller_egm[0],
            controller_egm_port=controller_egm[1],
            controller_side_port=controller_side[1],
            comm_timeout=comm_timeout,
            faults=faults,
        )
        try:
            conn.send(("ready", server.egm_address, server.side_address))
            if not conn.poll(go_timeout):
                raise TimeoutError(f"no go from the controller within {go_timeout} s")
            conn.recv()
            stats = server.run(stop_event=stop)
        finally:
            server.close()
        conn.send(("result", _result_of(robot), dataclasses.asdict(stats)))
    except BaseException:
        try:
            conn.send(("error", traceback.format_exc(), _result_of(robot)))
        except (OSError, EOFError):
            pass  # the controller is gone: nobody to tell
    finally:
        conn.close()


def _result_of(robot):
    """The robot's result() if it has one; None if it has none or it fails (the failure is logged)."""
    result = getattr(robot, "result", None)
    if not callable(result):
        return None
    try:
        return result()
    except Exception:
        log.exception("the robot's result() failed")
        return None


def _last_line(text: str) -> str:
    lines = [line for line in str(text).strip().splitlines() if line.strip()]
    return lines[-1] if lines else str(text)
