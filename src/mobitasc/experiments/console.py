"""A command's stderr: its log lines prefixed with the command, warnings counted, a live status line.

Every command runs inside :func:`command_console`, which routes the library's log (the
``mobitasc`` logger) to stderr at the command's verbosity (``-q``: errors only; default: warnings;
``-v``: also the info lines, e.g. the state transitions), each line prefixed with the command's
name. A warning that repeats (the same text but for its numbers, e.g. the EGM link's "missed its
deadline by 4.31 ms") is shown the first time and counted; the counts are told when the command
ends, one line per kind. On a terminal, a status line (:meth:`Console.status`) stays below the
log lines; it is cleared before the command's own output.
"""

from __future__ import annotations

import contextlib
import logging
import re
import shutil
import sys
import threading
from collections.abc import Iterator
from typing import TextIO

from mobitasc.jit import compile_notice

COMPILING = "compiling kernels (first run only)"
_CLEAR_LINE = "\r\033[K"
_NUMBER = re.compile(r"[-+]?\d+(\.\d+)?(e[-+]?\d+)?")


class Console:
    """Lines to ``stream`` prefixed with ``prog``; on a terminal (``live``) one status line kept below them."""

    def __init__(self, prog: str, stream: TextIO | None = None, live: bool | None = None):
        self.prog = prog
        self.stream = sys.stderr if stream is None else stream
        self.live = _is_terminal(self.stream) if live is None else live
        self.handler: CountingHandler | None = None  # set by command_console
        self._status = ""
        self._lock = threading.Lock()  # log lines also come from other threads (the EGM link's)

    @property
    def warnings(self) -> int:
        """How many warnings the library logged so far, repeats included."""
        return 0 if self.handler is None else self.handler.total

    def line(self, text: str) -> None:
        with self._lock:
            if self.live and self._status:
                self.stream.write(f"{_CLEAR_LINE}{self.prog}: {text}\n{self._status}")
            else:
                self.stream.write(f"{self.prog}: {text}\n")
            self.stream.flush()

    def status(self, text: str) -> None:
        """Replace the status line (a terminal only: elsewhere it would be one line per update)."""
        if not self.live:
            return
        width = shutil.get_terminal_size().columns - 1
        with self._lock:
            self._status = text[:width]
            self.stream.write(_CLEAR_LINE + self._status)
            self.stream.flush()

    def clear(self) -> None:
        if self.live and self._status:
            with self._lock:
                self._status = ""
                self.stream.write(_CLEAR_LINE)
                self.stream.flush()


def _is_terminal(stream: TextIO) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # a closed or stand-in stream
        return False


class CountingHandler(logging.Handler):
    """Log records as console lines ("warning: ...", "error: ..."); a repeated warning or error
    (the same logger and text but for its numbers) is shown once and counted."""

    def __init__(self, console: Console, level: int):
        super().__init__(level)
        self.console = console
        self.total = 0  # warnings, repeats included
        self._kinds: dict[tuple[str, str], list] = {}  # (logger, text without numbers) -> [level, first text, count]

    def emit(self, record: logging.LogRecord) -> None:
        try:
            text = record.getMessage()
            if record.exc_info:
                text += "\n" + logging.Formatter().formatException(record.exc_info)
            if record.levelno >= logging.WARNING:
                self.total += record.levelno < logging.ERROR
                level = "error" if record.levelno >= logging.ERROR else "warning"
                kind = self._kinds.setdefault((record.name, _NUMBER.sub("#", text)), [level, text, 0])
                kind[2] += 1
                if kind[2] > 1:
                    return
                text = f"{level}: {text}"
            self.console.line(text)
        except Exception:
            self.handleError(record)

    def repeats(self) -> list[str]:
        """One line per warning or error that came more than once: how many more, after the first."""
        return [
            f"{level}: {count - 1} more like {first!r} ({count} in all)"
            for level, first, count in self._kinds.values()
            if count > 1
        ]


@contextlib.contextmanager
def command_console(prog: str, verbose: bool = False, quiet: bool = False) -> Iterator[Console]:
    """The library's log to stderr for the duration of a command, at its verbosity; see the module."""
    console = Console(prog, live=False if quiet else None)  # -q: no status line either
    level = logging.ERROR if quiet else logging.INFO if verbose else logging.WARNING
    console.handler = CountingHandler(console, level)
    logger = logging.getLogger("mobitasc")
    saved_level = logger.level
    logger.addHandler(console.handler)
    logger.setLevel(level)
    notice = contextlib.nullcontext() if quiet else compile_notice(lambda: console.line(COMPILING))
    try:
        with notice:
            yield console
    finally:
        console.clear()
        for line in console.handler.repeats():
            console.line(line)
        logger.removeHandler(console.handler)
        logger.setLevel(saved_level)
