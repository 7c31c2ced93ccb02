"""A campaign worker reuses its process (forked from the fork server that loaded the modules, its
compiled kernels and models kept from one episode to the next): each of its episodes must equal
the same episode run alone in a fresh interpreter, bit for bit."""

import json
import os
import subprocess
import sys

import pytest

from mobitasc.experiments.campaign import read_records, run_campaign
from mobitasc.experiments.scenario import load_scenario
from tests.experiments import campaign_episodes

pytestmark = pytest.mark.episode  # real pick-and-place episodes

OVERRIDES = ["cans.count=1"]
FRESH = """
import json, sys
from mobitasc.experiments.campaign_workers import plain
from mobitasc.experiments.episode import run_episode
from mobitasc.experiments.scenario import load_scenario
metrics = run_episode(load_scenario(overrides=sys.argv[2:], seed=int(sys.argv[1])))
print(json.dumps(plain(metrics)))
"""


def fresh_episode(seed: int) -> dict:
    """The episode of ``seed`` alone in a new interpreter: nothing loaded or compiled before it."""
    done = subprocess.run(
        [sys.executable, "-c", FRESH, str(seed), *OVERRIDES], capture_output=True, text=True, check=True, timeout=300
    )
    return json.loads(done.stdout.splitlines()[-1])


def test_episodes_of_a_reused_worker_equal_fresh_processes(tmp_path):
    scenario = load_scenario(overrides=OVERRIDES, seed=5)
    run_campaign(scenario, 2, tmp_path / "c", episode=campaign_episodes.process_episode, workers=1, progress=False)
    records = sorted(read_records(tmp_path / "c" / "episodes.jsonl").values(), key=lambda r: r["index"])
    # One worker ran both, the second after the first in the same process, and not this one.
    assert len({r["pid"] for r in records}) == 1 and records[0]["pid"] != os.getpid()
    assert records[0]["cans"] != records[1]["cans"]  # two different episodes
    for record in records:
        fresh = fresh_episode(record["seed"])
        assert record["cans"][0]["placement_error_mm"] is not None
        for key, value in fresh.items():
            if key != "wall_s":
                assert record[key] == value, key
