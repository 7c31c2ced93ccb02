"""Child processes that die with their parent: campaign workers and the EGM robot process.

Without it a SIGKILLed campaign or run leaves its children running their episodes to the end (and
multiprocessing's resource tracker with them, which exits only when every child holding its pipe
is gone). Linux's parent-death signal has the kernel kill the child; it is tied to the thread that
spawned the child. A parent that died before the prctl took effect is caught by the check after it.
"""

from __future__ import annotations

import ctypes
import os
import signal

_PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(parent: int) -> None:
    """Have the kernel SIGKILL this process when ``parent`` (its parent's pid) dies; call it first thing
    in the child (a pool initializer, a process target). Not Linux: nothing (the child outlives a killed parent)."""
    prctl = getattr(ctypes.CDLL(None, use_errno=True), "prctl", None)
    if prctl is None:
        return
    if prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) != 0:
        raise OSError(ctypes.get_errno(), "prctl(PR_SET_PDEATHSIG) failed")
    if os.getppid() != parent:
        os.kill(os.getpid(), signal.SIGKILL)
