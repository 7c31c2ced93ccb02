"""Campaigns: the same episodes whatever the schedule (serial, 2 workers, Ray), nothing lost or
repeated across a kill and a resume, failures recorded without stopping the campaign, and the
summary's statistics against independent references."""

import contextlib
import dataclasses
import json
import math
import os
import pathlib
import signal
import statistics
import subprocess
import sys
import time

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from mobitasc import cli
from mobitasc.experiments.campaign import episode_seed, read_records, run_campaign
from mobitasc.experiments.campaign_summary import distribution, summarize, wilson_interval
from mobitasc.experiments.campaign_workers import CampaignError, plain, run_one
from mobitasc.experiments.episode import BAG
from mobitasc.experiments.scenario import load_scenario, save_scenario
from mobitasc.sim.faults import FAULT_KINDS
from tests.experiments import campaign_episodes
from tests.signals import default_sigint

pytestmark = pytest.mark.episode  # campaigns of simulated episodes

TESTS = pathlib.Path(__file__).parents[2]  # the repository root: tests.* import from there
SCENARIO = load_scenario(overrides=["cans.count=2"], seed=3)


def reference(episode, scenario, episodes):
    """The campaign's episodes run one after another in this process, by index."""
    return [
        run_one(episode, dataclasses.replace(scenario, seed=episode_seed(scenario.seed, i)), i) for i in range(episodes)
    ]


def comparable(records):
    """Records as stored in JSON, by index, without the wall times (which differ run to run) and the
    bag's message counts (only a run that writes its directory has a log)."""
    records = json.loads(json.dumps(records))
    return sorted(
        ({k: v for k, v in r.items() if k not in ("wall_s", "mcap_messages", "mcap_non_finite")} for r in records),
        key=lambda r: r["index"],
    )


def stored(out):
    return list(read_records(out / "episodes.jsonl").values())


def test_episode_seeds_are_the_seed_sequence_children():
    children = np.random.SeedSequence(12).spawn(50)
    seeds = [episode_seed(12, i) for i in range(50)]
    assert seeds == [int(c.generate_state(1, np.uint64)[0]) >> 1 for c in children]
    assert len(set(seeds)) == 50 and all(0 <= s < 2**63 for s in seeds)
    assert episode_seed(13, 0) != seeds[0]


def test_serial_and_parallel_campaigns_give_the_same_episodes(tmp_path):
    expected = comparable(reference(campaign_episodes.sim_episode, SCENARIO, 6))
    # The seed really drives the episode: no two records alike, and successes and failures both occur.
    assert len({json.dumps(r["cans"]) for r in expected}) == 6
    assert {r["success"] for r in expected} == {True, False}
    for workers in (1, 2):
        out = tmp_path / f"w{workers}"
        summary = run_campaign(SCENARIO, 6, out, episode=campaign_episodes.sim_episode, workers=workers, progress=False)
        assert comparable(stored(out)) == expected
        assert summary["episodes"] == summary["episodes_run"] == 6
    # Any episode re-runs alone from the saved scenario and its seed (what mobitasc run --seed does).
    record = expected[4]
    again = run_one(campaign_episodes.sim_episode, load_scenario(out / "scenario.yaml", seed=record["seed"]), 4)
    assert comparable([again]) == [record]
    assert isinstance(record["final_q"], list) and len(record["final_q"]) == 7


