"""The run's bag draws in Foxglove: one TF tree from the URDF, frames that exist, FK and /odom consistent."""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET
from collections import defaultdict
from types import SimpleNamespace

import numpy as np
import pinocchio as pin
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from mobitasc.experiments.episode import BAG, run_episode
from mobitasc.experiments.scenario import load_scenario
from mobitasc.io.logs.split_bag import bag_files
from mobitasc.robots import ARM_JOINTS, load_urdf
from mobitasc.sim.scene import GRAVITY

SHORT = ["cans.count=2", "time_limit=5"]  # three files: the arm moves, the estimator runs, the state changes
ARM_LINKS = [f"link_{i}_l" for i in range(1, 8)]


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """One short run: its scenario, metrics, the wall-clock span it ran in and every message by topic."""
    out = tmp_path_factory.mktemp("run")
    scenario = load_scenario(overrides=SHORT)
    before = time.time()
    metrics = run_episode(scenario, out)
    after = time.time()
    messages = defaultdict(list)  # topic: [(log time ns, message)]
    with AnyReader([out / BAG]) as reader:
        for connection, t, raw in reader.messages():
            messages[connection.topic].append((t, reader.deserialize(raw, connection.msgtype)))
    return SimpleNamespace(
        scenario=scenario, metrics=metrics, span=(before, after), messages=messages, out=out, edges=_edges(messages)
    )


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _se3(transform) -> pin.SE3:
    r, p = transform.rotation, transform.translation
    return pin.SE3(pin.Quaternion(r.w, r.x, r.y, r.z).matrix(), np.array([p.x, p.y, p.z]))


def _edges(messages) -> dict:
    """stamp (None for /tf_static): {child: (parent, SE3)} of the TF messages of that stamp."""
    by_stamp = defaultdict(dict)
    for topic in ("/tf_static", "/tf"):
        for _, msg in messages[topic]:
            for tf in msg.transforms:
                key = None if topic == "/tf_static" else _ns(tf.header.stamp)
                by_stamp[key][tf.child_frame_id] = (tf.header.frame_id, _se3(tf.transform))
    return by_stamp


def _tree(run, stamp: int) -> dict:
    """child: (parent, SE3) of /tf_static and of every /tf message stamped ``stamp``."""
    return {**run.edges[None], **run.edges.get(stamp, {})}


def _chain(edges: dict, frame: str, root: str = "world") -> tuple[list[str], pin.SE3]:
    """The frames from ``frame`` up to ``root`` and the pose of ``frame`` in ``root``."""
    path, pose = [frame], pin.SE3.Identity()
    while frame != root:
        assert frame in edges, f"{frame} has no parent on /tf or /tf_static"
        frame, edge = edges[frame]
        pose = edge * pose
        path.append(frame)
    return path, pose


def _description(messages):
    (_, urdf), *_ = messages["/robot_description"]
    return load_urdf(urdf.data)


def _urdf_links(messages) -> list[str]:
    (_, urdf), *_ = messages["/robot_description"]
    return [link.get("name") for link in ET.fromstring(urdf.data).iter("link")]


def _frame_ids(messages) -> set[str]:
    """Every frame a message names: headers, TF children, odometry children, markers."""
    frames = set()
    for topic, listed in messages.items():
        for _, msg in listed:
            if topic in ("/tf", "/tf_static"):
                frames |= {f for tf in msg.transforms for f in (tf.header.frame_id, tf.child_frame_id)}
            elif topic == "/truth/cans":
                frames |= {marker.header.frame_id for marker in msg.markers}
            elif hasattr(msg, "header"):
                frames.add(msg.header.frame_id)
            if topic == "/odom":
                frames.add(msg.child_frame_id)
    return frames - {""}  # a JointState names no frame


@pytest.mark.episode
def test_every_frame_id_is_in_the_tf_tree_and_in_the_urdf(run):
    messages = run.messages
    urdf_links = set(_urdf_links(messages))
    tree = {"world"} | {
        tf.child_frame_id for topic in ("/tf", "/tf_static") for _, msg in messages[topic] for tf in msg.transforms
    }
    frames = _frame_ids(messages)
    assert {"world", "odom", "base_link", "imu_link", "plate", "tcp_l"} <= frames
    assert frames <= tree and frames <= urdf_links
    assert tree == urdf_links  # the whole URDF drawn: every link on /tf or /tf_static


