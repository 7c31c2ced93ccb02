"""A run's output directory: claimed before anything runs, never emptied of what the run did not write.

:func:`claim_output_dir` checks the directory a run writes into and makes it: a file, a path under a
file or a place that cannot be written to is an :class:`OutputDirError` naming the path; so is an
existing directory with anything in it, unless ``force``. Even with ``force`` only the run's own
files (the names ``is_ours`` accepts) are removed, and only once every check passed; anything else
stays where it was. :func:`write_atomically` and :class:`CsvRowLog` write so that a run killed at
any instant leaves either the previous whole file or the new whole one, and rows flushed as they
came.
"""

from __future__ import annotations

import contextlib
import csv
import io
import logging
import os
import shutil
from collections.abc import Callable, Collection, Sequence
from pathlib import Path

from mobitasc.errors import MobitascError

__all__ = ["CsvRowLog", "OutputDirError", "claim_output_dir", "write_atomically"]

log = logging.getLogger(__name__)


class OutputDirError(MobitascError, ValueError):
    """An output directory that cannot be written, or that holds files the run would replace."""


def claim_output_dir(
    path: Path, names: Collection[str], is_ours: Callable[[Path], bool], *, force: bool = False
) -> None:
    """Make ``path`` a writable directory holding none of the run's old files; see the module's rules.

    ``names`` are the entries a run writes; ``is_ours(entry)`` says whether one found there is what
    a run wrote (a folder it accepts is removed whole, so it must check the folder's contents).
    An entry of those names that is not ours is an error even with ``force``: the run would
    overwrite it.
    """
    path = Path(path)
    where = f"output directory {path}"
    for above in (path, *path.parents):
        if above.exists() and not above.is_dir():
            what = "is a file" if above == path else f"is under {above}, a file"
            raise OutputDirError(f"{where}: {what}; name a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputDirError(f"{where}: cannot be created ({error.strerror or error})") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutputDirError(f"{where}: is not writable")
    entries = sorted(path.iterdir())
    if not entries:
        return
    if not force:
        raise OutputDirError(
            f"{where}: is not empty ({len(entries)} entries); name a new one, or pass --force to replace a run's files in it"
        )
    ours = [entry for entry in entries if is_ours(entry)]
    for entry in entries:
        if entry.name in names and entry not in ours:
            raise OutputDirError(f"{where}: {entry.name} holds files a run does not write; move them or name a new one")
    for entry in ours:
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()


def write_atomically(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file beside it, synced, then renamed over it."""
    temporary = path.with_name(path.name + ".tmp")
    with open(temporary, "w", newline="") as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(temporary, path)


class CsvRowLog:
    """A CSV file written row by row as a run goes, each row flushed to the OS as it is written.

    :meth:`replace` swaps in the whole table when the run ends (atomically: a kill during it leaves
    the streamed rows). Numbers are written with 6 significant digits, lines end in CRLF (as
    Python's csv writer does); a row is formatted with one ``%`` (a third of a per-value f-string).
    """

    def __init__(self, path: Path, columns: Sequence[str]):
        self.path = Path(path)
        self.columns = tuple(columns)
        self._format = ",".join(["%.6g"] * len(self.columns)) + "\r\n"
        self._handle = open(self.path, "w", newline="")  # open for the run: close() closes it
        self._handle.write(self._header())
        self._handle.flush()

    def write(self, row) -> None:
        """Append a row (a float array); a failing disk stops the streaming (logged once), not the run."""
        if self._handle.closed:
            return
        try:
            self._handle.write(self._format % tuple(row.tolist()))
            self._handle.flush()
        except OSError as error:
            log.error("%s: rows no longer written as the run goes (%s)", self.path, error)
            self.close()

    def replace(self, rows) -> None:
        """Close the streamed file and put ``rows`` (the run's final table, a 2-D array) in its place."""
        self.close()
        write_atomically(self.path, self._header() + "".join(self._format % tuple(row) for row in rows.tolist()))

    def close(self) -> None:
        with contextlib.suppress(OSError):  # a full disk at the end must not hide the run's outcome
            self._handle.close()

    def _header(self) -> str:
        buffer = io.StringIO()
        csv.writer(buffer).writerow(self.columns)
        return buffer.getvalue()