def test_kill_and_resume_loses_and_repeats_nothing(tmp_path):
    out, episodes = tmp_path / "campaign", 10
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    command = [
        sys.executable,
        "-m",
        "mobitasc.cli",
        "campaign",
        "--episodes",
        str(episodes),
        "--workers",
        "2",
        "--set",
        "cans.count=2",
        "--seed",
        "3",
        "--out",
        str(out),
        "--no-progress",
        "--episode",
        "tests.experiments.campaign_episodes:slow_episode",
    ]
    process = subprocess.Popen(command, env=env, start_new_session=True, stderr=subprocess.PIPE)
    jsonl = out / "episodes.jsonl"
    deadline = time.monotonic() + 60
    while not (jsonl.exists() and jsonl.read_bytes().count(b"\n") >= 3):
        assert process.poll() is None, process.stderr.read().decode()
        assert time.monotonic() < deadline, "the campaign wrote nothing for 60 s"
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGKILL)  # the campaign and its workers, without warning
    process.wait()
    before = jsonl.read_bytes()
    kept = before[: before.rfind(b"\n") + 1]
    assert 3 <= kept.count(b"\n") < episodes
    with open(jsonl, "ab") as handle:  # what a kill in the middle of a write leaves
        handle.write(b'{"index": 9, "seed": 12')

    # The scenario comes from the campaign's folder; an episode function that is not a shipped one
    # runs again only when the command line names it again.
    resume = ["campaign", "--out", str(out), "--resume", "--episodes", str(episodes), "--no-progress"]
    assert cli.main([*resume, "--episode", "tests.experiments.campaign_episodes:slow_episode"]) == 0
    after = jsonl.read_bytes()
    assert after.startswith(kept)
    indices = [json.loads(line)["index"] for line in after.splitlines()]
    assert sorted(indices) == list(range(episodes))
    assert comparable(stored(out)) == comparable(reference(campaign_episodes.sim_episode, SCENARIO, episodes))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episodes"] == episodes
    assert summary["episodes_run"] == episodes - kept.count(b"\n")
    assert summary["episode"] == "tests.experiments.campaign_episodes:slow_episode"
    assert (out / "distributions.png").stat().st_size > 20_000
    # Resuming a finished campaign runs nothing and rewrites the same summary.
    assert (
        run_campaign(SCENARIO, episodes, out, episode=campaign_episodes.slow_episode, resume=True, progress=False)[
            "episodes_run"
        ]
        == 0
    )
    assert jsonl.read_bytes() == after


def test_ctrl_c_stops_the_campaign_without_recording_the_interrupted_episodes(tmp_path):
    out = tmp_path / "campaign"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    command = [
        sys.executable,
        "-m",
        "mobitasc.cli",
        "campaign",
        "--episodes",
        "40",
        "--workers",
        "2",
        "--out",
        str(out),
        "--no-progress",
        "--episode",
        "tests.experiments.campaign_episodes:slow_episode",
    ]
    process = subprocess.Popen(
        command, env=env, start_new_session=True, stderr=subprocess.PIPE, text=True, preexec_fn=default_sigint
    )
    jsonl = out / "episodes.jsonl"
    deadline = time.monotonic() + 60
    while not (jsonl.exists() and jsonl.read_bytes().count(b"\n") >= 2):
        assert process.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    os.killpg(process.pid, signal.SIGINT)  # what Ctrl-C in a terminal sends: the campaign and its workers
    _, stderr = process.communicate(timeout=30)
    assert process.returncode == 130 and "--resume runs the rest" in stderr
    records = read_records(jsonl)
    # Episodes cut short by the interrupt are not there (as failures or otherwise): --resume runs them.
    assert 2 <= len(records) < 40
    assert not any("error" in r for r in records.values())


def test_errors_and_dead_workers_are_recorded_and_the_campaign_goes_on(tmp_path):
    scenario = dataclasses.replace(SCENARIO, seed=1)
    summary = run_campaign(scenario, 8, tmp_path, episode=campaign_episodes.flaky_episode, workers=2, progress=False)
    records = read_records(tmp_path / "episodes.jsonl")
    assert sorted(records) == list(range(8))
    kinds = {i: record["outcome"].split(":")[0] for i, record in records.items()}
    for i, record in records.items():
        expected = {1: "error", 2: "crash"}.get(record["seed"] % 4)
        if expected:
            assert kinds[i] == expected and record["success"] is False
        else:
            assert kinds[i] in ("ok", "fault")
    assert {"error", "crash"} <= set(kinds.values())
    assert "RuntimeError: no grip" in next(r["error"] for r in records.values() if kinds[r["index"]] == "error")
    # The surviving episodes are exactly what they are when run alone.
    healthy = [r for r in records.values() if kinds[r["index"]] in ("ok", "fault")]
    alone = [
        run_one(campaign_episodes.sim_episode, dataclasses.replace(scenario, seed=r["seed"]), r["index"])
        for r in healthy
    ]
    assert comparable(healthy) == comparable(alone)
    assert summary["outcomes"]["crash"] == sum(k == "crash" for k in kinds.values())


