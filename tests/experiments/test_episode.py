"""`mobitasc run`'s MCAP log and `--link egm` (the simulated robot in a second process over UDP), end to end."""

import json
import signal
import subprocess
import sys
import time
from collections import Counter

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from mobitasc import cli
from mobitasc.experiments import episode, run_table
from mobitasc.experiments.episode import BAG, run_episode
from mobitasc.experiments.scenario import load_scenario
from mobitasc.io.egm.process import EgmRobotProcess
from mobitasc.io.logs.bag import TOPICS
from mobitasc.io.logs.split_bag import bag_files

ONE_CAN = ["cans.count=1", "time_limit=40"]
SHORT = ["cans.count=1", "time_limit=5"]  # up to the transport: every topic has messages


def _read_back(out) -> tuple[dict, dict]:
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
        assert all(c.msgtype == TOPICS[c.topic] for c in reader.connections)
        read = [(connection.topic, t) for connection, t, _ in reader.messages()]
    assert read == messages  # the same messages in the same order
    return dict(Counter(topic for topic, _ in messages)), dict(Counter(topic for topic, _ in read))


@pytest.mark.episode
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
    # The estimate from the first camera frame on, at the estimator's 100 Hz, its base edges on /tf
    # beside the arm's, also at 100 Hz (from the start).
    assert 0.7 * metrics["sim_time_s"] * 100 < counts["/odom"] <= metrics["sim_time_s"] * 100 + 1
    assert abs(counts["/tf"] - counts["/odom"] - metrics["sim_time_s"] * 100) <= 2


@pytest.mark.episode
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
    base_edges = [m for m in tf if m.transforms[0].child_frame_id == "base_x_link"]
    assert len(base_edges) == len(odometry) and base_edges[-1].transforms[-1].child_frame_id == "base_link"


@pytest.mark.episode
def test_a_crashed_run_leaves_a_readable_log(tmp_path, monkeypatch):
    decide = episode.Skill.decide
    calls = []

    def failing(self, feedback, base):
        calls.append(1)
        if len(calls) > 300:
            raise RuntimeError("strategy fault")
        return decide(self, feedback, base)

    monkeypatch.setattr(episode.Skill, "decide", failing)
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


@pytest.mark.episode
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
    # The truth stays in the robot's process: the controller's topics only.
    assert by_mcap == by_rosbags == {t: n for t, n in egm["mcap_messages"].items() if not t.startswith("/truth/")}


@pytest.mark.episode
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
    assert rc == 3  # the link lost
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


def test_the_control_row_kernel_writes_the_columns_as_its_numpy_definition():
    rng = np.random.default_rng(3)
    force, yd_dot, chi_u_dot = rng.standard_normal(3), rng.standard_normal(6), rng.standard_normal(3)
    q, estimate, sigma = rng.standard_normal(7), rng.standard_normal(3), rng.random(3)
    expected = np.full(len(run_table.CONTROL_COLUMNS), np.nan)
    run_table.control_row(expected, 1.25, 4, 7, 2, force, yd_dot, chi_u_dot, q, estimate, sigma)
    named = dict(zip(run_table.CONTROL_COLUMNS, expected))
    assert [named[c] for c in ("t", "paper_state", "phase", "can")] == [1.25, 4, 7, 2]
    assert [named[c] for c in ("yd_x", "yd_y", "yd_z")] == yd_dot[:3].tolist()
    assert [named[c] for c in run_table.ARM_COLUMNS] == q.tolist()
    assert [named[c] for c in run_table.ESTIMATE_COLUMNS] == [*estimate, *sigma]
    row = np.full(len(run_table.CONTROL_COLUMNS), np.nan)
    run_table.control_row_kernel(row, 1.25, 4, 7, 2, force, yd_dot, chi_u_dot, q, estimate, sigma)
    assert np.array_equal(row, expected)


# --- what a run writes, and where it may not -------------------------------------------------


def _bag_values(out, topic: str) -> list:
    """The decoded messages of one topic in the run's bag (rosbags)."""
    with AnyReader([out / BAG]) as reader:
        return [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages() if c.topic == topic]


@pytest.mark.episode
def test_non_finite_readings_are_logged_and_counted_not_a_crash(tmp_path):
    overrides = SHORT + [
        "faults.non_finite.enabled=true",
        "faults.non_finite.start=1.0",
        "faults.non_finite.magnitude=0.2",
    ]
    rc = cli.main(["run", *(a for o in overrides for a in ("--set", o)), "--out", str(tmp_path)])
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    # A safe hold on the lost F/T readings or the time limit: the task failed (1), nothing crashed.
    assert rc == 1 and not metrics["outcome"].startswith("crash") and not metrics["aborted"]
    by_mcap, by_rosbags = _read_back(tmp_path)
    assert by_mcap == by_rosbags == metrics["mcap_messages"]
    wrenches = _bag_values(tmp_path, "/ft")
    nan_wrenches = sum(
        not np.isfinite(
            [
                w.wrench.force.x,
                w.wrench.force.y,
                w.wrench.force.z,
                w.wrench.torque.x,
                w.wrench.torque.y,
                w.wrench.torque.z,
            ]
        ).all()
        for w in wrenches
    )
    imus = _bag_values(tmp_path, "/imu")
    nan_imus = sum(
        not np.isfinite([m.angular_velocity.z, m.linear_acceleration.x, m.linear_acceleration.y]).all() for m in imus
    )
    # A fifth of the readings of 4 s at 250 Hz (F/T) and 100 Hz (IMU); the counts are what the bag holds.
    assert metrics["mcap_non_finite"]["/ft"] == nan_wrenches > 50
    assert metrics["mcap_non_finite"]["/imu"] == nan_imus > 20


