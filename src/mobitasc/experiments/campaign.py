"""Campaigns: many randomized episodes of one scenario, on all cores or on a Ray cluster.

``mobitasc campaign [SCENARIO.yaml] --episodes N [--workers K] [--backend local|ray]
[--address RAY_ADDRESS] [--set key=value ...] [--seed ROOT] [--faults all|KIND,...] [--logs] [--out DIR]
[--resume] [--episode NAME]``

Episode ``i`` runs the scenario with its ``seed`` replaced by :func:`episode_seed` ``(root, i)``,
a plain integer drawn from ``numpy.random.SeedSequence(root)``'s ``i``-th child; the root is the
scenario's ``seed`` unless ``--seed`` is given. Everything random in an episode (can sizes, the base
path, sensor noises, biases and delays) derives from that seed inside the simulator, so any episode
re-runs alone with ``mobitasc run DIR/scenario.yaml --seed SEED``.

``--faults`` cycles the episodes through fault kinds (:mod:`mobitasc.sim.faults`; ``all`` for every
kind): episode ``i`` runs kind ``i mod K`` alone, with the scenario's settings for it, under the
same seed it would have without faults; its record holds the kind in ``fault`` (and re-runs with
``--set faults.KIND.enabled=true``). The summary counts ``crashes``, ``unsafe`` and ``cans_lost``
per kind in ``by_fault`` (see :func:`summarize`).

DIR holds:

- ``scenario.yaml``: the effective scenario, its ``seed`` the campaign's root;
- ``campaign.json``: the root seed, the episode function and the fault kinds, checked on ``--resume``.
  The episode function is a key of the shipped ones (:data:`EPISODES`, ``pick_and_place`` by default)
  or the ``module:function`` the user named with ``--episode``. ``--resume`` runs a shipped one by
  itself, any other only when ``--episode`` names it again: the folder's files never choose code;
- ``episodes.jsonl``: one JSON object per episode, appended and flushed as each finishes (in
  completion order): ``index``, ``seed``, then the episode's metrics (for pick-and-place:
  ``success``, ``cans_total``, ``cans_placed``, ``cans``, ``sim_time_s``, ``wall_s``, ``outcome``).
  An episode that raises is recorded with ``success: false``, ``outcome: "error: ..."`` and the
  traceback in ``error``; one whose worker process dies, with ``outcome: "crash: ..."``. Neither
  stops the campaign. ``--resume`` keeps the complete lines (a truncated last line, from a kill
  mid-write, is dropped) and runs only the indices not yet there;
- ``episodes/<index>/`` with ``--logs``: each episode's own output folder (for pick-and-place its
  bag, ``log.csv``, ``metrics.json``), passed to the episode function as ``out=``; the record names
  it in ``logs`` and says in ``bag`` whether an MCAP file is there. A folder left by an episode that
  was killed before its record is moved aside to ``<index>.interrupted-<k>`` when it runs again;
- ``summary.json`` and ``distributions.png`` (see :func:`summarize`), written when all episodes are
  done.

The local backend is a process pool (spawned workers, one episode at a time each); Ray is the
optional extra ``mobitasc[ray]``: ``--address`` joins a running cluster, otherwise a local Ray
starts with ``--workers`` CPUs. Workers must be able to import the episode function's module, and
run single-threaded (``OMP_NUM_THREADS`` and the like default to 1 in their environment). Local
workers die with the campaign's process, even when it is SIGKILLed (Linux: the parent-death
signal, see :func:`die_with_parent`); a local Ray's processes too, within about a minute (see
:func:`ray_records`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import inspect
import json
import os
import pathlib
import sys
import time
import typing
from typing import Annotated, Literal

import numpy as np
import tyro

from mobitasc.experiments import arguments as common
from mobitasc.experiments import exit_codes
from mobitasc.experiments.campaign_summary import format_summary, plot_summary, summarize
from mobitasc.experiments.campaign_workers import (
    EPISODES,
    THREAD_VARIABLES,
    CampaignError,
    Episode,
    check_same_episode,
    episode_name,
    local_records,
    plain,
    ray_records,
    read_manifest,
    resolve_episode,
)
from mobitasc.experiments.console import command_console
from mobitasc.experiments.scenario import (
    Scenario,
    ScenarioError,
    load_scenario,
    save_scenario,
    to_dict,
)
from mobitasc.sim.faults import FAULT_KINDS

DEFAULT_EPISODE = "pick_and_place"
LOGS = "episodes"  # the episodes' output folders, in the campaign's folder


# ----------------------------------------------------------------------------- seeds
def episode_seed(root: int, index: int) -> int:
    """The seed of episode ``index``: ``SeedSequence(root).spawn(n)[index]`` as a plain integer.

    Built from the spawn key directly, so it does not depend on how many episodes the campaign has
    (a resumed campaign may ask for more). 63 bits: collisions among a million episodes have odds
    of about 1e-7, and the value stays a non-negative signed 64-bit integer for any tool.
    """
    child = np.random.SeedSequence(root, spawn_key=(index,))
    return int(child.generate_state(1, np.uint64)[0]) >> 1


# ----------------------------------------------------------------------------- the record file
def read_records(path: pathlib.Path, repair: bool = False) -> dict[int, dict]:
    """The records of ``episodes.jsonl`` by index. A last line without its newline is what a kill
    mid-write leaves: it is ignored, and with ``repair`` cut off so that appending starts clean.
    Any other unreadable line, or an index recorded twice, is an error naming the line."""
    if not path.exists():
        return {}
    data = path.read_bytes()
    complete = data.rfind(b"\n") + 1
    if repair and complete < len(data):
        with open(path, "r+b") as handle:
            handle.truncate(complete)
    records: dict[int, dict] = {}
    for number, line in enumerate(data[:complete].splitlines(), start=1):
        if not line.strip():
            continue
        try:
            record = json.loads(line)
            index = record["index"]
        except (ValueError, KeyError, TypeError):
            raise CampaignError(f"{path} line {number}: not an episode record") from None
        if index in records:
            raise CampaignError(f"{path} line {number}: episode {index} is recorded twice")
        records[index] = record
    return records


# ----------------------------------------------------------------------------- the campaign
def default_workers() -> int:
    # The CPUs this process may run on (a container or taskset may allow fewer than the machine has).
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


def _flatten(tree, prefix: str = "") -> dict:
    if isinstance(tree, dict):
        out = {}
        for key, value in tree.items():
            out.update(_flatten(value, f"{prefix}{key}."))
        return out
    return {prefix.rstrip("."): tree}


def _episode_scenario(scenario: Scenario, seed: int, fault: str | None) -> Scenario:
    if fault is None:
        return dataclasses.replace(scenario, seed=seed)
    sim = dataclasses.replace(scenario.sim, faults=scenario.sim.faults.only(fault))
    return dataclasses.replace(scenario, seed=seed, sim=sim)


def _takes_out(episode: Episode) -> bool:
    try:
        inspect.signature(episode).bind(None, out=None)
    except TypeError:
        return False
    except ValueError:  # no signature to read (a builtin): let the call decide
        return True
    return True


def _check_resumable(out: pathlib.Path, scenario: Scenario, manifest: dict) -> None:
    saved_manifest = out / "campaign.json"
    if saved_manifest.exists():
        saved = read_manifest(saved_manifest)
        check_same_episode(manifest["episode"], saved, saved_manifest)
        for key in ("root_seed", "faults"):
            if saved.get(key) != manifest.get(key):
                raise CampaignError(
                    f"resume: {key} is {manifest.get(key)!r} but {saved_manifest} has {saved.get(key)!r}"
                )
    saved_scenario = out / "scenario.yaml"
    if saved_scenario.exists():
        before = _flatten(to_dict(load_scenario(saved_scenario)))
        now = _flatten(to_dict(scenario))
        for key in now:
            if before.get(key) != now[key]:
                raise CampaignError(f"resume: {key} is {now[key]!r} but {saved_scenario} has {before.get(key)!r}")


def run_campaign(
    scenario: Scenario,
    episodes: int,
    out: pathlib.Path,
    *,
    episode: Episode | None = None,
    workers: int | None = None,
    backend: str = "local",
    address: str | None = None,
    root_seed: int | None = None,
    resume: bool = False,
    progress: bool = True,
    worst: int = 10,
    faults: typing.Sequence[str] = (),
    logs: bool = False,
) -> dict:
    """Run (or finish, with ``resume``) a campaign into ``out`` and return its summary.

    ``faults``: fault kinds the episodes cycle through (none: the scenario as it is). ``logs``: each
    episode writes its output folder ``out/episodes/<index>`` (``episode(scenario, out=folder)``)."""
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise CampaignError(f"episodes: {episodes!r} must be an integer >= 1")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise CampaignError(f"workers: {workers!r} must be an integer >= 1")
    if backend not in ("local", "ray"):
        raise CampaignError(f"backend: {backend!r} is not one of local, ray")
    if address is not None and backend != "ray":
        raise CampaignError("address: only the ray backend joins a cluster; add --backend ray")
    if worst < 0:
        raise CampaignError(f"worst: {worst!r} must be >= 0")
    faults = tuple(faults)
    unknown = [kind for kind in faults if kind not in FAULT_KINDS]
    if unknown or len(set(faults)) != len(faults):
        raise CampaignError(
            f"faults: {','.join(faults)!r} must name distinct kinds of {', '.join(FAULT_KINDS)} (or all)"
        )
    if episode is None:
        episode = resolve_episode(DEFAULT_EPISODE)
    if logs and not _takes_out(episode):
        raise CampaignError(f"logs: the episode function {episode_name(episode)} takes no out= folder to write")
    root = scenario.seed if root_seed is None else root_seed
    scenario = dataclasses.replace(scenario, seed=root)  # validates the root like any seed
    out = pathlib.Path(out)
    jsonl = out / "episodes.jsonl"
    manifest = {"root_seed": root, "episode": episode_name(episode)}
    if faults:
        manifest["faults"] = list(faults)
    if resume:
        _check_resumable(out, scenario, manifest)
    elif jsonl.exists() and jsonl.stat().st_size:
        raise CampaignError(
            f"out: {out} already holds episodes.jsonl; pass --resume to continue it or choose another --out"
        )
    out.mkdir(parents=True, exist_ok=True)
    save_scenario(scenario, out / "scenario.yaml")
    (out / "campaign.json").write_text(json.dumps(manifest, indent=2) + "\n")

    done = read_records(jsonl, repair=True) if resume else {}
    tasks = [
        (i, _episode_scenario(scenario, episode_seed(root, i), faults[i % len(faults)] if faults else None))
        for i in range(episodes)
        if i not in done
    ]
    workers = workers or (None if backend == "ray" and address else default_workers())
    for name in THREAD_VARIABLES:
        os.environ.setdefault(name, "1")  # a user's own setting stays
    folders = out.absolute() / LOGS if logs else None  # absolute: a Ray worker's directory is its own
    if backend == "local":
        records = local_records(episode, tasks, min(workers, max(1, len(tasks))), folders)
    else:
        records = ray_records(episode, tasks, workers, address, folders)

    from tqdm import tqdm

    start = time.perf_counter()
    ran = 0
    successes = sum(bool(done[i].get("success")) for i in done if i < episodes)
    bar = tqdm(
        total=episodes,
        initial=episodes - len(tasks),
        unit="ep",
        disable=not progress,
        file=sys.stderr,
        dynamic_ncols=True,
    )
    # closing(): an interrupt must stop the workers now, not when the traceback is collected.
    with contextlib.closing(records), open(jsonl, "a") as handle, bar:
        if tasks:
            for record in records:
                if faults:
                    record["fault"] = faults[record["index"] % len(faults)]
                handle.write(json.dumps(record, allow_nan=False) + "\n")
                handle.flush()  # each finished episode on disk before the next is waited for
                os.fsync(handle.fileno())
                done[record["index"]] = record
                ran += 1
                successes += bool(record.get("success"))
                bar.set_postfix(success=f"{successes}/{episodes - len(tasks) + ran}", refresh=False)
                bar.update(1)
    wall = time.perf_counter() - start

    finished = [done[i] for i in range(episodes)]
    summary = summarize(finished, worst=worst)
    summary.update(
        {
            "root_seed": root,
            "episode": manifest["episode"],
            "backend": backend,
            "workers": workers,
            "episodes_run": ran,
            "logs": logs,
            "wall_s": wall,
            "episodes_per_minute": 60.0 * ran / wall if ran else None,
            "rerun": f"mobitasc run {out / 'scenario.yaml'} --seed SEED"
            + (" --set faults.KIND.enabled=true" if faults else ""),
            "finished": datetime.datetime.now().isoformat(timespec="seconds"),
        }
    )
    (out / "summary.json").write_text(json.dumps(plain(summary), indent=2, allow_nan=False) + "\n")
    plot_summary(finished, summary, out / "distributions.png")
    return summary


# ----------------------------------------------------------------------------- command line
@dataclasses.dataclass
class CampaignArgs:
    """Run many randomized episodes of a scenario and summarize them."""

    scenario: Annotated[
        common.ScenarioFile,
        tyro.conf.arg(help_behavior_hint="(default: the shipped default.yaml; with --resume: DIR/scenario.yaml)"),
    ] = None
    episodes: Annotated[int, tyro.conf.arg(metavar="N")] = 100
    """Number of episodes (indices 0 .. N-1)."""
    workers: Annotated[int | None, tyro.conf.arg(metavar="K", help_behavior_hint="")] = None
    """Parallel episodes (default: this machine's CPUs; with --address, the cluster's)."""
    backend: Literal["local", "ray"] = "local"
    """local: a process pool on this machine; ray: Ray tasks (pip install 'mobitasc[ray]')."""
    address: Annotated[str | None, tyro.conf.arg(metavar="ADDRESS", help_behavior_hint="")] = None
    """Ray cluster to join (e.g. auto or ray://host:10001); a local Ray starts without it."""
    overrides: common.Overrides = ()
    seed: common.Seed = None
    """Root of the episodes' seeds."""
    out: common.OutDir = None
    """Output directory (default runs/campaign-<time>)."""
    resume: bool = False
    """Continue the campaign in --out: run only the episodes not yet in episodes.jsonl."""
    episode: Annotated[str | None, tyro.conf.arg(metavar="NAME", help_behavior_hint="")] = None
    """Episode function: a shipped one (pick_and_place, the default) or module:function; --resume reruns a shipped one."""
    worst: int = 10
    """How many of the worst episodes the summary lists."""
    faults: Annotated[str | None, tyro.conf.arg(metavar="KINDS", help_behavior_hint="")] = None
    """Fault kinds the episodes cycle through: all, or some comma-separated (default: none; --resume: the saved)."""
    logs: bool = False
    """Write each episode's output folder (its bag, log.csv, metrics.json) to DIR/episodes/<index>/."""
    progress: Annotated[bool, tyro.conf.arg(help_behavior_hint="")] = True
    """Show no progress bar on stderr."""
    verbose: common.Verbose = False
    quiet: common.Quiet = False


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(CampaignArgs, args=argv, prog="mobitasc campaign", config=common.FLAGS)
    with command_console("mobitasc campaign", args.verbose, args.quiet):
        return _campaign(args)


def _campaign(args: CampaignArgs) -> int:
    try:
        if args.resume and args.out is None:
            raise CampaignError("resume: name the campaign to continue with --out DIR")
        out = args.out or pathlib.Path("runs") / f"campaign-{datetime.datetime.now():%Y%m%d-%H%M%S}"
        saved = out / "campaign.json"
        manifest = read_manifest(saved) if args.resume and saved.exists() else {}
        scenario_path = args.scenario
        if args.resume and scenario_path is None and not args.overrides and (out / "scenario.yaml").exists():
            scenario_path = out / "scenario.yaml"
        episode_text = args.episode
        if manifest and episode_text is not None:  # before anything is imported
            check_same_episode(episode_text, manifest, saved)
        if episode_text is None:
            episode_text = manifest.get("episode", DEFAULT_EPISODE)
            if episode_text not in EPISODES:
                raise CampaignError(
                    f"resume: {saved} names the episode function {episode_text!r}, not a shipped one "
                    f"({', '.join(EPISODES)}); add --episode {episode_text} to run it"
                )
        if args.faults is not None:
            faults = (
                FAULT_KINDS
                if args.faults.strip() == "all"
                else tuple(k.strip() for k in args.faults.split(",") if k.strip())
            )
        else:
            faults = tuple(manifest.get("faults", ()))
        scenario = load_scenario(scenario_path, args.overrides)
        summary = run_campaign(
            scenario,
            args.episodes,
            out,
            episode=resolve_episode(episode_text),
            workers=args.workers,
            backend=args.backend,
            address=args.address,
            root_seed=args.seed,
            resume=args.resume,
            progress=args.progress and not args.quiet,
            worst=args.worst,
            faults=faults,
            logs=args.logs,
        )
    except (CampaignError, ScenarioError) as error:
        print(f"mobitasc campaign: {error}", file=sys.stderr)
        return exit_codes.BAD_INPUT
    except KeyboardInterrupt:
        print(
            "mobitasc campaign: interrupted; the finished episodes are in episodes.jsonl, --resume runs the rest",
            file=sys.stderr,
        )
        return exit_codes.INTERRUPTED
    if not args.quiet:
        print(format_summary(summary, out))
    return exit_codes.OK


if __name__ == "__main__":
    sys.exit(main())