def test_ray_backend_gives_the_same_episodes(tmp_path, monkeypatch):
    ray = pytest.importorskip("ray", reason="the ray extra is not installed (pip install 'mobitasc[ray]')")
    assert not ray.is_initialized()
    # Ray's workers are started by its own daemons: they find the test helpers through PYTHONPATH.
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")]))
    summary = run_campaign(
        SCENARIO, 4, tmp_path, episode=campaign_episodes.sim_episode, backend="ray", workers=2, progress=False
    )
    assert comparable(stored(tmp_path)) == comparable(reference(campaign_episodes.sim_episode, SCENARIO, 4))
    assert summary["backend"] == "ray" and summary["episodes_run"] == 4
    assert not ray.is_initialized()  # the local Ray it started is stopped again


def test_wilson_interval_is_the_inverted_score_test():
    grid = np.linspace(0.0, 1.0, 200_001)
    for k, n in ((0, 10), (1, 10), (7, 10), (10, 10), (37, 50), (999, 1000)):
        low, high = wilson_interval(k, n)
        accepted = grid[np.abs(k / n - grid) <= 1.959963984540054 * np.sqrt(grid * (1 - grid) / n)]
        assert low == pytest.approx(accepted.min(), abs=1e-5) and high == pytest.approx(accepted.max(), abs=1e-5)
    assert wilson_interval(0, 10)[1] == pytest.approx(0.2775, abs=1e-4)  # the textbook value
    assert wilson_interval(0, 0) is None


def test_distribution_matches_the_statistics_module():
    values = [3.1, 0.4, 7.7, 2.2, 9.0, 5.5, 1.3, None, float("nan"), 4.8]
    finite = [v for v in values if v is not None and math.isfinite(v)]
    d = distribution(values)
    cuts = statistics.quantiles(finite, n=100, method="inclusive")
    assert d["count"] == 8 and d["mean"] == pytest.approx(statistics.mean(finite))
    assert d["std"] == pytest.approx(statistics.stdev(finite))
    for q in (5, 25, 50, 75, 95, 99):
        assert d[f"p{q}"] == pytest.approx(cuts[q - 1])
    assert (d["min"], d["max"]) == (0.4, 9.0)
    assert distribution([None]) == {"count": 0}


def can(placed, error=None, force=0.5, duration=10.0, failure=None):
    return {
        "placed": placed,
        "placement_error_mm": error,
        "force_rms_error_n": force,
        "peak_force_n": 6.0,
        "duration_s": duration,
        "failure": failure,
    }


def test_summary_fields_and_worst_episodes():
    records = [
        {
            "index": 0,
            "seed": 10,
            "success": True,
            "cans_total": 2,
            "cans_placed": 2,
            "outcome": "ok",
            "cans": [can(True, 1.0, duration=8.0), can(True, 2.0, duration=9.0)],
            "wall_s": 1.0,
        },
        {
            "index": 1,
            "seed": 11,
            "success": True,
            "cans_total": 2,
            "cans_placed": 2,
            "outcome": "ok",
            "cans": [can(True, 6.0, duration=12.0), can(True, 0.5, duration=7.0)],
            "wall_s": 2.0,
        },
        {
            "index": 2,
            "seed": 12,
            "success": False,
            "cans_total": 2,
            "cans_placed": 1,
            "outcome": "timeout",
            "cans": [
                can(True, 3.0, duration=11.0),
                can(False, None, force=None, duration=60.0, failure="state timeout"),
            ],
            "wall_s": 3.0,
        },
        {
            "index": 4,
            "seed": 14,
            "success": False,
            "cans_total": 1,
            "cans_placed": 0,
            "outcome": "ok",
            "cans": [can(False, None, force=0.7, duration=30.0)],
            "wall_s": 2.5,
        },
        {"index": 3, "seed": 13, "success": False, "outcome": "error: ValueError: bad", "error": "...", "wall_s": 0.1},
    ]
    summary = summarize(records, worst=4)
    assert summary["episodes"] == 5 and summary["successes"] == 2 and summary["success_rate"] == 0.4
    assert summary["success_rate_ci95"] == list(wilson_interval(2, 5))
    assert summary["outcomes"] == {"ok": 3, "timeout": 1, "error": 1}
    assert summary["can_failures"] == {"state timeout": 1, "unreported": 1}
    assert (summary["cans_total"], summary["cans_placed"]) == (7, 5)
    # Placement error and time per can over the placed cans only; force error wherever reported.
    assert summary["placement_error_mm"]["count"] == 5 and summary["placement_error_mm"]["max"] == 6.0
    assert summary["time_per_can_s"]["max"] == 12.0
    assert summary["force_rms_error_n"]["count"] == 6
    assert [w["seed"] for w in summary["worst_episodes"]] == [13, 14, 12, 11]
    assert summary["worst_episodes"][3]["max_placement_error_mm"] == 6.0


