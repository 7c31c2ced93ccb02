"""`mobitasc run`'s MCAP log and `--link egm` (the simulated robot in a second process over UDP), end to end."""

import json
from collections import Counter

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from mobitasc import cli
from mobitasc.experiments import episode
from mobitasc.experiments.episode import BAG, run_episode
from mobitasc.experiments.scenario import load_scenario
from mobitasc.io.egm.process import EgmRobotProcess
from mobitasc.io.logs.bag import TOPICS
from mobitasc.io.logs.split_bag import bag_files

ONE_CAN = ["cans.count=1", "time_limit=40"]
SHORT = ["cans.count=1", "time_limit=5"]  # up to the transport: every topic has messages


def _read_back(out, topics=TOPICS) -> tuple[dict, dict]:
    """Messages per topic in the run's bag, read with the mcap reader (decoded) and with rosbags, each file in time order."""
    messages, read = [], []
    for path in bag_files(out / BAG):
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
            listing = [(channel.topic, message.log_time) for _, channel, message, _ in reader.iter_decoded_messages()]
        # Batches of one topic interleave in a file, not in time; a reading captured before a split
        # lands in the next file.
        assert [t for _, t in listing] == sorted(t for _, t in listing)
        messages += listing
    with AnyReader([out / BAG]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == topics
        read = [(connection.topic, t) for connection, t, _ in reader.messages()]
    assert read == messages  # the same messages in the same order
    return dict(Counter(topic for topic, _ in messages)), dict(Counter(topic for topic, _ in read))


def test_a_run_logs_every_topic_and_the_log_reads_back(tmp_path):
    metrics = run_episode(load_scenario(overrides=SHORT), tmp_path)
    counts = metrics["mcap_messages"]
    assert json.loads((tmp_path / "metrics.json").read_text())["mcap_messages"] == counts
    by_mcap, by_rosbags = _read_back(tmp_path)
    assert by_mcap == by_rosbags == counts
    cycles = len(np.genfromtxt(tmp_path / "log.csv", delimiter=",", names=True))
    assert counts["/joint_states"] == cycles  # one per control cycle
    assert abs(counts["/ft"] - cycles) <= 1  # a reading each cycle (none before the first)
    assert abs(counts["/imu"] - metrics["sim_time_s"] * 100) <= 2  # 100 Hz
    # The estimate from the first camera frame on, at the estimator's 100 Hz, with a pose per /tf.
    assert 0.7 * metrics["sim_time_s"] * 100 < counts["/odom"] == counts["/tf"] <= metrics["sim_time_s"] * 100 + 1


def test_the_odometry_carries_the_estimate_and_its_covariance(tmp_path):
    run_episode(load_scenario(overrides=SHORT), tmp_path)
    log = np.genfromtxt(tmp_path / "log.csv", delimiter=",", names=True)
    with AnyReader([tmp_path / BAG]) as reader:
        odometry = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages() if c.topic == "/odom"]
        tf = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages() if c.topic == "/tf"]
    last = odometry[-1]
    t = last.header.stamp.sec + 1e-9 * last.header.stamp.nanosec
    truth = log[np.argmin(np.abs(log["t"] - t))]
    assert np.hypot(last.pose.pose.position.x - truth["base_x"], last.pose.pose.position.y - truth["base_y"]) < 0.01
    cov = np.reshape(last.pose.covariance, (6, 6))
    assert np.all(np.diag(cov)[[0, 1, 5]] > 0) and np.all(np.diag(cov)[[2, 3, 4]] == 0)
    assert [x.child_frame_id for x in tf[-1].transforms] == ["base_link", "tcp_l"]


def test_a_crashed_run_leaves_a_readable_log(tmp_path, monkeypatch):
    decide = episode.PickAndPlace.decide
    calls = []

    def failing(self, feedback, base):
        calls.append(1)
        if len(calls) > 300:
            raise RuntimeError("strategy fault")
        return decide(self, feedback, base)

    monkeypatch.setattr(episode.PickAndPlace, "decide", failing)
    metrics = run_episode(load_scenario(overrides=SHORT), tmp_path)
    assert metrics["outcome"] == "crash: RuntimeError: strategy fault" and metrics["aborted"]
    by_mcap, by_rosbags = _read_back(tmp_path)
    assert by_mcap == by_rosbags == {t: n for t, n in metrics["mcap_messages"].items() if n}
    assert metrics["mcap_messages"]["/joint_states"] == 301