@pytest.mark.episode
def test_killed_run_leaves_a_bag_and_a_log_the_readers_open(tmp_path):
    command = [sys.executable, "-m", "mobitasc.cli", "run", "--set", "cans.count=1", "--set", "time_limit=40"]
    process = subprocess.Popen([*command, "--out", str(tmp_path)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240  # the import and the first cycles' compilation on a loaded machine
        while time.monotonic() < deadline and process.poll() is None:
            if (tmp_path / BAG / "metadata.yaml").exists() and bag_files(tmp_path / BAG):
                break
            time.sleep(0.05)
        process.send_signal(signal.SIGKILL)
    finally:
        process.kill()
        process.wait()
    assert process.returncode == -signal.SIGKILL  # killed mid-run, not ended on its own
    assert not (tmp_path / "metrics.json").exists()  # written at the end only
    by_mcap, by_rosbags = _read_back(tmp_path)
    assert by_mcap == by_rosbags and by_mcap["/joint_states"] >= 400  # a closed file: 2 s of 4 ms cycles
    log = np.genfromtxt(tmp_path / "log.csv", delimiter=",", names=True)
    assert log.dtype.names == run_table.LOG_COLUMNS
    assert len(log) >= by_mcap["/joint_states"]  # a row per cycle as it went, truth joined
    assert np.all(np.diff(log["t"]) > 0) and not np.isnan(log["true_fz"]).any()


def _run_into(out, *options) -> int:
    return cli.main(["run", "--set", "cans.count=1", "--set", "time_limit=1", "--out", str(out), *options])


def _tree(path) -> dict:
    return {str(p.relative_to(path)): p.read_bytes() if p.is_file() else None for p in sorted(path.rglob("*"))}


def test_a_non_empty_output_directory_is_refused_untouched(tmp_path, capsys):
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / BAG).mkdir()
    (tmp_path / BAG / "old.mcap").write_text("also mine")
    before = _tree(tmp_path)
    assert _run_into(tmp_path) == 2
    error = capsys.readouterr().err.strip()
    assert error == (
        f"mobitasc run: output directory {tmp_path}: is not empty (2 entries); "
        "name a new one, or pass --force to replace a run's files in it"
    )
    assert _tree(tmp_path) == before


@pytest.mark.episode
def test_force_replaces_a_runs_files_and_keeps_the_rest(tmp_path, capsys):
    # The time limit, before the can is placed (exit 1); with --video, every file a run can write.
    assert _run_into(tmp_path, "--video") == 1
    first = json.loads((tmp_path / "metrics.json").read_text())
    (tmp_path / "notes.txt").write_text("mine")
    (tmp_path / "metrics.json").write_text("{}")
    assert _run_into(tmp_path, "--force", "--video") == 1
    assert (tmp_path / "notes.txt").read_text() == "mine"
    assert json.loads((tmp_path / "metrics.json").read_text())["cans"] == first["cans"]  # the same seed again
    # What a run writes is all it writes: the list --force replaces is complete.
    assert {p.name for p in tmp_path.iterdir()} == {*episode.OUTPUT_FILES, "notes.txt"}
    by_mcap, _ = _read_back(tmp_path)
    assert by_mcap == first["mcap_messages"]


def test_force_keeps_a_bag_folder_holding_other_files(tmp_path, capsys):
    (tmp_path / BAG).mkdir()
    (tmp_path / BAG / "recorded.mcap").write_text("mine")
    assert _run_into(tmp_path, "--force") == 2
    assert capsys.readouterr().err.strip() == (
        f"mobitasc run: output directory {tmp_path}: rosbag holds files a run does not write; move them or name a new one"
    )
    assert _tree(tmp_path) == {BAG: None, f"{BAG}/recorded.mcap": b"mine"}


def test_out_naming_a_file_is_refused(tmp_path, capsys):
    (tmp_path / "results").write_text("mine")
    assert _run_into(tmp_path / "results") == 2
    assert (
        capsys.readouterr().err.strip()
        == f"mobitasc run: output directory {tmp_path / 'results'}: is a file; name a directory"
    )
    assert (tmp_path / "results").read_text() == "mine"


def test_out_under_a_file_is_refused(tmp_path, capsys):
    (tmp_path / "results").write_text("mine")
    out = tmp_path / "results" / "run1"
    assert _run_into(out) == 2
    assert capsys.readouterr().err.strip() == (
        f"mobitasc run: output directory {out}: is under {tmp_path / 'results'}, a file; name a directory"
    )


def test_out_where_nothing_can_be_written_is_refused(capsys):
    assert _run_into("/proc/mobitasc-run") == 2
    error = capsys.readouterr().err.strip()
    assert (
        error.startswith("mobitasc run: output directory /proc/mobitasc-run: cannot be created (") and "\n" not in error
    )