def test_read_records_drops_only_a_truncated_last_line(tmp_path):
    path = tmp_path / "episodes.jsonl"
    path.write_text('{"index": 0, "seed": 5}\n{"index": 2, "seed": 6}\n{"index": 1, "se')
    assert sorted(read_records(path, repair=True)) == [0, 2]
    assert path.read_text().endswith('"seed": 6}\n')
    path.write_text('{"index": 0, "seed": 5}\nnot json\n{"index": 1, "seed": 6}\n')
    with pytest.raises(CampaignError, match="line 2: not an episode record"):
        read_records(path)
    path.write_text('{"index": 0, "seed": 5}\n{"index": 0, "seed": 5}\n')
    with pytest.raises(CampaignError, match="line 2: episode 0 is recorded twice"):
        read_records(path)


def test_bad_options_are_reported_naming_the_option(tmp_path, capsys):
    def error(*argv):
        assert cli.main(["campaign", "--no-progress", *argv]) == 2
        return capsys.readouterr().err

    assert "episodes: 0 must be an integer >= 1" in error("--episodes", "0", "--out", str(tmp_path / "a"))
    assert "workers: 0 must be" in error("--workers", "0", "--out", str(tmp_path / "a"))
    assert "address: only the ray backend" in error("--address", "auto", "--out", str(tmp_path / "a"))
    assert "episode: cannot import 'nowhere'" in error("--episode", "nowhere:f", "--out", str(tmp_path / "a"))
    assert "cans.colour" in error("--set", "cans.colour=3", "--out", str(tmp_path / "a"))
    assert "resume: name the campaign" in error("--resume")
    slow = ("--episode", "tests.experiments.campaign_episodes:slow_episode")
    assert "logs: the episode function tests.experiments.campaign_episodes:slow_episode takes no out=" in error(
        "--logs", *slow, "--out", str(tmp_path / "a")
    )

    out = tmp_path / "done"
    run_campaign(SCENARIO, 1, out, episode=campaign_episodes.sim_episode, workers=1, progress=False)
    assert "pass --resume" in error("--out", str(out), "--episode", "tests.experiments.campaign_episodes:sim_episode")
    named = ("--episode", "tests.experiments.campaign_episodes:sim_episode")
    changed = error("--out", str(out), "--resume", "--set", "cans.count=1", "--seed", "3", *named)
    assert "resume: sim.scene.cans.count is 1" in changed
    assert "resume: root_seed is 4" in error("--out", str(out), "--resume", "--seed", "4", *named)
    assert "resume: episode is 'tests.experiments.campaign_episodes:slow_episode'" in error(
        "--out", str(out), "--resume", "--episode", "tests.experiments.campaign_episodes:slow_episode"
    )


def test_pick_and_place_campaign_end_to_end(tmp_path, capsys):
    out = tmp_path / "pick"
    argv = [
        "campaign",
        "--episodes",
        "3",
        "--workers",
        "2",
        "--set",
        "cans.count=1",
        "--seed",
        "7",
        "--out",
        str(out),
        "--no-progress",
    ]
    assert cli.main(argv) == 0
    assert "success rate" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    assert summary["episode"] == "pick_and_place"  # a shipped episode, by its key
    assert json.loads((out / "campaign.json").read_text())["episode"] == "pick_and_place"
    assert summary["episodes"] == 3 and summary["cans_total"] == 3
    assert summary["success_rate_ci95"] == list(wilson_interval(summary["successes"], 3))
    assert summary["episodes_per_minute"] > 0 and summary["wall_s"] > 0
    records = read_records(out / "episodes.jsonl")
    assert len({r["seed"] for r in records.values()}) == 3
    # The worst episode re-runs alone, exactly, with the command the summary gives.
    worst = summary["worst_episodes"][0]
    rerun = summary["rerun"].replace("SEED", str(worst["seed"])).split()
    assert rerun[:2] == ["mobitasc", "run"]
    assert cli.main([*rerun[1:], "--out", str(tmp_path / "rerun")]) == (0 if records[worst["index"]]["success"] else 1)
    again = json.loads((tmp_path / "rerun" / "metrics.json").read_text())
    assert comparable([plain({**again, "index": worst["index"]})]) == comparable([records[worst["index"]]])


