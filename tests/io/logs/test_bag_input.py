"""Sensor readings from ROS 2 bags written here with rosbags: every accepted message type, and the errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from mobitasc.cli import main as mobitasc
from mobitasc.errors import LogFormatError
from mobitasc.estimation import EstimatorConfig
from mobitasc.estimation.offline import estimate_log
from mobitasc.estimation.synthetic import simulate
from mobitasc.interface import Measurement
from mobitasc.io.logs.bag_input import BagTopics, read_bag
from mobitasc.io.logs.sensor_log import read_log, write_sensor_log

TYPES = get_typestore(Stores.ROS2_HUMBLE)
T = TYPES.types
TOPIC = {"imu": "/imu", "wheel": "/wheel", "camera": "/camera"}


def _header(ns: int, frame: str):
    return T["std_msgs/msg/Header"](T["builtin_interfaces/msg/Time"](*divmod(ns, 1_000_000_000)), frame)


def _message(msgtype: str, ns: int, values):
    a, b, c = (float(v) for v in values)
    vector, header = T["geometry_msgs/msg/Vector3"], _header(ns, "base_link")
    zeros3, zeros6 = np.zeros(9), np.zeros(36)
    twist = T["geometry_msgs/msg/Twist"](vector(a, b, 0.0), vector(0.0, 0.0, c))
    pose = T["geometry_msgs/msg/Pose"](
        T["geometry_msgs/msg/Point"](a, b, 0.0),
        T["geometry_msgs/msg/Quaternion"](0.0, 0.0, math.sin(c / 2), math.cos(c / 2)),
    )
    if msgtype == "sensor_msgs/msg/Imu":
        orientation = T["geometry_msgs/msg/Quaternion"](0.0, 0.0, 0.0, 1.0)
        return T[msgtype](header, orientation, zeros3, vector(0.0, 0.0, c), zeros3, vector(a, b, 9.81), zeros3)
    if msgtype == "nav_msgs/msg/Odometry":
        unknown_pose = T["geometry_msgs/msg/PoseWithCovariance"](
            T["geometry_msgs/msg/Pose"](
                T["geometry_msgs/msg/Point"](5.0, 5.0, 0.0), T["geometry_msgs/msg/Quaternion"](0, 0, 0, 1)
            ),
            zeros6,
        )
        return T[msgtype](header, "base_link", unknown_pose, T["geometry_msgs/msg/TwistWithCovariance"](twist, zeros6))
    if msgtype == "geometry_msgs/msg/TwistStamped":
        return T[msgtype](header, twist)
    if msgtype == "geometry_msgs/msg/PoseStamped":
        return T[msgtype](_header(ns, "world"), pose)
    return T[msgtype](_header(ns, "world"), T["geometry_msgs/msg/PoseWithCovariance"](pose, zeros6))


def _write_bag(path, measurements, types: dict, topics: dict = TOPIC) -> list[Measurement]:
    """A bag of the measurements (stamped at capture, logged at arrival, in ns); the measurements it holds."""
    held = []
    with Writer(path, version=8, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {s: writer.add_connection(topics[s], types[s], typestore=TYPES) for s in types}
        for m in measurements:
            capture, arrival = round(m.t_capture * 1e9), round(m.t_arrival * 1e9)
            message = _message(types[m.sensor], capture, m.values)
            writer.write(connections[m.sensor], arrival, TYPES.serialize_cdr(message, types[m.sensor]))
            held.append(Measurement(m.sensor, capture / 1e9, arrival / 1e9, np.array(m.values, dtype=float)))
    held.sort(key=lambda m: (m.t_arrival, m.t_capture, ("imu", "wheel", "camera").index(m.sensor)))
    return held


@pytest.fixture(scope="module")
def log():
    return simulate(EstimatorConfig(), 2.0, np.random.default_rng(5)).measurements


@pytest.mark.parametrize(
    "wheel, camera",
    [
        ("nav_msgs/msg/Odometry", "geometry_msgs/msg/PoseStamped"),
        ("geometry_msgs/msg/TwistStamped", "geometry_msgs/msg/PoseWithCovarianceStamped"),
    ],
)
def test_each_accepted_type_reads_as_the_measurements_written(tmp_path, log, wheel, camera):
    types = {"imu": "sensor_msgs/msg/Imu", "wheel": wheel, "camera": camera}
    held = _write_bag(tmp_path / "bag", log, types)
    read = read_bag(tmp_path / "bag")
    assert [(m.sensor, m.t_capture, m.t_arrival) for m in read] == [(m.sensor, m.t_capture, m.t_arrival) for m in held]
    assert {m.sensor for m in read} == {"imu", "wheel", "camera"}
    for got, want in zip(read, held):
        # the camera's yaw comes back through its quaternion
        np.testing.assert_allclose(got.values, want.values, rtol=0, atol=1e-14 if got.sensor == "camera" else 0)


def test_a_bag_estimates_as_its_sensor_log_does(tmp_path, log):
    """`mobitasc estimate BAG` (a directory, and its .mcap file alone) writes what the CSV of the same readings gives."""
    types = {"imu": "sensor_msgs/msg/Imu", "wheel": "nav_msgs/msg/Odometry", "camera": "geometry_msgs/msg/PoseStamped"}
    held = _write_bag(tmp_path / "bag", log, types)
    write_sensor_log(tmp_path / "log.csv", held)
    expected = np.array(estimate_log(read_log(tmp_path / "log.csv")))
    for source in (tmp_path / "bag", tmp_path / "bag" / "bag.mcap"):
        out = tmp_path / f"{source.name}.csv"
        assert mobitasc(["estimate", str(source), "--out", str(out)]) == 0
        rows = np.genfromtxt(out, delimiter=",", skip_header=1)
        assert rows.shape == expected.shape == (sum(m.sensor == "imu" for m in held), 10)
        np.testing.assert_allclose(rows, expected, rtol=0, atol=1e-12)


def test_topics_are_chosen_by_flags(tmp_path, log, capsys):
    types = {"imu": "sensor_msgs/msg/Imu", "wheel": "geometry_msgs/msg/TwistStamped"}
    topics = {"imu": "/base/imu", "wheel": "/base/wheels"}
    held = _write_bag(tmp_path / "bag", [m for m in log if m.sensor != "camera"], types, topics)
    read = read_bag(tmp_path / "bag", BagTopics(imu="/base/imu", wheel="/base/wheels"))
    assert [(m.sensor, m.t_capture) for m in read] == [(m.sensor, m.t_capture) for m in held]
    # the default wheel and camera topics may be absent; the IMU's may not, nor a topic that was named
    with pytest.raises(
        LogFormatError, match=r"no topic '/imu' \(--imu-topic\); topics: /base/imu \(sensor_msgs/msg/Imu\)"
    ):
        read_bag(tmp_path / "bag")
    with pytest.raises(LogFormatError, match=r"no topic '/cam' \(--camera-topic\)"):
        read_bag(tmp_path / "bag", BagTopics(imu="/base/imu", camera="/cam", required=("camera",)))
    out = tmp_path / "est.csv"
    code = mobitasc(
        [
            "estimate",
            str(tmp_path / "bag"),
            "--imu-topic",
            "/base/imu",
            "--camera-topic",
            "/base/wheels",
            "--out",
            str(out),
        ]
    )
    error = capsys.readouterr().err
    assert code == 2 and error.count("\n") == 1
    assert (
        "topic '/base/wheels' (--camera-topic) is geometry_msgs/msg/TwistStamped; "
        "allowed: geometry_msgs/msg/PoseStamped, geometry_msgs/msg/PoseWithCovarianceStamped" in error
    )


def test_what_is_not_a_bag_is_one_line(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap file")
    for source in ("empty", "junk.mcap"):
        assert mobitasc(["estimate", str(tmp_path / source), "--out", str(tmp_path / "est.csv")]) == 2
        error = capsys.readouterr().err
        assert error.count("\n") == 1 and f"bag '{tmp_path / source}': not a readable ROS 2 bag or .mcap file" in error