@pytest.fixture(scope="module")
def one_can_both_links(tmp_path_factory):
    runs = {}
    for link in ("inproc", "egm"):
        out = tmp_path_factory.mktemp(link)
        runs[link] = run_episode(load_scenario(overrides=ONE_CAN), out, link=link), out
    return runs


def test_the_egm_link_places_the_can_as_the_in_process_run_does(one_can_both_links):
    (inproc, _), (egm, out) = one_can_both_links["inproc"], one_can_both_links["egm"]
    # The same seed: the same states in the same order and the same cans placed (judged alike on the
    # truth the robot process handed back); real-time scheduling only moves numbers a little.
    assert egm["link"] == "egm" and not egm["aborted"]
    assert egm["outcome"] == inproc["outcome"] and egm["cans_placed"] == inproc["cans_placed"]
    assert [name for _, name in egm["transitions"]] == [name for _, name in inproc["transitions"]]
    assert abs(egm["sim_time_s"] - inproc["sim_time_s"]) < 2.0
    for ours, theirs in zip(egm["cans"], inproc["cans"], strict=True):
        assert abs(ours["placement_error_mm"] - theirs["placement_error_mm"]) < 5.0
    # The robot side ran its session to the stop and handed back its truth; the link carried every cycle.
    link, server = egm["egm"]["link"], egm["egm"]["server"]
    assert server["ended_by"] == "stop_event" and egm["egm"]["robot_exitcode"] == 0
    # A loaded machine delays a few side-channel records past their cycle (counted, not lost).
    # Every robot message reached the controller but those still in flight when it stopped.
    assert 0 <= server["cycles"] - link["egm_accepted"] <= 2 and link["side_missing"] < 0.01 * server["cycles"]
    # The controller takes only the newest robot message when it falls behind: a few per cent on an
    # idle machine, up to about a tenth with other work on both cores.
    assert link["egm_superseded"] < 0.2 * server["cycles"]
    log = np.genfromtxt(out / "log.csv", delimiter=",", names=True)
    assert not np.isnan(log["true_fz"]).any()  # every cycle the controller saw has its truth
    by_mcap, by_rosbags = _read_back(out)
    assert by_mcap == by_rosbags == egm["mcap_messages"]


def test_a_dead_robot_process_ends_the_run_with_what_it_has(tmp_path, monkeypatch, capsys):
    exchange = EgmRobotProcess.exchange
    killed = []

    def killing(self, command):
        # ">=": a loaded controller takes only the newest message, so the count can step over 250.
        if self.link.stats.egm_accepted >= 250 and not killed:  # a second into the session
            self.process.kill()
            killed.append(self.link.stats.egm_accepted)
        return exchange(self, command)

    monkeypatch.setattr(EgmRobotProcess, "exchange", killing)
    rc = cli.main(["run", "--link", "egm", "--set", "cans.count=1", "--set", "time_limit=40", "--out", str(tmp_path)])
    assert rc == 1
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["aborted"] and metrics["outcome"].startswith("link lost: no fresh EgmRobot")
    assert "the robot process exited with code -9" in metrics["outcome"]
    assert metrics["cans_placed"] is None and not metrics["success"]  # no truth came back
    assert 0.9 < metrics["sim_time_s"] < 1.5  # where the controller's feedback stopped
    by_mcap, by_rosbags = _read_back(tmp_path)
    assert by_mcap == by_rosbags == {t: n for t, n in metrics["mcap_messages"].items() if n}
    assert "placed ? of 1 cans; outcome: link lost" in capsys.readouterr().out


def test_the_egm_link_needs_a_period_of_whole_4_ms(capsys):
    assert cli.main(["run", "--link", "egm", "--set", "sim.control_period=0.006"]) == 2
    assert "sim.control_period = 0.006 s: the EGM link needs a whole multiple of 0.004 s" in capsys.readouterr().err


def test_the_control_row_kernel_writes_the_columns_as_numpy_does():
    rng = np.random.default_rng(3)
    force, yd_dot, chi_u_dot = rng.standard_normal(3), rng.standard_normal(6), rng.standard_normal(3)
    expected = np.empty(len(episode.CONTROL_COLUMNS))
    expected[:4] = 1.25, 4, 7, 2
    expected[4:7], expected[7:10], expected[10:12] = force, yd_dot[:3], chi_u_dot[:2]
    row = np.full(len(episode.CONTROL_COLUMNS), np.nan)
    episode._control_row(row, 1.25, 4, 7, 2, force, yd_dot, chi_u_dot)
    assert np.array_equal(row, expected)