@pytest.mark.episode
def test_fk_from_the_joint_states_matches_tf_through_the_arm_to_the_tcp(run):
    messages = run.messages
    robot = _description(messages)
    data = robot.model.createData()
    arm = robot.joint_indices(ARM_JOINTS)
    states = {_ns(state.header.stamp): state for _, state in messages["/joint_states"]}
    arm_stamps = [
        _ns(msg.transforms[0].header.stamp)
        for _, msg in messages["/tf"]
        if msg.transforms[0].child_frame_id == "link_1_l"
    ]
    # The arm's links at 100 Hz, each at a joint state's stamp: 2 in 5 cycles of 4 ms.
    assert 0.3 * len(states) < len(arm_stamps) < 0.5 * len(states)
    for stamp in arm_stamps[:: max(1, len(arm_stamps) // 40)]:  # 40 through the run
        state = states[stamp]
        assert list(state.name) == list(ARM_JOINTS)
        path, _ = _chain(_tree(run, stamp), "tcp_l")
        assert path[: path.index("yumi_body") + 1] == ["tcp_l", "tool_l", *reversed(ARM_LINKS), "yumi_body"]
        assert path[-1] == "world"
        q = robot.neutral()
        q[arm] = state.position
        pin.framesForwardKinematics(robot.model, data, q)
        for frame in [*ARM_LINKS, "tcp_l"]:
            _, pose = _chain(_tree(run, stamp), frame)
            expected = data.oMf[robot.frame_id(frame)]
            assert np.allclose(pose.translation, expected.translation, atol=1e-9), frame
            assert np.allclose(pose.rotation, expected.rotation, atol=1e-9), frame
    assert len({tuple(s.position) for s in states.values()}) > 100  # the arm moved


@pytest.mark.episode
def test_odom_and_tf_give_the_same_base_pose(run):
    messages = run.messages
    odometry = messages["/odom"]
    assert len(odometry) > 100
    for _, odom in odometry:
        assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")
        path, pose = _chain(_tree(run, _ns(odom.header.stamp)), "base_link", root="odom")
        assert path == ["base_link", "base_y_link", "base_x_link", "odom"]
        p, o = odom.pose.pose.position, odom.pose.pose.orientation
        assert np.allclose(pose.translation, [p.x, p.y, p.z], rtol=0, atol=1e-12)
        assert np.allclose(pose.rotation, pin.Quaternion(o.w, o.x, o.y, o.z).matrix(), rtol=0, atol=1e-12)
    # One estimate, near the truth (the truth topic at the nearest stamp).
    truth = {t: msg.pose.position for t, msg in messages["/truth/base_pose"]}
    stamps = np.array(sorted(truth))
    for t, odom in odometry[-20:]:
        nearest = truth[stamps[np.argmin(np.abs(stamps - t))]]
        assert math.hypot(odom.pose.pose.position.x - nearest.x, odom.pose.pose.position.y - nearest.y) < 0.01


@pytest.mark.episode
def test_imu_follows_rep_145(run):
    scenario, messages = run.scenario, run.messages
    imu = scenario.sim.imu
    readings = [msg for _, msg in messages["/imu"]]
    assert {m.header.frame_id for m in readings} == {"imu_link"}
    assert all(m.linear_acceleration.z == GRAVITY for m in readings)  # specific force: +g up, at rest
    accel = np.mean([[m.linear_acceleration.x, m.linear_acceleration.y] for m in readings], axis=0)
    assert np.all(np.abs(accel) < 0.5)  # the base's acceleration, not gravity, in the horizontal
    for m in readings:
        assert m.orientation_covariance[0] == -1.0  # no orientation estimate
        assert np.array_equal(
            np.reshape(m.linear_acceleration_covariance, (3, 3)), np.eye(3) * (imu.accel_noise**2 + imu.accel_bias**2)
        )
        assert np.array_equal(
            np.reshape(m.angular_velocity_covariance, (3, 3)), np.eye(3) * (imu.gyro_noise**2 + imu.gyro_bias**2)
        )


@pytest.mark.episode
def test_each_file_opens_alone_with_the_robot_and_its_static_tree(run):
    messages, out = run.messages, run.out
    files = bag_files(out / BAG)
    assert len(files) >= 3
    static = {tf.child_frame_id for tf in messages["/tf_static"][0][1].transforms}
    for path in files:
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
            first = {}
            for _, channel, message, decoded in reader.iter_decoded_messages():
                first.setdefault(channel.topic, (message.log_time, decoded))
        # First in the file: only a reading stamped at capture, written when it arrived, may be earlier.
        start = min(t for topic, (t, _) in first.items() if topic not in ("/imu", "/ft"))
        assert first["/robot_description"][0] == first["/tf_static"][0] == first["/state"][0] == start
        assert {tf.child_frame_id for tf in first["/tf_static"][1].transforms} == static
        assert first["/robot_description"][1].data == messages["/robot_description"][0][1].data


@pytest.mark.episode
def test_the_state_and_the_truth_cans_are_topics(run):
    scenario, metrics, messages = run.scenario, run.metrics, run.messages
    states = [msg.data for _, msg in messages["/state"]]
    names = [name for _, name in metrics["transitions"]]
    assert [s for i, s in enumerate(states) if i == 0 or s != states[i - 1]][: len(names)] == names[: len(states)]
    cans = [msg for _, msg in messages["/truth/cans"]]
    assert len(cans) > 100 and all(len(m.markers) == scenario.sim.scene.cans.count for m in cans)
    first = cans[0].markers
    assert [m.id for m in first] == list(range(scenario.sim.scene.cans.count))
    low, high = scenario.sim.scene.cans.radius_range
    assert all(2 * low <= m.scale.x == m.scale.y <= 2 * high for m in first)
    # A can stands on its base: its centre half its height above the table it stands on.
    bottoms = [m.pose.position.z - m.scale.z / 2 for m in first]
    assert max(bottoms) - min(bottoms) < 1e-3


@pytest.mark.episode
def test_stamps_are_wall_clock_unless_run_is_asked(run, tmp_path):
    (before, after), messages = run.span, run.messages
    first = min(t for listed in messages.values() for t, _ in listed)
    assert before * 1e9 <= first <= after * 1e9
    run_episode(load_scenario(overrides=["cans.count=1", "time_limit=1"]), tmp_path, stamps="run")
    with AnyReader([tmp_path / BAG]) as reader:
        stamps = [t for _, t, _ in reader.messages()]
    assert min(stamps) == 0 and max(stamps) <= 1.1e9
