"""The bag is a series of closed MCAP files: a writer killed at any instant leaves one the readers open."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import textwrap
import threading

import numpy as np
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from mobitasc.io.logs import split_bag
from mobitasc.io.logs.bag import LATCHED, TOPICS, McapLogWriter
from mobitasc.io.logs.split_bag import bag_files


def _mcap_messages(bag) -> list[tuple[str, int, object]]:
    """(topic, log time, decoded message) of every closed file, checksums checked, each file in time order."""
    messages = []
    for path in bag_files(bag):
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
            listed = [(c.topic, m.log_time, msg) for _, c, m, msg in reader.iter_decoded_messages()]
        assert [t for _, t, _ in listed] == sorted(t for _, t, _ in listed)
        messages += listed
    return messages


def _rosbags_messages(bag) -> list[tuple[str, int, object]]:
    with AnyReader([bag]) as reader:
        return [(c.topic, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in reader.messages()]


def test_a_long_log_is_split_into_closed_files_that_read_back_as_one_bag(tmp_path):
    with McapLogWriter(tmp_path / "run", split_seconds=2.0) as log:
        for k in range(2500):  # 10 s at 4 ms
            log.write_wrench(0.004 * k, np.full(6, float(k)))
    files = bag_files(tmp_path / "run")
    assert [p.name for p in files] == [f"run_{i}.mcap" for i in range(5)]
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == sorted(["metadata.yaml", *(p.name for p in files)])
    for messages in (_mcap_messages(tmp_path / "run"), _rosbags_messages(tmp_path / "run")):
        assert [m.wrench.force.x for _, _, m in messages] == [float(k) for k in range(2500)]
        assert [t for _, t, _ in messages] == [round(0.004 * k * 1e9) for k in range(2500)]
    info = yaml.safe_load((tmp_path / "run" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == 2500 and [f["message_count"] for f in info["files"]] == [500] * 5
    assert info["duration"]["nanoseconds"] == round(0.004 * 2499 * 1e9)


def test_a_bag_with_no_message_opens_empty(tmp_path):
    McapLogWriter(tmp_path / "run").close()
    assert bag_files(tmp_path / "run") == []
    assert _rosbags_messages(tmp_path / "run") == []


_KILLED_WRITER = textwrap.dedent(
    """
    import os, signal, sys, time
    from mobitasc.io.logs.bag import McapLogWriter
    log = McapLogWriter(sys.argv[1], split_seconds=1.0)
    for k in range(int(sys.argv[2])):
        log.write_wrench(0.01 * k, [float(k)] * 6)
    time.sleep(0.5)  # a run logs in real time: the closes handed over by then have ended
    os.kill(os.getpid(), signal.SIGKILL)  # mid-file: no close, no exit handler
    """
)


def test_a_killed_writer_leaves_every_closed_file_readable(tmp_path):
    bag = tmp_path / "run"
    done = subprocess.run([sys.executable, "-c", _KILLED_WRITER, str(bag), "350"], env=os.environ, check=False)
    assert done.returncode == -signal.SIGKILL
    # 3.5 s of messages at 1 s per file: three closed files of 100, the fourth open when killed.
    assert [p.name for p in bag_files(bag)] == ["run_0.mcap", "run_1.mcap", "run_2.mcap"]
    assert (bag / "run_3").is_dir() and not (bag / "run_3.mcap").exists()
    for messages in (_mcap_messages(bag), _rosbags_messages(bag)):
        assert [m.wrench.force.x for _, _, m in messages] == [float(k) for k in range(300)]


def test_a_split_closing_does_not_hold_up_the_writes_after_it(tmp_path, monkeypatch):
    # The closer's fsync waits until the writes after the split are done: were the close in the
    # writer's thread, it would wait for writes that cannot come, and fail.
    writes_done = threading.Event()
    fsync = os.fsync

    def slow_fsync(fd):
        assert writes_done.wait(10.0), "a write waited for the close"
        fsync(fd)

    monkeypatch.setattr(split_bag.os, "fsync", slow_fsync)
    log = McapLogWriter(tmp_path / "run", split_seconds=1.0)
    for k in range(250):  # 2.5 s: two splits handed to the closer while it is held
        log.write_wrench(0.01 * k, [float(k)] * 6)
    writes_done.set()
    log.close()
    assert [p.name for p in bag_files(tmp_path / "run")] == ["run_0.mcap", "run_1.mcap", "run_2.mcap"]
    for messages in (_mcap_messages(tmp_path / "run"), _rosbags_messages(tmp_path / "run")):
        assert [m.wrench.force.x for _, _, m in messages] == [float(k) for k in range(250)]


def test_non_finite_readings_are_written_as_they_are_and_counted(tmp_path):
    with McapLogWriter(tmp_path / "run") as log:
        log.write_wrench(0.0, [math.nan, 1, 2, 3, 4, 5])
        log.write_wrench(0.004, [0, 1, 2, 3, 4, 5])
        log.write_imu(0.004, (0, 0, math.inf), (0, 0, 0))
        log.write_joint_state(0.004, ["a", "b"], [0.1, -math.inf])
        log.write_planar_odometry(0.004, (0, 0, math.nan), np.eye(3))
        log.write_tf(0.004, [("world", "base_link", (0, 0, 0), (0, 0, 0, 1))])
        log.write_tf(0.004, [("world", "base_link", (0, math.nan, 0), (0, 0, 0, 1))])
    written = {"/joint_states": 1, "/imu": 1, "/odom": 1, "/ft": 2, "/tf": 2}
    assert log.non_finite == {topic: int(topic in written) for topic in TOPICS}
    assert log.counts == {topic: written.get(topic, 0) for topic in TOPICS}
    for messages in (_mcap_messages(tmp_path / "run"), _rosbags_messages(tmp_path / "run")):
        by_topic = {}
        for topic, _, message in messages:
            by_topic.setdefault(topic, []).append(message)
        assert math.isnan(by_topic["/ft"][0].wrench.force.x) and by_topic["/ft"][1].wrench.force.x == 0
        assert by_topic["/imu"][0].angular_velocity.z == math.inf
        assert list(by_topic["/joint_states"][0].position) == [0.1, -math.inf]
        assert math.isnan(by_topic["/odom"][0].pose.pose.orientation.z)


def test_each_file_starts_with_the_latched_topics_and_opens_alone(tmp_path):
    """/tf_static, /robot_description and /state: their latest message again at each file's start, latched QoS."""
    with McapLogWriter(tmp_path / "run", split_seconds=1.0) as log:
        log.write_string(0.0, "<robot/>", topic="/robot_description")
        log.write_tf(0.0, [("world", "odom", (0, 0, -0.5), (0, 0, 0, 1))], static=True)
        for k in range(1000):  # 4 s at 4 ms: four files
            if k % 300 == 0:
                log.write_string(0.004 * k, f"state {k}", topic="/state")
            log.write_wrench(0.004 * k, np.full(6, float(k)))
    files = bag_files(tmp_path / "run")
    assert len(files) == 4 and log.counts["/tf_static"] == log.counts["/robot_description"] == 4
    states = []
    for path in files:
        with open(path, "rb") as f:  # each file alone
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            first = {}
            for _, channel, message, decoded in reader.iter_decoded_messages():
                first.setdefault(channel.topic, (message.log_time, decoded))
            start = min(t for t, _ in first.values())
        assert first["/robot_description"] == (start, first["/robot_description"][1])
        assert first["/robot_description"][1].data == "<robot/>"
        assert first["/tf_static"][0] == start and first["/tf_static"][1].transforms[0].child_frame_id == "odom"
        states.append(first["/state"][1].data)
    assert states == ["state 0", "state 0", "state 300", "state 600"]  # in force at 0, 1, 2, 3 s
    with AnyReader([tmp_path / "run"]) as reader:
        qos = {c.topic: c.ext.offered_qos_profiles for c in reader.connections}
    assert all(profile.durability.name == "TRANSIENT_LOCAL" for topic in LATCHED for profile in qos[topic])
    assert qos["/ft"] == []


def test_a_camera_yaw_that_is_not_finite_is_written_as_nan_and_counted(tmp_path):
    with McapLogWriter(tmp_path / "run") as log:
        log.write_camera(0.004, (0.0, 0.0, math.inf), received=0.2)  # sin(inf) has no value: a NaN quaternion
        log.write_wheel(0.004, (0.0, 0.0, 0.0), received=0.014)
    assert log.non_finite["/camera"] == 1 and log.non_finite["/wheel"] == 0
    for messages in (_mcap_messages(tmp_path / "run"), _rosbags_messages(tmp_path / "run")):
        (camera,) = [message for topic, _, message in messages if topic == "/camera"]
        assert math.isnan(camera.pose.orientation.z)
