"""RunLog's topics from hand-made records: REP-145 /imu, one base pose in /odom and /tf, /state on change."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from rosbags.highlevel import AnyReader

from mobitasc.estimation.filter import BaseState
from mobitasc.interface import Feedback, Measurement
from mobitasc.io.logs.bag import McapLogWriter
from mobitasc.io.logs.run_log import ImuTopic, RunLog
from mobitasc.loop import CycleRecord
from mobitasc.robots import load_arrangement

PERIOD = 0.004


def _record(t: float, phase: str, pose=None) -> CycleRecord:
    state = None
    if pose is not None:
        cov = np.diag(np.arange(1.0, 12.0)) * 1e-4
        state = BaseState(t, np.array(pose[:2]), pose[2], np.array([0.1, 0.0]), 0.2, np.zeros(2), cov, np.zeros(11))
    zeros = np.zeros(3)
    return CycleRecord(t, phase, 0, 0, zeros, np.zeros(6), zeros, zeros, zeros, state, False, "")


def _write(path) -> None:
    robot = load_arrangement()
    imu = ImuTopic(gravity=9.81, angular_velocity_covariance=np.eye(3) * 4e-6)
    with McapLogWriter(path) as writer:
        log = RunLog(writer, robot, imu)
        for k in range(50):
            t = PERIOD * k
            readings = [Measurement("imu", t - 0.002, t, np.array([0.3, -0.1, 0.05]))] if k % 2 else []
            log.feedback(Feedback(time=t, q=np.full(7, 0.01 * k), measurements=readings))
            pose = (0.4 + 0.001 * k, 0.2, 0.01 * k) if k % 5 == 0 else None
            log.cycle(_record(t, "transport" if k < 30 else "approach", pose), None)


def _messages(path) -> dict:
    seen = {}
    with AnyReader([path]) as reader:
        for connection, _, raw in reader.messages():
            seen.setdefault(connection.topic, []).append(reader.deserialize(raw, connection.msgtype))
    return seen


def test_imu_is_rep_145_in_imu_link(tmp_path):
    _write(tmp_path / "bag")
    imus = _messages(tmp_path / "bag")["/imu"]
    assert len(imus) == 25
    for m in imus:
        assert m.header.frame_id == "imu_link"
        a, w = m.linear_acceleration, m.angular_velocity
        assert (a.x, a.y, a.z) == (0.3, -0.1, 9.81) and (w.x, w.y, w.z) == (0.0, 0.0, 0.05)
        assert np.array_equal(np.reshape(m.angular_velocity_covariance, (3, 3)), np.eye(3) * 4e-6)
        assert not np.any(m.linear_acceleration_covariance)  # not given: unknown, the ROS rule
        assert m.orientation_covariance[0] == -1.0


def test_odom_and_the_base_edges_carry_the_same_pose(tmp_path):
    _write(tmp_path / "bag")
    messages = _messages(tmp_path / "bag")
    base = [m for m in messages["/tf"] if m.transforms[0].header.frame_id == "odom"]
    assert len(messages["/odom"]) == len(base) == 10
    for odom, tf in zip(messages["/odom"], base, strict=True):
        assert tf.transforms[0].header.stamp == odom.header.stamp
        assert [(e.header.frame_id, e.child_frame_id) for e in tf.transforms] == [
            ("odom", "base_x_link"),
            ("base_x_link", "base_y_link"),
            ("base_y_link", "base_link"),
        ]
        pose = pin.SE3.Identity()
        for edge in tf.transforms:
            r, p = edge.transform.rotation, edge.transform.translation
            pose = pose * pin.SE3(pin.Quaternion(r.w, r.x, r.y, r.z).matrix(), np.array([p.x, p.y, p.z]))
        position, q = odom.pose.pose.position, odom.pose.pose.orientation
        assert np.allclose(pose.translation, [position.x, position.y, position.z], atol=1e-15)
        assert math.isclose(math.atan2(pose.rotation[1, 0], pose.rotation[0, 0]), 2 * math.atan2(q.z, q.w))
        assert (odom.header.frame_id, odom.child_frame_id) == ("odom", "base_link")


def test_the_state_is_written_when_it_changes_and_the_static_tree_first(tmp_path):
    _write(tmp_path / "bag")
    messages = _messages(tmp_path / "bag")
    assert [m.data for m in messages["/state"]] == ["transport", "approach"]
    (description,) = messages["/robot_description"]
    assert description.data == load_arrangement().urdf
    (static,) = messages["/tf_static"]
    assert ("link_7_l", "tool_l") in [(e.header.frame_id, e.child_frame_id) for e in static.transforms]
    arm = [m for m in messages["/tf"] if m.transforms[0].child_frame_id == "link_1_l"]
    # 50 cycles of 4 ms: the arm's edges once in each 10 ms, at a joint state's stamp
    assert len(arm) == 20 and len(messages["/joint_states"]) == 50