# ----------------------------------------------------------------------------- no process left behind
def session_processes(session: int) -> dict[int, str]:
    """The live processes of a session (pid: command line), from /proc; zombies hold nothing and
    are left to whoever reaps them."""
    found = {}
    for entry in pathlib.Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            command = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:  # gone meanwhile
            continue
        state, _, _, sid = stat[stat.rindex(")") + 2 :].split()[:4]
        if int(sid) == session and state != "Z":
            found[int(entry.name)] = command
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the parent-death signal is Linux's")
def test_sigkill_of_the_campaign_leaves_no_process_behind(tmp_path):
    out = tmp_path / "campaign"
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    command = [sys.executable, "-m", "mobitasc.cli", "campaign", "--episodes", "40", "--workers", "2"]
    command += ["--out", str(out), "--no-progress", "--episode", "tests.experiments.campaign_episodes:slow_episode"]
    process = subprocess.Popen(command, env=env, start_new_session=True, stderr=subprocess.DEVNULL)
    try:
        jsonl = out / "episodes.jsonl"
        deadline = time.monotonic() + 60
        while not (jsonl.exists() and jsonl.read_bytes().count(b"\n") >= 2):  # the workers are busy
            assert process.poll() is None and time.monotonic() < deadline
            time.sleep(0.05)
        before = session_processes(process.pid)
        # The campaign, its two workers and multiprocessing's resource tracker.
        assert len(before) >= 4 and sum("multiprocessing" in c for c in before.values()) >= 3, before
        os.kill(process.pid, signal.SIGKILL)  # the main process only: no one signals the workers
        process.wait()
        deadline = time.monotonic() + 5.0
        while session_processes(process.pid) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert session_processes(process.pid) == {}
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)  # a failed test leaves nothing either


