"""The commands' exit codes, and which one an episode's outcome gets.

0: done; for ``mobitasc run``, every can placed. 1: the task failed (a can not placed, a safe
hold, a time limit, a crash). 2: bad input (arguments, scenario, files); nothing ran. 3: the EGM
link was lost or the robot process died. 130: interrupted (Ctrl-C), what ran written.
"""

from __future__ import annotations

OK = 0
TASK_FAILED = 1
BAD_INPUT = 2
LINK_LOST = 3
INTERRUPTED = 130  # 128 + SIGINT, as a shell reports a process that SIGINT ended

INTERRUPTED_OUTCOME = "interrupted"


class EpisodeInterrupted(KeyboardInterrupt):
    """Ctrl-C ended an episode after its log and ``metrics`` (outcome "interrupted") were written.

    A KeyboardInterrupt still, so that a caller that runs many episodes (a campaign) stops too."""

    def __init__(self, metrics: dict):
        super().__init__(INTERRUPTED_OUTCOME)
        self.metrics = metrics


def episode_exit_code(metrics: dict) -> int:
    """The exit code of ``mobitasc run`` for an episode's metrics."""
    outcome = metrics["outcome"]
    if outcome.startswith(INTERRUPTED_OUTCOME):
        return INTERRUPTED
    if outcome.startswith("link lost"):
        return LINK_LOST
    return OK if metrics["success"] else TASK_FAILED
