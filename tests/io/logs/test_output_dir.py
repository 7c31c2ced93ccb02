"""The output directory's rules, and the CSV rows written as a run goes."""

from __future__ import annotations

import csv
import io
import math

import numpy as np
import pytest

from mobitasc.io.logs.output_dir import CsvRowLog, OutputDirError, claim_output_dir, write_atomically

NAMES = ("log.csv", "bag")


def _ours(entry) -> bool:
    return entry.name in NAMES


def test_a_new_directory_is_made_with_its_parents(tmp_path):
    claim_output_dir(tmp_path / "a" / "b", NAMES, _ours)
    assert (tmp_path / "a" / "b").is_dir()


def test_force_removes_only_our_entries(tmp_path):
    (tmp_path / "log.csv").write_text("old")
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "x").write_text("old")
    (tmp_path / "mine.txt").write_text("keep")
    with pytest.raises(OutputDirError, match="is not empty"):
        claim_output_dir(tmp_path, NAMES, _ours)
    assert (tmp_path / "log.csv").exists()
    claim_output_dir(tmp_path, NAMES, _ours, force=True)
    assert [p.name for p in tmp_path.iterdir()] == ["mine.txt"]


def test_a_name_we_write_holding_something_else_is_refused_even_forced(tmp_path):
    (tmp_path / "bag").mkdir()
    (tmp_path / "log.csv").write_text("old")
    with pytest.raises(OutputDirError, match=r"bag holds files a run does not write"):
        claim_output_dir(tmp_path, NAMES, lambda entry: entry.name == "log.csv", force=True)
    assert (tmp_path / "log.csv").read_text() == "old"  # checked first, removed after: nothing gone


def test_the_rows_are_on_disk_as_they_are_written_and_format_as_the_csv_writer_does(tmp_path):
    rows = np.array([[0.004, math.nan, -0.0, 1e-7, 123456789.0], [math.inf, -math.inf, 2.5, -1 / 3, 7.0]])
    log = CsvRowLog(tmp_path / "log.csv", ["a", "b", "c", "d", "e"])
    log.write(rows[0])
    expected = io.StringIO()
    writer = csv.writer(expected)
    writer.writerow(["a", "b", "c", "d", "e"])
    writer.writerow([f"{v:.6g}" for v in rows[0]])
    assert (tmp_path / "log.csv").read_bytes().decode() == expected.getvalue()  # before any close
    log.replace(rows[::-1])
    expected = io.StringIO()
    writer = csv.writer(expected)
    writer.writerow(["a", "b", "c", "d", "e"])
    writer.writerows([f"{v:.6g}" for v in row] for row in rows[::-1])
    assert (tmp_path / "log.csv").read_bytes().decode() == expected.getvalue()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.csv"]


def test_an_atomic_write_replaces_the_whole_file(tmp_path):
    (tmp_path / "m.json").write_text("old, longer than the new text")
    write_atomically(tmp_path / "m.json", "new")
    assert (tmp_path / "m.json").read_text() == "new" and sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]
