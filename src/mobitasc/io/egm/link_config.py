"""How the controller's end of the EGM link is set up, and what it counts."""

from __future__ import annotations

import dataclasses
import math

from mobitasc.io.egm.codec import ForceLayout
from mobitasc.io.egm.mapping import IRB14000_SPEED_LIMIT, N_ARM_JOINTS

__all__ = ["EgmLinkConfig", "EgmLinkStats"]


@dataclasses.dataclass(frozen=True)
class EgmLinkConfig:
    """Where the link listens and how strict it is. Ports 0 let the OS choose (tests).

    ``robot_port`` and ``robot_side_port`` pin the robot's source ports; left None, each is paired
    with the first valid datagram on its socket and kept for the session.
    """

    robot_host: str = "127.0.0.1"  # only datagrams from this host are accepted
    robot_port: int | None = None  # the robot's EGM source port; None: paired with the first valid EgmRobot
    robot_side_port: int | None = None  # the robot's side-channel source port; None: paired likewise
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
    speed_limit: tuple[float, ...] | None = tuple(IRB14000_SPEED_LIMIT)  # rad/s per arm joint; None: no clamp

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
        for name in ("egm_port", "side_port", "robot_port", "robot_side_port"):
            value = getattr(self, name)
            if value is not None and not 0 <= value <= 65535:
                raise ValueError(f"EgmLinkConfig.{name} = {value} outside [0, 65535]")
        if self.speed_limit is not None and not (
            len(self.speed_limit) == N_ARM_JOINTS and all(math.isfinite(v) and v > 0 for v in self.speed_limit)
        ):
            raise ValueError(
                f"EgmLinkConfig.speed_limit = {self.speed_limit!r} must be {N_ARM_JOINTS} positive rad/s or None"
            )


@dataclasses.dataclass
class EgmLinkStats:
    """Counters of everything the link received, sent and dropped."""

    egm_received: int = 0  # datagrams read from the EGM socket
    egm_accepted: int = 0  # valid, in order, from the robot
    egm_foreign: int = 0  # from another address or port than the robot's: ignored
    egm_oversize: int = 0  # longer than MAX_EGM_DATAGRAM: not decoded
    egm_malformed: int = 0  # did not decode as EgmRobot
    egm_invalid: int = 0  # decoded but unusable (no seqno, wrong joint count, non-finite, wrong mtype)
    egm_stale: int = 0  # duplicate or older sequence number
    egm_seqno_jump: int = 0  # a sequence number more than SEQNO_WINDOW ahead
    egm_superseded: int = 0  # accepted, but a newer one arrived before the controller asked
    side_received: int = 0
    side_accepted: int = 0
    side_foreign: int = 0
    side_oversize: int = 0
    side_malformed: int = 0
    side_missing: int = 0  # feedback handed over before the side record of its cycle arrived
    side_dropped: int = 0  # oldest records discarded while the controller did not collect them
    sensor_sent: int = 0  # EgmSensor datagrams sent (commands and watchdog zeros)
    speed_clamped: int = 0  # commands with a joint speed above speed_limit, sent clamped
    send_errors: int = 0
    watchdog_fires: int = 0  # missed deadlines (each stall counts once), feedback silences included
    watchdog_silence_fires: int = 0  # of those, the robot's feedback silent for feedback_watchdog
    watchdog_zeros_sent: int = 0
