"""The MCAP run log reads back with the mcap reader and with rosbags: counts and values."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as Rosbag2Reader

from mobitasc.io.logs.bag import TOPICS, McapLogWriter
from mobitasc.io.logs.split_bag import bag_files

NAMES = ["joint_1_l", "joint_2_l", "joint_7_l", "joint_3_l", "joint_4_l", "joint_5_l", "joint_6_l"]
COUNTS = {
    "/joint_states": 50,
    "/imu": 40,
    "/odom": 7,
    "/ft": 33,
    "/tf": 11,
    "/tf_static": 1,
    "/robot_description": 1,
    "/state": 3,
    "/truth/base_pose": 5,
    "/truth/wrench": 6,
    "/truth/cans": 4,
    "/wheel": 10,
    "/camera": 3,
}
URDF = '<robot name="r"><link name="world"/></robot>'
STATES = ["return", "pick_approach", "done"]


def _quat_z(psi: float) -> np.ndarray:
    return np.array([0.0, 0.0, np.sin(psi / 2), np.cos(psi / 2)])


def _write_log(path: Path, time_offset: float = 0.0) -> dict:
    """Write COUNTS messages per topic; return what was written, for comparison."""
    rng = np.random.default_rng(7)
    written = {topic: [] for topic in TOPICS}
    with McapLogWriter(path, time_offset=time_offset) as log:
        for k in range(max(COUNTS.values())):
            t = 0.004 * k
            if k < COUNTS["/joint_states"]:
                q, qd = rng.normal(size=7), rng.normal(size=7)
                log.write_joint_state(t, NAMES, q, qd)
                written["/joint_states"].append((t, q, qd))
            if k < COUNTS["/imu"]:
                w, a = rng.normal(size=3), rng.normal(size=3)
                log.write_imu(t, w, a, angular_velocity_covariance=np.eye(3) * 1e-4)
                written["/imu"].append((t, w, a))
            if k < COUNTS["/odom"]:
                pose, cov = rng.normal(size=3), np.diag([0.01, 0.02, 0.003])
                twist = rng.normal(size=3)
                log.write_planar_odometry(t, pose, cov, twist, np.eye(3) * 0.5)
                written["/odom"].append((t, pose, cov, twist))
            if k < COUNTS["/ft"]:
                wrench = rng.normal(size=6)
                log.write_wrench(t, wrench)
                written["/ft"].append((t, wrench))
            if k == 0:
                log.write_string(t, URDF, topic="/robot_description")
                log.write_tf(t, [("world", "base_link", [0.0, 0.0, -0.5], [0.0, 0.0, 0.0, 1.0])], static=True)
                written["/robot_description"].append((t,))
                written["/tf_static"].append((t,))
            if k < COUNTS["/state"]:
                log.write_string(t, STATES[k], topic="/state")
                written["/state"].append((t, STATES[k]))
            if k < COUNTS["/truth/base_pose"]:
                position, psi = rng.normal(size=3), rng.uniform(-3, 3)
                log.write_pose(t, position, _quat_z(psi), "odom", topic="/truth/base_pose")
                written["/truth/base_pose"].append((t, position, _quat_z(psi)))
            if k < COUNTS["/truth/wrench"]:
                wrench = rng.normal(size=6)
                log.write_wrench(t, wrench, "plate", topic="/truth/wrench")
                written["/truth/wrench"].append((t, wrench))
            if k < COUNTS["/truth/cans"]:
                centres, radii = rng.normal(size=(2, 3)), rng.uniform(0.02, 0.05, size=2)
                cylinders = [(i, centres[i], _quat_z(0.1 * i), radii[i], 0.1) for i in range(2)]
                log.write_cylinders(t, cylinders, "world", topic="/truth/cans", ns="cans", color=(1, 0, 0, 1))
                written["/truth/cans"].append((t, centres, radii))
            if k < COUNTS["/wheel"]:  # logged at capture here; on arrival: the test below
                twist = rng.normal(size=3)
                log.write_wheel(t, twist)
                written["/wheel"].append((t, twist))
            if k < COUNTS["/camera"]:
                pose = rng.normal(size=3)
                log.write_camera(t, pose)
                written["/camera"].append((t, pose))
            if k < COUNTS["/tf"]:
                psi = rng.uniform(-3, 3)
                tr = rng.normal(size=3)
                log.write_tf(
                    t, [("world", "base_link", tr, _quat_z(psi)), ("base_link", "plate", [0.1, 0, 0.3], [0, 0, 0, 1])]
                )
                written["/tf"].append((t, tr, _quat_z(psi)))
    assert log.counts == COUNTS
    return written


def _check_values(topic: str, msg, expected, offset_ns: int = 0) -> None:
    t = expected[0]
    if topic in ("/robot_description", "/state"):  # std_msgs/String has no header
        assert msg.data == (URDF if topic == "/robot_description" else expected[1])
        return
    holder = msg.transforms[0] if topic.startswith("/tf") else msg.markers[0] if topic == "/truth/cans" else msg
    stamp = holder.header.stamp
    assert stamp.sec * 1_000_000_000 + stamp.nanosec == offset_ns + round(t * 1e9)
    if topic == "/tf_static":
        assert (holder.header.frame_id, holder.child_frame_id, holder.transform.translation.z) == (
            "world",
            "base_link",
            -0.5,
        )
    elif topic == "/truth/base_pose":
        p, o = msg.pose.position, msg.pose.orientation
        assert msg.header.frame_id == "odom" and [p.x, p.y, p.z] == list(expected[1])
        assert [o.x, o.y, o.z, o.w] == list(expected[2])
    elif topic == "/truth/cans":
        assert [(m.ns, m.id, m.type, m.header.frame_id) for m in msg.markers] == [
            ("cans", i, 3, "world") for i in range(2)
        ]
        for marker, centre, radius in zip(msg.markers, expected[1], expected[2], strict=True):
            assert [marker.pose.position.x, marker.pose.position.y, marker.pose.position.z] == list(centre)
            assert (marker.scale.x, marker.scale.y, marker.scale.z) == (2 * radius, 2 * radius, 0.1)
            assert (marker.color.r, marker.color.a) == (1.0, 1.0)
    elif topic == "/joint_states":
        assert list(msg.name) == NAMES
        assert np.array_equal(msg.position, expected[1]) and np.array_equal(msg.velocity, expected[2])
        assert len(msg.effort) == 0
    elif topic == "/imu":
        w, a = expected[1], expected[2]
        assert [msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z] == list(w)
        assert [msg.linear_acceleration.x, msg.linear_acceleration.y, msg.linear_acceleration.z] == list(a)
        assert msg.header.frame_id == "imu_link"
        assert msg.orientation_covariance[0] == -1.0  # no orientation, by the ROS convention
        assert np.allclose(np.reshape(msg.angular_velocity_covariance, (3, 3)), np.eye(3) * 1e-4)
    elif topic == "/odom":
        pose, cov, twist = expected[1], expected[2], expected[3]
        p, o = msg.pose.pose.position, msg.pose.pose.orientation
        assert (p.x, p.y, p.z) == (pose[0], pose[1], 0.0)
        assert 2 * np.arctan2(o.z, o.w) == pytest.approx(pose[2])
        full = np.reshape(msg.pose.covariance, (6, 6))
        assert np.array_equal(full[np.ix_([0, 1, 5], [0, 1, 5])], cov)
        assert msg.twist.twist.linear.x == twist[0] and msg.twist.twist.angular.z == twist[2]
        assert (msg.header.frame_id, msg.child_frame_id) == ("world", "base_link")
    elif topic == "/wheel":
        v = msg.twist
        assert [v.linear.x, v.linear.y, v.angular.z] == list(expected[1]) and msg.header.frame_id == "base_link"
    elif topic == "/camera":
        p, o = msg.pose.position, msg.pose.orientation
        assert [p.x, p.y] == list(expected[1][:2]) and msg.header.frame_id == "world"
        assert [o.x, o.y, o.z, o.w] == list(_quat_z(expected[1][2]))
    elif topic in ("/ft", "/truth/wrench"):
        assert msg.header.frame_id == "plate"
        w = msg.wrench
        assert [w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z] == list(expected[1])
    else:
        assert len(msg.transforms) == 2
        tf = msg.transforms[0]
        assert (tf.header.frame_id, tf.child_frame_id) == ("world", "base_link")
        tr, rot = tf.transform.translation, tf.transform.rotation
        assert [tr.x, tr.y, tr.z] == list(expected[1])
        assert [rot.x, rot.y, rot.z, rot.w] == list(expected[2])
        assert msg.transforms[1].child_frame_id == "plate"


def test_reads_back_with_mcap(tmp_path):
    written = _write_log(tmp_path / "run")
    (mcap_file,) = bag_files(tmp_path / "run")  # 0.2 s of messages: one split
    seen = {topic: [] for topic in TOPICS}
    with open(mcap_file, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary_counts = reader.get_summary().statistics.channel_message_counts
        channels = reader.get_summary().channels
        assert {channels[cid].topic: n for cid, n in summary_counts.items()} == COUNTS
        for schema, channel, _, msg in reader.iter_decoded_messages():
            assert channel.message_encoding == "cdr" and schema.name == TOPICS[channel.topic]
            seen[channel.topic].append(msg)
    assert {t: len(v) for t, v in seen.items()} == COUNTS
    for topic, msgs in seen.items():
        for msg, expected in zip(msgs, written[topic], strict=True):
            _check_values(topic, msg, expected)


def test_cdr_bytes_match_the_mcap_ros2_encoder(tmp_path):
    """The CDR bytes in the bag (rosbags' serializer) are byte for byte what mcap_ros2's generic encoder makes."""
    _write_log(tmp_path / "run")
    encoders = {}
    checked = Counter()
    with open(bag_files(tmp_path / "run")[0], "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages():
            if schema.id not in encoders:
                encoders[schema.id] = serialize_dynamic(schema.name, schema.data.decode())[schema.name]
            assert encoders[schema.id](msg) == message.data, channel.topic
            checked[channel.topic] += 1
    assert dict(checked) == COUNTS


def test_reads_back_with_rosbags_as_a_rosbag2_directory(tmp_path):
    written = _write_log(tmp_path / "run", time_offset=1_700_000_000.0)
    with AnyReader([tmp_path / "run"]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == TOPICS
        assert {c.topic: c.msgcount for c in reader.connections} == COUNTS
        seen = {topic: [] for topic in TOPICS}
        for connection, timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            seen[connection.topic].append((timestamp, msg))
    assert {t: len(v) for t, v in seen.items()} == COUNTS
    for topic, msgs in seen.items():
        for (timestamp, msg), expected in zip(msgs, written[topic], strict=True):
            # The offset in whole ns, then the run clock's ns: the offset does not round the run's times.
            assert timestamp == 1_700_000_000 * 1_000_000_000 + round(expected[0] * 1e9)
            _check_values(topic, msg, expected, offset_ns=1_700_000_000 * 1_000_000_000)


def test_bare_mcap_file_reads_with_rosbags(tmp_path):
    _write_log(tmp_path / "run")
    with Rosbag2Reader(tmp_path / "run" / "run_0.mcap") as reader:
        counts = Counter(c.topic for c, _, _ in reader.messages())
    assert dict(counts) == COUNTS


def test_failing_run_keeps_its_log(tmp_path):
    with pytest.raises(RuntimeError, match="controller fault"):
        with McapLogWriter(tmp_path / "run") as log:
            for k in range(5):
                log.write_wrench(0.004 * k, np.zeros(6))
            raise RuntimeError("controller fault")
    with AnyReader([tmp_path / "run"]) as reader:
        assert sum(1 for _ in reader.messages()) == 5


def test_bad_input_is_named(tmp_path):
    with McapLogWriter(tmp_path / "run") as log:
        with pytest.raises(ValueError, match=r"JointState.position must have shape \(7,\)"):
            log.write_joint_state(0.0, NAMES, np.zeros(6))
        with pytest.raises(ValueError, match=r"WrenchStamped.wrench must have shape \(6,\)"):
            log.write_wrench(0.0, [np.nan] * 5)
        with pytest.raises(ValueError, match="unit quaternion"):
            log.write_tf(0.0, [("world", "base", [0, 0, 0], [0, 0, 0, 2])])
        with pytest.raises(ValueError, match="must be >= 0 for a ROS stamp"):
            log.write_wrench(-1.0, np.zeros(6))
        with pytest.raises(ValueError, match=r"planar pose covariance must have shape \(3, 3\)"):
            log.write_planar_odometry(0.0, [0, 0, 0], np.eye(2))
        assert log.counts == dict.fromkeys(TOPICS, 0)
    with pytest.raises(FileExistsError, match="not empty"):
        McapLogWriter(tmp_path / "run")


def test_the_base_sensors_are_stamped_when_captured_and_logged_when_received(tmp_path):
    offset_ns = 1_700_000_000 * 1_000_000_000
    with McapLogWriter(tmp_path / "run", time_offset=1_700_000_000.0) as log:
        log.write_imu(1.0, (0.0, 0.0, 0.1), (0.2, 0.3, 9.81), received=1.002)
        log.write_wheel(1.0, (0.1, -0.2, 0.3), received=1.01)
        log.write_camera(1.0, (0.5, 0.6, 0.7), received=1.2)
    received = {"/imu": 1.002, "/wheel": 1.01, "/camera": 1.2}
    with AnyReader([tmp_path / "run"]) as reader:
        seen = {}
        for connection, timestamp, raw in reader.messages():
            msg = reader.deserialize(raw, connection.msgtype)
            seen[connection.topic] = msg
            assert timestamp == offset_ns + round(received[connection.topic] * 1e9)  # logged on arrival
            assert msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec == offset_ns + 1_000_000_000
    twist = seen["/wheel"].twist
    assert [twist.linear.x, twist.linear.y, twist.angular.z] == [0.1, -0.2, 0.3]
    assert seen["/wheel"].header.frame_id == "base_link" and seen["/camera"].header.frame_id == "world"
    pose = seen["/camera"].pose
    assert [pose.position.x, pose.position.y] == [0.5, 0.6]
    assert [pose.orientation.z, pose.orientation.w] == list(_quat_z(0.7)[2:])
