"""A finished run read back from its folder (``rosbag/``, ``metrics.json``), for the replay.

Everything comes from what the run wrote, nothing from inside the episode: the URDF
(``/robot_description``), the TF tree (``/tf_static`` and ``/tf``: the arm's joints and the base
estimate's edges odom -> base_x_link -> base_y_link -> base_link), the truth (``/truth/base_pose``,
``/truth/wrench``, ``/truth/cans``), the F/T reading (``/ft``) and the controller's state
(``/state``). Times are seconds on the run's clock: the stamps minus the stamp of
``/robot_description``, which the run writes at t = 0 (so wall-clock and run-clock stamps read alike).
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from collections import defaultdict

import numpy as np
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from mobitasc.errors import LogFormatError

__all__ = ["Edge", "RunReplay", "read_run"]

REQUIRED = ("/robot_description", "/tf_static", "/tf")  # without these there is no robot to draw


@dataclasses.dataclass(frozen=True)
class Edge:
    """A TF edge over time: the child frame's pose in its parent at each time (quaternions (x, y, z, w))."""

    parent: str
    times: np.ndarray  # (n,) s
    translations: np.ndarray  # (n, 3) m
    rotations: np.ndarray  # (n, 4)
    static: bool  # a fixed joint's (/tf_static): one pose, at all times


@dataclasses.dataclass(frozen=True)
class RunReplay:
    urdf: str
    edges: dict[str, Edge]  # child frame -> its edge; a static edge has the single time 0
    ft: tuple[np.ndarray, np.ndarray]  # times (n,), wrenches (n, 6): the controller's F/T reading, in plate
    true_wrench: tuple[np.ndarray, np.ndarray]  # the same, the simulator's truth (empty over the EGM link)
    base: tuple[np.ndarray, np.ndarray]  # times (n,), poses (n, 3) (x, y, yaw) in odom: the estimate (/odom)
    true_base: tuple[np.ndarray, np.ndarray]  # the same, the simulator's truth (empty over the EGM link)
    cans: list[tuple[float, np.ndarray]]  # (time, (k, 9) rows: centre xyz, quaternion xyzw, radius, height)
    states: list[tuple[float, str]]  # (time, the controller's state name) at each change
    metrics: dict | None  # metrics.json, None if the run ended without one

    def path(self, frame: str) -> str:
        """The frame's entity path: its chain of parents from the tree's root, joined by '/'."""
        chain = [frame]
        while chain[-1] in self.edges:
            chain.append(self.edges[chain[-1]].parent)
            if len(chain) > len(self.edges) + 1:
                raise LogFormatError(f"TF tree: frame {frame!r} is on a cycle of parents")
        return "/".join(reversed(chain))

    @property
    def duration(self) -> float:
        return max((float(edge.times[-1]) for edge in self.edges.values()), default=0.0)


def _vec(v) -> tuple[float, float, float]:
    return (v.x, v.y, v.z)


def _quat(q) -> tuple[float, float, float, float]:
    return (q.x, q.y, q.z, q.w)


def _yaw(q) -> float:
    return float(np.arctan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2)))


def _series(times: list, rows: list, width: int) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(times, dtype=float), np.asarray(rows, dtype=float).reshape(-1, width)


def read_run(run_dir) -> RunReplay:
    """The run in ``run_dir`` (a ``mobitasc run --out`` folder); LogFormatError names what is missing."""
    run_dir = pathlib.Path(run_dir)
    bag = run_dir / "rosbag"
    if not (bag / "metadata.yaml").is_file():
        raise LogFormatError(f"{run_dir}: no rosbag/metadata.yaml; a run folder is what 'mobitasc run --out' writes")
    typestore = get_typestore(Stores.ROS2_HUMBLE)
    static: dict[str, tuple] = {}
    moving: dict[str, tuple[str, list, list, list]] = {}
    series: dict[str, tuple[list, list]] = defaultdict(lambda: ([], []))
    cans, states = [], []
    try:
        reader = AnyReader([bag], default_typestore=typestore)
        reader.open()
    except Exception as error:  # rosbags raises its own kinds for a damaged bag
        raise LogFormatError(f"{bag}: not a readable rosbag2 bag ({error})") from error
    try:
        missing = [topic for topic in REQUIRED if topic not in reader.topics]
        if missing:
            raise LogFormatError(f"{bag}: no topic {', '.join(missing)}; the replay needs {', '.join(REQUIRED)}")
        description = [c for c in reader.connections if c.topic == "/robot_description"]
        for connection, ns, raw in reader.messages(connections=description):
            urdf, t0 = reader.deserialize(raw, connection.msgtype).data, ns  # the first: t = 0
            break
        # A message's log time is its stamp (a TF message's edges share it); String has no stamp.
        for connection, ns, raw in reader.messages():
            topic, message, t = connection.topic, reader.deserialize(raw, connection.msgtype), (ns - t0) * 1e-9
            if topic == "/tf_static":  # repeated at each file's start: the same edges
                for tf in message.transforms:
                    static[tf.child_frame_id] = (
                        tf.header.frame_id,
                        _vec(tf.transform.translation),
                        _quat(tf.transform.rotation),
                    )
            elif topic == "/tf":
                for tf in message.transforms:
                    parent, times, translations, rotations = moving.setdefault(
                        tf.child_frame_id, (tf.header.frame_id, [], [], [])
                    )
                    (
                        times.append(t),
                        translations.append(_vec(tf.transform.translation)),
                        rotations.append(_quat(tf.transform.rotation)),
                    )
            elif topic in ("/ft", "/truth/wrench"):
                times, rows = series[topic]
                times.append(t), rows.append((*_vec(message.wrench.force), *_vec(message.wrench.torque)))
            elif topic in ("/odom", "/truth/base_pose"):
                times, rows = series[topic]
                pose = message.pose.pose if topic == "/odom" else message.pose
                times.append(t), rows.append((pose.position.x, pose.position.y, _yaw(pose.orientation)))
            elif topic == "/truth/cans" and message.markers:
                rows = [
                    (*_vec(m.pose.position), *_quat(m.pose.orientation), m.scale.x / 2, m.scale.z)
                    for m in message.markers
                ]
                cans.append((t, np.asarray(rows, dtype=float)))
            elif topic == "/state" and (not states or states[-1][1] != message.data):  # a file's repeat is no change
                states.append((t, message.data))
    finally:
        reader.close()
    edges = {
        child: Edge(parent, np.zeros(1), np.array([xyz]), np.array([xyzw]), static=True)
        for child, (parent, xyz, xyzw) in static.items()
    }
    for child, (parent, times, translations, rotations) in moving.items():
        edges[child] = Edge(parent, np.asarray(times), np.asarray(translations), np.asarray(rotations), static=False)
    metrics_file = run_dir / "metrics.json"
    metrics = json.loads(metrics_file.read_text()) if metrics_file.is_file() else None
    return RunReplay(
        urdf=urdf,
        edges=edges,
        ft=_series(*series["/ft"], 6),
        true_wrench=_series(*series["/truth/wrench"], 6),
        base=_series(*series["/odom"], 3),
        true_base=_series(*series["/truth/base_pose"], 3),
        cans=cans,
        states=states,
        metrics=metrics,
    )
