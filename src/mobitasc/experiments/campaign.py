"""Campaigns: many randomized episodes of one scenario, on all cores or on a Ray cluster.

``mobitasc campaign [SCENARIO.yaml] --episodes N [--workers K] [--backend local|ray]
[--address RAY_ADDRESS] [--set key=value ...] [--seed ROOT] [--faults all|KIND,...] [--out DIR] [--resume]``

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
- ``campaign.json``: the root seed and the episode function, checked on ``--resume``;
- ``episodes.jsonl``: one JSON object per episode, appended and flushed as each finishes (in
  completion order): ``index``, ``seed``, then the episode's metrics (for pick-and-place:
  ``success``, ``cans_total``, ``cans_placed``, ``cans``, ``sim_time_s``, ``wall_s``, ``outcome``).
  An episode that raises is recorded with ``success: false``, ``outcome: "error: ..."`` and the
  traceback in ``error``; one whose worker process dies, with ``outcome: "crash: ..."``. Neither
  stops the campaign. ``--resume`` keeps the complete lines (a truncated last line, from a kill
  mid-write, is dropped) and runs only the indices not yet there;
- ``summary.json`` and ``distributions.png`` (see :func:`summarize`), written when all episodes are
  done.

The local backend is a process pool (spawned workers, one episode at a time each); Ray is the
optional extra ``mobitasc[ray]``: ``--address`` joins a running cluster, otherwise a local Ray
starts with ``--workers`` CPUs. Workers must be able to import the episode function's module, and
run single-threaded (``OMP_NUM_THREADS`` and the like default to 1 in their environment).
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import dataclasses
import datetime
import importlib
import json
import math
import multiprocessing
import os
import pathlib
import sys
import time
import traceback
import typing
from typing import Annotated, Literal

import numpy as np
import tyro

from mobitasc.experiments.scenario import (
    Scenario,
    ScenarioError,
    load_scenario,
    save_scenario,
    to_dict,
)
from mobitasc.sim.faults import FAULT_KINDS

DEFAULT_EPISODE = "mobitasc.experiments.episode:run_episode"
Z95 = 1.959963984540054  # two-sided 95 % quantile of the standard normal
PERCENTILES = (5, 25, 50, 75, 95, 99)
# One episode per worker and one worker per CPU: threaded BLAS or numba pools inside the workers
# would only fight over the same cores (idle BLAS threads spin). Read by the libraries when a worker
# loads them, so they are set in this process's environment, which the workers inherit.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")

Episode = typing.Callable[[Scenario], dict]


class CampaignError(ScenarioError):
    """A campaign that cannot start or resume; the message names the option or file at fault."""


# ----------------------------------------------------------------------------- seeds
def episode_seed(root: int, index: int) -> int:
    """The seed of episode ``index``: ``SeedSequence(root).spawn(n)[index]`` as a plain integer.

    Built from the spawn key directly, so it does not depend on how many episodes the campaign has
    (a resumed campaign may ask for more). 63 bits: collisions among a million episodes have odds
    of about 1e-7, and the value stays a non-negative signed 64-bit integer for any tool.
    """
    child = np.random.SeedSequence(root, spawn_key=(index,))
    return int(child.generate_state(1, np.uint64)[0]) >> 1


# ----------------------------------------------------------------------------- one episode
def episode_name(episode: Episode) -> str:
    return f"{episode.__module__}:{episode.__qualname__}"


def resolve_episode(name: str) -> Episode:
    """``module:function`` to the function (for the command line and for resuming)."""
    module_name, sep, function_name = name.partition(":")
    if not sep or not module_name or not function_name:
        raise CampaignError(f"episode: {name!r} is not of the form module:function")
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise CampaignError(f"episode: cannot import {module_name!r}: {error}") from None
    function = getattr(module, function_name, None)
    if not callable(function):
        raise CampaignError(f"episode: {module_name!r} has no function {function_name!r}")
    return function


def plain(value):
    """JSON-ready data: numpy scalars and arrays as Python values, tuples as lists, NaN and
    infinities as None (strict JSON has no such numbers), anything else unknown as its str()."""
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return plain(value.tolist())
    if isinstance(value, np.generic):
        return plain(value.item())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, (bool, int, str)):
        return value
    return str(value)


def run_one(episode: Episode, scenario: Scenario, index: int) -> dict:
    """Episode ``index`` (its seed already in ``scenario``) as a record; never raises an Exception."""
    start = time.perf_counter()
    head = {"index": index, "seed": scenario.seed}
    try:
        metrics = episode(scenario)
        if not isinstance(metrics, dict):
            raise TypeError(f"the episode function returned {type(metrics).__name__}, not a dict of metrics")
        if metrics.get("seed", scenario.seed) != scenario.seed:
            raise ValueError(f"the episode reported seed {metrics['seed']!r} for seed {scenario.seed}")
        record = {**head, **plain(metrics), **head}
        record.setdefault("wall_s", time.perf_counter() - start)
        return record
    except Exception as error:  # noqa: BLE001 (any failure of the episode is its record)
        return failure(index, scenario.seed, f"error: {type(error).__name__}: {error}",
                       traceback.format_exc(), time.perf_counter() - start)


def failure(index: int, seed: int, outcome: str, error: str, wall_s: float | None = None) -> dict:
    return {"index": index, "seed": seed, "success": False, "outcome": outcome, "error": error, "wall_s": wall_s}


# ----------------------------------------------------------------------------- backends
Task = tuple[int, Scenario]


def local_records(episode: Episode, tasks: list[Task], workers: int) -> typing.Iterator[dict]:
    """Records from a spawned process pool, in completion order.

    A worker that dies (a segfault, os._exit) breaks the whole pool, and every episode in flight
    fails with it. Those are re-run one at a time in a pool of their own: the one that breaks it
    again is recorded as a crash, the others finish normally, and the campaign goes on.
    """
    queue = collections.deque(tasks)
    while queue:
        suspects = yield from _pool_pass(episode, queue, workers)
        for task in suspects:
            yield from _isolated(episode, task)


def _pool(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    # spawn: the parent may hold threads (tqdm's monitor, BLAS) that fork would copy half-locked.
    return concurrent.futures.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"))


def _pool_pass(episode: Episode, queue: collections.deque, workers: int):
    """Run the queue until it is empty (returns []) or the pool breaks (returns the tasks in flight)."""
    executor = _pool(workers)
    pending: dict[concurrent.futures.Future, Task] = {}
    try:
        while queue or pending:
            # A short window: an interrupt has little to cancel, and a broken pool few suspects.
            while queue and len(pending) < 2 * workers:
                try:
                    future = executor.submit(run_one, episode, queue[0][1], queue[0][0])
                except concurrent.futures.process.BrokenProcessPool:  # broke since the last wait
                    return sorted(pending.values(), key=lambda t: t[0])
                pending[future] = queue.popleft()
            done, _ = concurrent.futures.wait(pending, return_when=concurrent.futures.FIRST_COMPLETED)
            broken = []
            for future in sorted(done, key=lambda f: pending[f][0]):
                task = pending.pop(future)
                try:
                    record = future.result()
                except concurrent.futures.process.BrokenProcessPool:
                    broken.append(task)
                    continue
                except Exception as error:  # noqa: BLE001 (the record did not come back, e.g. unpicklable)
                    record = failure(task[0], task[1].seed, f"error: {type(error).__name__}: {error}",
                                     traceback.format_exc())
                yield record
            if broken:
                return sorted([*broken, *pending.values()], key=lambda t: t[0])
        return []
    finally:
        executor.shutdown(wait=False, cancel_futures=True)


def _isolated(episode: Episode, task: Task) -> typing.Iterator[dict]:
    executor = _pool(1)
    try:
        record = executor.submit(run_one, episode, task[1], task[0]).result()
    except concurrent.futures.process.BrokenProcessPool as error:
        record = failure(task[0], task[1].seed, "crash: the worker process died", repr(error))
    except Exception as error:  # noqa: BLE001 (as in _pool_pass)
        record = failure(task[0], task[1].seed, f"error: {type(error).__name__}: {error}", traceback.format_exc())
    finally:
        executor.shutdown(wait=False, cancel_futures=True)
    yield record


def ray_records(episode: Episode, tasks: list[Task], workers: int | None, address: str | None) -> typing.Iterator[dict]:
    """Records from Ray tasks, in completion order. Joins the cluster at ``address`` (or the one
    this process is already connected to); otherwise starts a local Ray with ``workers`` CPUs and
    stops it at the end."""
    try:
        import ray
    except ImportError:
        raise CampaignError("backend: ray is not installed; pip install 'mobitasc[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(address=address, num_cpus=None if address else workers, include_dashboard=False,
                 log_to_driver=False)  # episodes' own output would tear the progress bar
    try:
        # max_retries=0: a task whose worker dies is a crashed episode to record, not to repeat.
        remote = ray.remote(num_cpus=1, max_retries=0)(run_one)
        window = 2 * (workers or max(1, int(ray.cluster_resources().get("CPU", 1))))
        queue = collections.deque(tasks)
        pending: dict = {}
        try:
            while queue or pending:
                while queue and len(pending) < window:
                    task = queue.popleft()
                    pending[remote.remote(episode, task[1], task[0])] = task
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    task = pending.pop(ref)
                    try:
                        record = ray.get(ref)
                    except ray.exceptions.RayError as error:
                        kind = "crash" if isinstance(error, ray.exceptions.WorkerCrashedError) else "error"
                        record = failure(task[0], task[1].seed, f"{kind}: {type(error).__name__}", str(error))
                    yield record
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
    finally:
        if started:
            ray.shutdown()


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


# ----------------------------------------------------------------------------- statistics
def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float] | None:
    """Wilson score interval for a binomial proportion: the p with |successes/n - p| <= z sqrt(p(1-p)/n).
    Unlike the normal approximation it stays inside [0, 1] and is not empty at 0 or n successes."""
    if n == 0:
        return None
    p = successes / n
    denominator = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z / denominator * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def distribution(values: typing.Iterable) -> dict:
    """count, mean, sample std, min, percentiles (linear interpolation) and max of the finite values."""
    data = np.array([v for v in values if v is not None and math.isfinite(v)], float)
    if data.size == 0:
        return {"count": 0}
    out = {"count": int(data.size), "mean": float(data.mean()),
           "std": float(data.std(ddof=1)) if data.size > 1 else 0.0, "min": float(data.min())}
    out.update({f"p{q}": float(v) for q, v in zip(PERCENTILES, np.percentile(data, PERCENTILES))})
    out["max"] = float(data.max())
    return out


def _cans(record: dict) -> list[dict]:
    return record.get("cans") or []


def _placement_errors(record: dict) -> list[float]:
    return [c.get("placement_error_mm") for c in _cans(record) if c.get("placed")]


def _kind(record: dict) -> str:
    return str(record.get("outcome", "unknown")).split(":")[0].strip()


def safety_counts(records: list[dict]) -> dict:
    """Episodes, crashes (outcome "crash..."), errors, unsafe episodes (true contact force above the
    safety limit or a joint limit hit), cans lost and successes among ``records``."""
    outcomes = [str(r.get("outcome", "")) for r in records]
    return {
        "episodes": len(records),
        "crashes": sum(o.startswith("crash") for o in outcomes),
        "errors": sum(o.startswith("error") for o in outcomes),
        "unsafe": sum(bool(r.get("unsafe")) for r in records),
        "cans_lost": sum(r.get("cans_lost") or 0 for r in records),
        "successes": sum(bool(r.get("success")) for r in records),
        "outcomes": dict(collections.Counter(_kind(r) for r in records).most_common()),
    }


def _worst_key(record: dict):
    # Failures first, fewest cans placed first, then the largest placement error.
    total = record.get("cans_total") or 0
    fraction = (record.get("cans_placed") or 0) / total if total else 0.0
    errors = [e for e in _placement_errors(record) if e is not None]
    return (bool(record.get("success")), fraction, -max(errors, default=0.0), record["index"])


def summarize(records: list[dict], worst: int = 10) -> dict:
    """The campaign's statistics.

    ``success_rate`` (every can placed) with its Wilson 95 % interval ``success_rate_ci95``;
    ``outcomes``: episodes by the outcome's kind (the text before any ':'); ``can_failures``: the
    cans not placed by their ``failure`` text ("unreported" where the episode gave none); distributions
    (:func:`distribution`) of ``placement_error_mm`` and ``time_per_can_s`` over placed cans, of
    ``force_rms_error_n`` and ``peak_force_n`` over the cans that report one, and of the episodes'
    ``episode_wall_s``; ``worst_episodes``: failures first (fewest cans placed), then the largest
    placement error, each with its seed. ``crashes``, ``unsafe`` and ``cans_lost`` over all episodes
    (:func:`safety_counts`), and where episodes had injected faults, ``by_fault``: those counts per
    fault kind and in ``total``.
    """
    n = len(records)
    successes = sum(bool(r.get("success")) for r in records)
    interval = wilson_interval(successes, n)
    cans = [c for r in records for c in _cans(r)]
    placed = [c for c in cans if c.get("placed")]
    outcomes = collections.Counter(_kind(r) for r in records)
    why = collections.Counter(str(c.get("failure") or "unreported") for c in cans if not c.get("placed"))
    ranked = sorted(records, key=_worst_key)[:worst]
    counts = safety_counts(records)
    present = {r["fault"] for r in records if r.get("fault")}
    kinds = [k for k in FAULT_KINDS if k in present] + sorted(present - set(FAULT_KINDS))
    by_fault = {kind: safety_counts([r for r in records if r.get("fault") == kind]) for kind in kinds}
    if by_fault:
        by_fault["total"] = counts
    return {
        "episodes": n,
        "successes": successes,
        "success_rate": successes / n if n else None,
        "success_rate_ci95": list(interval) if interval else None,
        "outcomes": dict(sorted(outcomes.items(), key=lambda item: -item[1])),
        "can_failures": dict(sorted(why.items(), key=lambda item: -item[1])),
        "crashes": counts["crashes"],
        "unsafe": counts["unsafe"],
        "cans_lost": counts["cans_lost"],
        "by_fault": by_fault,
        "cans_total": sum(r.get("cans_total") or 0 for r in records),
        "cans_placed": sum(r.get("cans_placed") or 0 for r in records),
        "placement_error_mm": distribution(c.get("placement_error_mm") for c in placed),
        "force_rms_error_n": distribution(c.get("force_rms_error_n") for c in cans),
        "peak_force_n": distribution(c.get("peak_force_n") for c in cans),
        "time_per_can_s": distribution(c.get("duration_s") for c in placed),
        "episode_wall_s": distribution(r.get("wall_s") for r in records),
        "worst_episodes": [
            {"index": r["index"], "seed": r["seed"], "outcome": r.get("outcome"), "success": bool(r.get("success")),
             "cans_placed": r.get("cans_placed"), "cans_total": r.get("cans_total"),
             "max_placement_error_mm": max((e for e in _placement_errors(r) if e is not None), default=None)}
            for r in ranked
        ],
    }


def plot_summary(records: list[dict], summary: dict, path: pathlib.Path) -> None:
    """Histograms of placement error, force RMS error and time per can, and the outcomes."""
    # The object API with the Agg canvas: no pyplot state and no change to the caller's backend.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cans = [c for r in records for c in _cans(r)]
    placed = [c for c in cans if c.get("placed")]
    panels = (
        ("placement error [mm]", [c.get("placement_error_mm") for c in placed]),
        ("force RMS error [N]", [c.get("force_rms_error_n") for c in cans]),
        ("time per placed can [s]", [c.get("duration_s") for c in placed]),
    )
    figure = Figure(figsize=(11, 7.5))
    FigureCanvasAgg(figure)
    axes = figure.subplots(2, 2).ravel()
    for ax, (label, values) in zip(axes, panels):
        values = [v for v in values if v is not None]
        if values:
            ax.hist(values, bins=min(40, max(5, len(values) // 5)), color="tab:blue", alpha=0.8)
            ax.axvline(float(np.median(values)), color="k", linestyle="--", label=f"median {np.median(values):.3g}")
            ax.legend(loc="upper right")
        else:
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
        ax.set_xlabel(label)
        ax.set_ylabel("cans")
    # Successes apart from the failures by outcome: an episode may end "ok" with a can not placed.
    bars = collections.Counter("all placed" if r.get("success") else _kind(r) for r in records)
    names = sorted(bars, key=lambda name: (name != "all placed", -bars[name]))
    axes[3].bar(names, [bars[name] for name in names],
                color=["tab:green" if name == "all placed" else "tab:red" for name in names])
    axes[3].set_ylabel("episodes")
    axes[3].set_xlabel("every can placed (green); the others by outcome (red)")
    rate, interval = summary["success_rate"], summary["success_rate_ci95"]
    title = f"{summary['episodes']} episodes"
    if rate is not None:
        title += f": success {100 * rate:.1f} % (95 % CI {100 * interval[0]:.1f}-{100 * interval[1]:.1f} %)"
    figure.suptitle(title)
    figure.tight_layout()
    figure.savefig(path, dpi=100)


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


def _check_resumable(out: pathlib.Path, scenario: Scenario, manifest: dict) -> None:
    saved_manifest = out / "campaign.json"
    if saved_manifest.exists():
        saved = json.loads(saved_manifest.read_text())
        for key in ("root_seed", "episode", "faults"):
            if saved.get(key) != manifest.get(key):
                raise CampaignError(f"resume: {key} is {manifest.get(key)!r} but {saved_manifest} has {saved.get(key)!r}")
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
) -> dict:
    """Run (or finish, with ``resume``) a campaign into ``out`` and return its summary.

    ``faults``: fault kinds the episodes cycle through (none: the scenario as it is)."""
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
        raise CampaignError(f"faults: {','.join(faults)!r} must name distinct kinds of {', '.join(FAULT_KINDS)} (or all)")
    if episode is None:
        episode = resolve_episode(DEFAULT_EPISODE)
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
        raise CampaignError(f"out: {out} already holds episodes.jsonl; "
                            "pass --resume to continue it or choose another --out")
    out.mkdir(parents=True, exist_ok=True)
    save_scenario(scenario, out / "scenario.yaml")
    (out / "campaign.json").write_text(json.dumps(manifest, indent=2) + "\n")

    done = read_records(jsonl, repair=True) if resume else {}
    tasks = [(i, _episode_scenario(scenario, episode_seed(root, i), faults[i % len(faults)] if faults else None))
             for i in range(episodes) if i not in done]
    workers = workers or (None if backend == "ray" and address else default_workers())
    for name in THREAD_VARIABLES:
        os.environ.setdefault(name, "1")  # a user's own setting stays
    if backend == "local":
        records = local_records(episode, tasks, min(workers, max(1, len(tasks))))
    else:
        records = ray_records(episode, tasks, workers, address)

    from tqdm import tqdm

    start = time.perf_counter()
    ran = 0
    successes = sum(bool(done[i].get("success")) for i in done if i < episodes)
    bar = tqdm(total=episodes, initial=episodes - len(tasks), unit="ep", disable=not progress, file=sys.stderr,
               dynamic_ncols=True)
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
    summary.update({
        "root_seed": root,
        "episode": manifest["episode"],
        "backend": backend,
        "workers": workers,
        "episodes_run": ran,
        "wall_s": wall,
        "episodes_per_minute": 60.0 * ran / wall if ran else None,
        "rerun": f"mobitasc run {out / 'scenario.yaml'} --seed SEED" + (" --set faults.KIND.enabled=true" if faults else ""),
        "finished": datetime.datetime.now().isoformat(timespec="seconds"),
    })
    (out / "summary.json").write_text(json.dumps(plain(summary), indent=2, allow_nan=False) + "\n")
    plot_summary(finished, summary, out / "distributions.png")
    return summary


# ----------------------------------------------------------------------------- command line
@dataclasses.dataclass
class CampaignArgs:
    """Run many randomized episodes of a scenario and summarize them."""

    scenario: Annotated[pathlib.Path | None, tyro.conf.Positional] = None
    """Scenario YAML file (default: the shipped default; with --resume: DIR/scenario.yaml)."""
    episodes: int = 100
    """Number of episodes (indices 0 .. N-1)."""
    workers: int | None = None
    """Parallel episodes (default: this machine's CPUs; with --address, the cluster's)."""
    backend: Literal["local", "ray"] = "local"
    """local: a process pool on this machine; ray: Ray tasks (pip install 'mobitasc[ray]')."""
    address: str | None = None
    """Ray cluster to join (e.g. auto or ray://host:10001); a local Ray starts without it."""
    overrides: Annotated[list[str], tyro.conf.arg(name="set"), tyro.conf.UseAppendAction] = dataclasses.field(
        default_factory=list)
    """Scenario override key.path=value (repeat --set for several)."""
    seed: int | None = None
    """Root of the episodes' seeds (default: the scenario's seed)."""
    out: pathlib.Path | None = None
    """Output directory (default runs/campaign-<time>)."""
    resume: bool = False
    """Continue the campaign in --out: run only the episodes not yet in episodes.jsonl."""
    episode: str | None = None
    """Episode function module:function (default: the pick-and-place episode; with --resume: the saved one)."""
    worst: int = 10
    """How many of the worst episodes the summary lists."""
    faults: str | None = None
    """Fault kinds the episodes cycle through: all, or some of them comma-separated (default: none;
    with --resume: the saved ones)."""
    progress: bool = True
    """Show a progress bar on stderr."""


def main(argv: list[str] | None = None) -> int:
    args = tyro.cli(CampaignArgs, args=argv, prog="mobitasc campaign")
    try:
        if args.resume and args.out is None:
            raise CampaignError("resume: name the campaign to continue with --out DIR")
        out = args.out or pathlib.Path("runs") / f"campaign-{datetime.datetime.now():%Y%m%d-%H%M%S}"
        saved = out / "campaign.json"
        scenario_path = args.scenario
        if args.resume and scenario_path is None and not args.overrides and (out / "scenario.yaml").exists():
            scenario_path = out / "scenario.yaml"
        episode_text = args.episode
        if episode_text is None:
            resumed = args.resume and saved.exists()
            episode_text = json.loads(saved.read_text())["episode"] if resumed else DEFAULT_EPISODE
        if args.faults is not None:
            faults = FAULT_KINDS if args.faults.strip() == "all" else tuple(k.strip() for k in args.faults.split(",") if k.strip())
        else:
            faults = tuple(json.loads(saved.read_text()).get("faults", ())) if args.resume and saved.exists() else ()
        scenario = load_scenario(scenario_path, args.overrides)
        summary = run_campaign(scenario, args.episodes, out, episode=resolve_episode(episode_text),
                               workers=args.workers, backend=args.backend, address=args.address,
                               root_seed=args.seed, resume=args.resume, progress=args.progress, worst=args.worst,
                               faults=faults)
    except (CampaignError, ScenarioError) as error:
        print(f"mobitasc campaign: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mobitasc campaign: interrupted; the finished episodes are in episodes.jsonl, "
              "--resume runs the rest", file=sys.stderr)
        return 130
    print(format_summary(summary, out))
    return 0


def format_summary(summary: dict, out: pathlib.Path) -> str:
    speed = summary["episodes_per_minute"] or 0.0
    head = f"episodes            {summary['episodes']} ({summary['episodes_run']} run now, {summary['wall_s']:.1f} s"
    lines = [f"{head}, {speed:.1f} per minute)"]
    if summary["success_rate"] is not None:
        low, high = summary["success_rate_ci95"]
        rate = 100 * summary["success_rate"]
        lines.append(f"success rate        {rate:.1f} % (95 % CI {100 * low:.1f} - {100 * high:.1f} %)")
    lines.append(f"outcomes            {', '.join(f'{k} {v}' for k, v in summary['outcomes'].items())}")
    if summary["can_failures"]:
        lines.append(f"cans not placed     {', '.join(f'{k} {v}' for k, v in summary['can_failures'].items())}")
    for key, unit in (("placement_error_mm", "mm"), ("force_rms_error_n", "N"), ("time_per_can_s", "s")):
        d = summary[key]
        if d["count"]:
            lines.append(f"{key:<20}median {d['p50']:.3g} {unit}, p95 {d['p95']:.3g} {unit}, max {d['max']:.3g} {unit}"
                         f" ({d['count']} cans)")
    lines.append(f"crashes, unsafe      {summary['crashes']}, {summary['unsafe']} episodes; cans lost {summary['cans_lost']}")
    for kind, counts in summary["by_fault"].items():
        lines.append(f"  {kind:<18}{counts['episodes']} episodes: crashes {counts['crashes']}, unsafe {counts['unsafe']}, "
                     f"cans lost {counts['cans_lost']}, every can placed {counts['successes']}")
    failed = [w for w in summary["worst_episodes"] if not w["success"]]
    if failed:
        lines.append("failed (seed)       " + ", ".join(f"{w['seed']} ({w['outcome']})" for w in failed[:5]))
    lines.append(f"results in {out}")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
