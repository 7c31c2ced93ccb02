"""A rosbag2 directory written as a series of MCAP files, each closed before the next opens.

A run can be killed at any instant (SIGKILL, power loss): an MCAP file gets its summary and index
only when it is closed, and the standard readers refuse one without. So the bag is split, as
``ros2 bag record --max-bag-duration`` does: every ``split_seconds`` of log time the open file is
closed, moved beside the others and ``metadata.yaml`` is rewritten (temp file, fsync, rename) to list
the closed files only. What a kill leaves is a bag of every file closed before it; the one that was
open stays in its own staging folder, ``<bag>/<name>_<n>/``, unlisted.

Each split is written by ``rosbags``' rosbag2 writer into that staging folder (the writer names
the file after its folder, and records that name in the file's own metadata record), so the file
moved out as ``<bag>/<name>_<n>.mcap`` is exactly what ``rosbags`` writes and reads.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import yaml
from rosbags.rosbag2 import StoragePlugin, Writer

from mobitasc.errors import LogFormatError

__all__ = ["SplitBagWriter", "bag_files", "is_bag_file"]

_ROSBAG2_VERSION = 8  # the oldest format rosbags writes (ROS 2 Jazzy's rosbag2 reads it)
METADATA = "metadata.yaml"


def is_bag_file(bag: Path, name: str) -> bool:
    """Whether ``name`` in the bag directory ``bag`` is one this writer makes (a split, its staging folder, the metadata)."""
    return (
        name in (METADATA, METADATA + ".tmp") or re.fullmatch(rf"{re.escape(bag.name)}_\d+(\.mcap)?", name) is not None
    )


def bag_files(bag) -> list[Path]:
    """The closed MCAP files of a bag directory, in the order ``metadata.yaml`` lists them."""
    bag = Path(bag)
    try:
        info = yaml.safe_load((bag / METADATA).read_text())["rosbag2_bagfile_information"]
        return [bag / name for name in info["relative_file_paths"]]
    except (OSError, yaml.YAMLError, KeyError, TypeError) as error:
        raise LogFormatError(f"{bag / METADATA}: not a rosbag2 metadata file ({error})") from None


class SplitBagWriter:
    """Serialized messages into a rosbag2 bag at ``path`` (a new or empty directory), split by log time."""

    def __init__(self, path, split_seconds: float):
        self.path = Path(path)
        self.split_ns = round(split_seconds * 1e9)
        self.path.mkdir(parents=True, exist_ok=True)
        self._closed_files: list[dict] = []  # each closed split's own metadata
        self._index = 0
        self._writer: Writer | None = None
        self._connections: dict[str, object] = {}
        self._split_start: int | None = None

    def write(self, topic: str, msgtype: str, typestore, ns: int, data: bytes) -> None:
        """Log ``data`` at ``ns``; a message ``split_seconds`` after the open file's first one starts the next."""
        if self._writer is not None and ns - self._split_start >= self.split_ns:
            self._close_split()
        if self._writer is None:
            self._writer = Writer(
                self.path / f"{self.path.name}_{self._index}",
                version=_ROSBAG2_VERSION,
                storage_plugin=StoragePlugin.MCAP,
            )
            self._writer.open()
            self._connections, self._split_start = {}, ns
        connection = self._connections.get(topic)
        if connection is None:  # added on a topic's first message in each file, as rosbag2 does
            connection = self._connections[topic] = self._writer.add_connection(topic, msgtype, typestore=typestore)
        self._writer.write(connection, ns, data)

    def close(self) -> None:
        """Close the open split; a bag with no message still gets a ``metadata.yaml`` (listing no file)."""
        if self._writer is not None:
            self._close_split()
        elif not self._closed_files:
            self._write_metadata()

    def _close_split(self) -> None:
        writer, self._writer = self._writer, None
        writer.close()
        staging = writer.path
        name = f"{staging.name}.mcap"
        with open(staging / name, "rb") as finished:  # on disk before the metadata names it
            os.fsync(finished.fileno())
        os.replace(staging / name, self.path / name)
        info = yaml.safe_load((staging / METADATA).read_text())["rosbag2_bagfile_information"]
        (staging / METADATA).unlink()
        staging.rmdir()
        self._closed_files.append(info)
        self._index += 1
        self._write_metadata()

    def _write_metadata(self) -> None:
        """metadata.yaml for the closed files: their names, counts per topic, time span."""
        splits = self._closed_files
        topics: dict[str, dict] = {}
        for info in splits:
            for entry in info["topics_with_message_count"]:
                name = entry["topic_metadata"]["name"]
                if name in topics:
                    topics[name]["message_count"] += entry["message_count"]
                else:
                    topics[name] = {"topic_metadata": entry["topic_metadata"], "message_count": entry["message_count"]}
        files = [file for info in splits for file in info["files"]]
        start = min((f["starting_time"]["nanoseconds_since_epoch"] for f in files), default=0)
        end = max(
            (f["starting_time"]["nanoseconds_since_epoch"] + f["duration"]["nanoseconds"] for f in files), default=0
        )
        information = {
            "version": _ROSBAG2_VERSION,
            "storage_identifier": "mcap",
            "relative_file_paths": [f["path"] for f in files],
            "duration": {"nanoseconds": end - start},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(f["message_count"] for f in files),
            "topics_with_message_count": list(topics.values()),
            "compression_format": "",
            "compression_mode": "",
            "files": files,
            "custom_data": None,
            "ros_distro": "rosbags",
        }
        temporary = self.path / (METADATA + ".tmp")
        with open(temporary, "w") as handle:
            yaml.safe_dump({"rosbag2_bagfile_information": information}, handle, sort_keys=False)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, self.path / METADATA)
