"""A rosbag2 directory written as a series of MCAP files, each closed before the next opens.

A run can be killed at any instant (SIGKILL, power loss): an MCAP file gets its summary and index
only when it is closed, and the standard readers refuse one without. So the bag is split, as
``ros2 bag record --max-bag-duration`` does: every ``split_seconds`` of log time the open file is
closed, moved beside the others and ``metadata.yaml`` is rewritten (temp file, fsync, rename) to list
the closed files only. What a kill leaves is a bag of every file closed before it; the one that was
open stays in its own staging folder, ``<bag>/<name>_<n>/``, unlisted.

A split is closed on a thread of its own (one at a time, in order): closing writes the file's index
and waits for the disk (fsync), 20-200 ms, which the control loop that logs must not wait for.
:meth:`SplitBagWriter.close` waits for every close; a failed close is raised there or at the next
split.

Each split is written by ``rosbags``' rosbag2 writer into that staging folder (the writer names
the file after its folder, and records that name in the file's own metadata record), so the file
moved out as ``<bag>/<name>_<n>.mcap`` is exactly what ``rosbags`` writes and reads.

Each file must open alone (Foxglove, a kept piece of a killed run), so a topic written ``latched``
(``/tf_static``, ``/robot_description``, the state) is written again at the start of every later
file with its latest message, as a transient-local publisher hands it to a late subscriber; its
connection is recorded with that QoS, so ``ros2 bag play`` latches it too.
"""

from __future__ import annotations

import os
import re
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path

import yaml
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import StoragePlugin, Writer

from mobitasc.errors import LogFormatError

__all__ = ["SplitBagWriter", "bag_files", "is_bag_file"]

_ROSBAG2_VERSION = 8  # the oldest format rosbags writes (ROS 2 Jazzy's rosbag2 reads it)
METADATA = "metadata.yaml"
# libyaml's loader and dumper where PyYAML has them: a split's close reads and writes the metadata
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
_DEFAULT = QosTime(0, 0)  # rmw's "unspecified" duration
_LATCHED = Qos(
    QosHistory.KEEP_LAST,
    1,
    QosReliability.RELIABLE,
    QosDurability.TRANSIENT_LOCAL,
    _DEFAULT,
    _DEFAULT,
    QosLiveliness.AUTOMATIC,
    _DEFAULT,
    False,
)


def is_bag_file(bag: Path, name: str) -> bool:
    """Whether ``name`` in the bag directory ``bag`` is one this writer makes (a split, its staging folder, the metadata)."""
    return (
        name in (METADATA, METADATA + ".tmp") or re.fullmatch(rf"{re.escape(bag.name)}_\d+(\.mcap)?", name) is not None
    )


def bag_files(bag) -> list[Path]:
    """The closed MCAP files of a bag directory, in the order ``metadata.yaml`` lists them."""
    bag = Path(bag)
    try:
        info = yaml.load((bag / METADATA).read_text(), Loader=_LOADER)["rosbag2_bagfile_information"]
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
        self._latched: dict[str, tuple[str, object, bytes]] = {}  # topic: its latest (msgtype, typestore, data)
        self.counts: dict[str, int] = {}  # messages per topic in the bag, the repeated latched ones included
        self._closer = ThreadPoolExecutor(max_workers=1, thread_name_prefix="bag-close")
        self._closing: list[Future] = []  # closes handed to the closer, not yet checked

    def write(self, topic: str, msgtype: str, typestore, ns: int, data: bytes, *, latched: bool = False) -> None:
        """Log ``data`` at ``ns``; a message ``split_seconds`` after the open file's first one starts the next.

        ``latched``: the topic's latest message is repeated at the start of each later file."""
        if self._writer is not None and ns - self._split_start >= self.split_ns:
            self._close_split()
        if self._writer is None:
            self._open_split(ns, replace=topic if latched else None)
        if latched:
            self._latched[topic] = (msgtype, typestore, data)
        self._write(topic, msgtype, typestore, ns, data)

    def _open_split(self, ns: int, replace: str | None) -> None:
        """The next file, starting with the latched topics' latest messages (but ``replace``'s, about to be written)."""
        self._writer = Writer(
            self.path / f"{self.path.name}_{self._index}",
            version=_ROSBAG2_VERSION,
            storage_plugin=StoragePlugin.MCAP,
        )
        self._writer.open()
        self._connections, self._split_start = {}, ns
        for topic, (msgtype, typestore, data) in self._latched.items():
            if topic != replace:
                self._write(topic, msgtype, typestore, ns, data)

    def _write(self, topic: str, msgtype: str, typestore, ns: int, data: bytes) -> None:
        connection = self._connections.get(topic)
        if connection is None:  # added on a topic's first message in each file, as rosbag2 does
            qos = (_LATCHED,) if topic in self._latched else ()
            connection = self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=typestore, offered_qos_profiles=qos
            )
        self._writer.write(connection, ns, data)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def close(self) -> None:
        """Close the open split and wait for every close; a bag with no message still gets a
        ``metadata.yaml`` (listing no file)."""
        if self._writer is not None:
            self._close_split()
        self._closer.shutdown(wait=True)
        self._check_closes()
        if not self._closed_files:
            self._write_metadata()

    def _close_split(self) -> None:
        """Hand the open split to the closer; raise what an earlier close raised."""
        self._check_closes()
        writer, self._writer = self._writer, None
        self._index += 1
        self._closing.append(self._closer.submit(self._finish_split, writer))

    def _check_closes(self) -> None:
        done = [future for future in self._closing if future.done()]
        self._closing = [future for future in self._closing if not future.done()]
        for future in done:
            future.result()

    def _finish_split(self, writer: Writer) -> None:
        """Close a split's file, move it beside the others, list it in the metadata (the closer's thread)."""
        writer.close()
        staging = writer.path
        name = f"{staging.name}.mcap"
        with open(staging / name, "rb") as finished:  # on disk before the metadata names it
            os.fsync(finished.fileno())
        os.replace(staging / name, self.path / name)
        info = yaml.load((staging / METADATA).read_text(), Loader=_LOADER)["rosbag2_bagfile_information"]
        (staging / METADATA).unlink()
        staging.rmdir()
        self._closed_files.append(info)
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
            yaml.dump({"rosbag2_bagfile_information": information}, handle, Dumper=_DUMPER, sort_keys=False)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(temporary, self.path / METADATA)