# ----------------------------------------------------------------------------- no code from data
def test_resume_runs_no_code_the_campaign_folder_names(tmp_path, capsys, monkeypatch):
    out = tmp_path / "campaign"
    run_campaign(SCENARIO, 2, out, episode=campaign_episodes.sim_episode, workers=1, progress=False)
    saved = out / "campaign.json"
    manifest = json.loads(saved.read_text())
    assert manifest["episode"] == "tests.experiments.campaign_episodes:sim_episode"
    # A module that would leave a mark if anything imported it, where the import system finds it.
    (tmp_path / "planted.py").write_text(f"open({str(tmp_path / 'ran')!r}, 'w').close()\ndef episode(s): return {{}}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    resume = ["campaign", "--out", str(out), "--resume", "--episodes", "3", "--no-progress"]

    def error(*argv):
        assert cli.main([*resume, *argv]) == 2
        message = capsys.readouterr().err
        assert message.count("\n") == 1
        return message

    # What the campaign recorded, not shipped: named again, it runs; otherwise it is refused.
    refused = error()
    assert f"{saved} names the episode function 'tests.experiments.campaign_episodes:sim_episode'" in refused
    assert "add --episode tests.experiments.campaign_episodes:sim_episode" in refused
    saved.write_text(json.dumps({**manifest, "episode": "planted:episode"}))
    assert "names the episode function 'planted:episode', not a shipped one (pick_and_place)" in error()
    assert not (tmp_path / "ran").exists() and "planted" not in sys.modules
    # Named on the command line, a function other than the recorded one is refused before it is imported.
    saved.write_text(json.dumps(manifest))
    assert "resume: episode is 'planted:episode'" in error("--episode", "planted:episode")
    assert not (tmp_path / "ran").exists() and "planted" not in sys.modules
    assert cli.main([*resume, "--episode", "tests.experiments.campaign_episodes:sim_episode"]) == 0
    assert sorted(read_records(out / "episodes.jsonl")) == [0, 1, 2]
    for text, complaint in (
        ("{not json", "JSONDecodeError"),
        ("[1, 2]", "not a campaign manifest"),
        (json.dumps({**manifest, "episode": 3}), "episode is 3, not a str"),
        (json.dumps({**manifest, "faults": "all"}), "faults is 'all', not a list"),
    ):
        saved.write_text(text)
        message = error()
        assert f"{saved}: " in message and complaint in message
    saved.write_bytes(b'{"episode": "\xff"}')
    assert "UnicodeDecodeError" in error()


def test_a_campaign_of_older_code_resumes_the_shipped_episode_only_when_named_again(tmp_path, capsys):
    out = tmp_path / "old"
    out.mkdir()
    scenario = load_scenario(overrides=["cans.count=1"], seed=5)
    save_scenario(scenario, out / "scenario.yaml")
    old = {"root_seed": 5, "episode": "mobitasc.experiments.episode:run_episode"}
    (out / "campaign.json").write_text(json.dumps(old))
    record = {"index": 0, "seed": episode_seed(5, 0), "success": True, "outcome": "ok", "cans_total": 1}
    (out / "episodes.jsonl").write_text(json.dumps(record) + "\n")
    resume = ["campaign", "--out", str(out), "--resume", "--episodes", "1", "--no-progress"]
    assert cli.main(resume) == 2
    assert "add --episode mobitasc.experiments.episode:run_episode" in capsys.readouterr().err
    assert cli.main([*resume, "--episode", "mobitasc.experiments.episode:run_episode"]) == 0
    # Rewritten by this code: the shipped episode by its key, which resumes by itself from now on.
    assert json.loads((out / "campaign.json").read_text())["episode"] == "pick_and_place"
    assert cli.main(resume) == 0
    assert json.loads((out / "summary.json").read_text())["episodes_run"] == 0


# ----------------------------------------------------------------------------- the episodes' logs
def test_logs_give_each_episode_its_folder_and_keep_what_a_killed_one_left(tmp_path):
    out = tmp_path / "campaign"
    left = out / "episodes" / "1"
    left.mkdir(parents=True)
    (left / "metrics.json").write_text("from the killed attempt")
    summary = run_campaign(
        SCENARIO, 3, out, episode=campaign_episodes.sim_episode, workers=2, progress=False, logs=True
    )
    records = read_records(out / "episodes.jsonl")
    for index, record in records.items():
        written = json.loads((out / record["logs"] / "metrics.json").read_text())
        assert record["logs"] == f"episodes/{index}" and written["seed"] == record["seed"]
        assert record["bag"] is False  # this episode writes no MCAP
    assert (out / "episodes" / "1.interrupted-1" / "metrics.json").read_text() == "from the killed attempt"
    assert summary["logs"] is True and summary["bags"] == 0
    # Without --logs no folder is made and the records say nothing of logs.
    plain_out = tmp_path / "plain"
    run_campaign(SCENARIO, 1, plain_out, episode=campaign_episodes.sim_episode, workers=1, progress=False)
    assert not (plain_out / "episodes").exists() and "logs" not in stored(plain_out)[0]
    assert "bags" not in json.loads((plain_out / "summary.json").read_text())


def test_fault_campaign_with_logs_writes_a_readable_bag_per_episode(tmp_path, capsys):
    out = tmp_path / "faults"
    argv = ["campaign", "--faults", "all", "--logs", "--episodes", str(len(FAULT_KINDS)), "--workers", "2"]
    argv += ["--set", "cans.count=1", "--seed", "11", "--out", str(out), "--no-progress"]
    assert cli.main(argv) == 0
    assert f"bags                {len(FAULT_KINDS)} of {len(FAULT_KINDS)} episodes" in capsys.readouterr().out
    records = read_records(out / "episodes.jsonl")
    assert sorted(r["fault"] for r in records.values()) == sorted(FAULT_KINDS)
    for record in records.values():
        folder = out / record["logs"]
        assert record["bag"] and (folder / "log.csv").exists(), record["outcome"]
        assert json.loads((folder / "metrics.json").read_text())["seed"] == record["seed"]
        with AnyReader([folder / BAG]) as reader:
            assert reader.message_count > 0 and reader.connections, record["fault"]
    summary = json.loads((out / "summary.json").read_text())
    for kind in FAULT_KINDS:
        counts = summary["by_fault"][kind]
        assert counts["episodes"] == counts["bags"] == 1, kind
        assert (counts["crashes"], counts["unsafe"], counts["cans_lost"]) == (0, 0, 0), (kind, counts)
    assert summary["bags"] == len(FAULT_KINDS)
