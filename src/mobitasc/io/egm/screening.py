"""What every endpoint of the EGM link checks before it uses a datagram.

Both ends (the controller's :mod:`~mobitasc.io.egm.link`, the robot's
:mod:`~mobitasc.io.egm.server`) and their side channels screen alike:

- **the source**: a :class:`Peer` is the one address and port an endpoint takes datagrams from.
  Its port is configured, or paired with the first valid datagram when it is not; once known it
  never changes, so another process on the same host cannot take the session over;
- **the size**: each kind of datagram has a bound (:data:`MAX_EGM_DATAGRAM`, the side channel's
  from its format), read with a buffer one byte larger, so an oversized datagram costs a short
  copy and no decoding;
- **the sequence number**: only a forward step of at most :data:`SEQNO_WINDOW` counts as newer
  (serial arithmetic, so the uint32 wrap is a step like any other), so a forged jump of 2^30 is
  neither taken nor allowed to make the genuine stream look stale;
- **the speed reference**: clamped to the joint speed limits, as the robot controller does.

Every rejection is counted by the caller and reported through a :class:`RejectLog`, at most one
line per second per kind, so a flood cannot flood the log too.
"""

from __future__ import annotations

import logging
import socket
import time

import numpy as np

__all__ = [
    "MAX_EGM_DATAGRAM",
    "SEQNO_WINDOW",
    "Peer",
    "RejectLog",
    "clamp_speed",
    "read_datagram",
    "seqno_newer",
    "seqno_step",
]

MAX_EGM_DATAGRAM = 2048  # bytes; a full EgmRobot or EgmSensor is well under 1.5 kB
# A forward step of more than this many cycles (4 s at 250 Hz) is not "newer": longer silences
# have ended the session on both sides already (feedback_timeout, CommTimeout).
SEQNO_WINDOW = 1000
_U32 = 1 << 32


def seqno_step(a: int, b: int) -> int:
    """How far uint32 sequence number ``a`` is ahead of ``b``, in [0, 2^32) (mod 2^32)."""
    return (a - b) % _U32


def seqno_newer(a: int, b: int, window: int = SEQNO_WINDOW) -> bool:
    """Whether ``a`` comes after ``b`` by a forward step of 1 to ``window`` (through the wrap)."""
    return 0 < seqno_step(a, b) <= window


def clamp_speed(qdot: np.ndarray, limit: np.ndarray | None) -> tuple[np.ndarray, bool]:
    """``qdot`` clamped to ``[-limit, limit]`` per joint, and whether any joint was clamped."""
    if limit is None:
        return qdot, False
    clamped = np.clip(qdot, -limit, limit)
    return clamped, bool(np.any(clamped != qdot))


def read_datagram(sock: socket.socket, buffer: bytearray) -> tuple[bytes, tuple[str, int]] | None:
    """The next datagram waiting on ``sock``, cut at ``len(buffer)`` bytes; None when none is waiting.

    An ICMP error (the peer's port closed) also reads as None: it surfaces on a UDP socket's next
    receive on Linux, and ends the caller's drain like an empty queue.
    """
    try:
        n, addr = sock.recvfrom_into(buffer, len(buffer), socket.MSG_DONTWAIT)
    except OSError:  # BlockingIOError (nothing waiting), InterruptedError, ICMP errors
        return None
    return bytes(buffer[:n]), addr


class Peer:
    """The one address an endpoint accepts datagrams from: a host, and a port once known."""

    def __init__(self, host: str, port: int | None = None):
        self.host = host
        self.port = port

    @property
    def address(self) -> tuple[str, int] | None:
        return None if self.port is None else (self.host, self.port)

    def matches(self, addr) -> bool:
        """Whether ``addr`` is this peer (any port of its host while it is not yet paired)."""
        return addr[0] == self.host and (self.port is None or addr[1] == self.port)

    def pair(self, addr) -> None:
        """Take ``addr``'s port for good, if none is known yet (call after a valid datagram)."""
        if self.port is None and addr[0] == self.host:
            self.port = addr[1]


class RejectLog:
    """Warnings about refused datagrams, at most one per ``interval`` s per kind, with the count."""

    def __init__(self, logger: logging.Logger, endpoint: str, interval: float = 1.0):
        self._log = logger
        self._endpoint = endpoint
        self._interval = interval
        self._last: dict[str, float] = {}
        self._unreported: dict[str, int] = {}

    def note(self, kind: str, addr, detail: str = "") -> None:
        self._unreported[kind] = self._unreported.get(kind, 0) + 1
        now = time.monotonic()
        if now - self._last.get(kind, -np.inf) < self._interval:
            return
        count = self._unreported.pop(kind)
        self._last[kind] = now
        self._log.warning(
            "%s: refused %d %s datagram(s) since the last report, latest from %s:%s%s",
            self._endpoint,
            count,
            kind,
            addr[0],
            addr[1],
            f" ({detail})" if detail else "",
        )
