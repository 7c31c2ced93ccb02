"""A campaign's episodes, run by a worker: which episode functions a campaign may run, one episode
isolated from its failures, on a local process pool whose workers die with the campaign or on Ray
(see :mod:`mobitasc.experiments.campaign`)."""

from __future__ import annotations

import collections
import concurrent.futures
import importlib
import json
import math
import multiprocessing
import os
import pathlib
import select
import signal
import threading
import time
import traceback
import typing

import numpy as np

from mobitasc.experiments.scenario import (
    Scenario,
    ScenarioError,
)
from mobitasc.processes import die_with_parent

Episode = typing.Callable[..., dict]  # episode(scenario) -> metrics; with logs, episode(scenario, out=DIR)

# The episode functions a campaign.json may name by key and --resume runs without being told again.
# Any other module:function runs only when the user names it on the command line: a campaign
# folder is data, and data that chose what to import would run whatever code it pointed to.
EPISODES = {"pick_and_place": "mobitasc.experiments.episode:run_episode"}


class CampaignError(ScenarioError):
    """A campaign that cannot start or resume; the message names the option or file at fault."""


# One episode per worker and one worker per CPU: threaded BLAS or numba pools inside the workers
# would only fight over the same cores (idle BLAS threads spin). Read by the libraries when a worker
# loads them, so they are set in this process's environment, which the workers inherit.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


# ----------------------------------------------------------------------------- one episode
def episode_name(episode: Episode) -> str:
    """The key of a shipped episode function (:data:`EPISODES`), else its ``module:function``."""
    target = f"{episode.__module__}:{episode.__qualname__}"
    return next((key for key, value in EPISODES.items() if value == target), target)


def episode_target(name: str) -> str:
    """``module:function`` of a key of :data:`EPISODES` or of a ``module:function``."""
    return EPISODES.get(name, name)


def resolve_episode(name: str) -> Episode:
    """A key of :data:`EPISODES` or a ``module:function`` (as the user gave it) to the function."""
    module_name, sep, function_name = episode_target(name).partition(":")
    if not sep or not module_name or not function_name:
        raise CampaignError(
            f"episode: {name!r} is neither a shipped episode ({', '.join(EPISODES)}) nor of the form module:function"
        )
    try:
        module = importlib.import_module(module_name)
    except ImportError as error:
        raise CampaignError(f"episode: cannot import {module_name!r}: {error}") from None
    function = getattr(module, function_name, None)
    if not callable(function):
        raise CampaignError(f"episode: {module_name!r} has no function {function_name!r}")
    return function


def read_manifest(path: pathlib.Path) -> dict:
    """``campaign.json``; an error naming the file and the key if it is not what this module writes."""
    try:
        manifest = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as error:
        raise CampaignError(f"{path}: not a campaign manifest ({type(error).__name__}: {error})") from None
    expected = {"root_seed": int, "episode": str, "faults": list}
    if not isinstance(manifest, dict):
        raise CampaignError(f"{path}: not a campaign manifest (a JSON object with {', '.join(expected)})")
    for key, kind in expected.items():
        value = manifest.get(key, [] if key == "faults" else None)
        if not isinstance(value, kind) or isinstance(value, bool):
            raise CampaignError(f"{path}: {key} is {value!r}, not a {kind.__name__}")
    if not all(isinstance(kind, str) for kind in manifest.get("faults", [])):
        raise CampaignError(f"{path}: faults is {manifest['faults']!r}, not a list of fault kinds")
    return manifest


def check_same_episode(name: str, saved: dict, path: pathlib.Path) -> None:
    """An error unless ``name`` is the episode function the manifest ``saved`` (read from ``path``) names."""
    if episode_target(saved["episode"]) != episode_target(name):
        raise CampaignError(f"resume: episode is {name!r} but {path} has {saved['episode']!r}")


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


def run_one(episode: Episode, scenario: Scenario, index: int, logs: pathlib.Path | None = None) -> dict:
    """Episode ``index`` (its seed already in ``scenario``) as a record; never raises an Exception.

    ``logs``: the folder of the campaign's episode folders; the episode writes its own (bag, run
    log, metrics) into ``logs/<index>``, and the record names it (relative to the campaign's folder)
    in ``logs`` and says in ``bag`` whether it holds an MCAP file, failed episodes included."""
    start = time.perf_counter()
    head = {"index": index, "seed": scenario.seed}
    folder = None if logs is None else logs / str(index)
    try:
        if folder is None:
            metrics = episode(scenario)
        else:
            metrics = episode(scenario, out=_fresh_folder(folder))
        if not isinstance(metrics, dict):
            raise TypeError(f"the episode function returned {type(metrics).__name__}, not a dict of metrics")
        if metrics.get("seed", scenario.seed) != scenario.seed:
            raise ValueError(f"the episode reported seed {metrics['seed']!r} for seed {scenario.seed}")
        record = {**head, **plain(metrics), **head}
        record.setdefault("wall_s", time.perf_counter() - start)
    except Exception as error:
        record = failure(
            index,
            scenario.seed,
            f"error: {type(error).__name__}: {error}",
            traceback.format_exc(),
            time.perf_counter() - start,
        )
    if folder is not None:
        record["logs"] = f"{logs.name}/{index}"
        record["bag"] = folder.is_dir() and any(folder.rglob("*.mcap"))
    return record


def _fresh_folder(path: pathlib.Path) -> pathlib.Path:
    """``path``, after moving aside what an earlier, unrecorded attempt left there (a kill mid-episode):
    the episode then writes into an empty folder, and nothing of the first attempt is deleted."""
    if path.exists():
        aside = next(
            path.with_name(f"{path.name}.interrupted-{k}")
            for k in range(1, 1_000_000)
            if not path.with_name(f"{path.name}.interrupted-{k}").exists()
        )
        path.rename(aside)
    path.mkdir(parents=True)
    return path


def failure(index: int, seed: int, outcome: str, error: str, wall_s: float | None = None) -> dict:
    return {"index": index, "seed": seed, "success": False, "outcome": outcome, "error": error, "wall_s": wall_s}


# ----------------------------------------------------------------------------- dying with the parent
# ----------------------------------------------------------------------------- backends
Task = tuple[int, Scenario]


def local_records(
    episode: Episode, tasks: list[Task], workers: int, logs: pathlib.Path | None = None
) -> typing.Iterator[dict]:
    """Records from a local process pool (see :func:`_pool`), in completion order.

    A worker that dies (a segfault, os._exit) breaks the whole pool, and every episode in flight
    fails with it. Those are re-run one at a time in a pool of their own: the one that breaks it
    again is recorded as a crash, the others finish normally, and the campaign goes on.
    """
    queue = collections.deque(tasks)
    while queue:
        suspects = yield from _pool_pass(episode, queue, workers, logs)
        for task in suspects:
            yield from _isolated(episode, task, logs)


def _pool(workers: int, episode: Episode) -> concurrent.futures.ProcessPoolExecutor:
    """A pool whose workers are forked from this process's fork server, the episode's modules loaded.

    Not fork: the parent may hold threads (tqdm's monitor, BLAS) that fork would copy half-locked.
    The fork server is a fresh, single-threaded process, started once per process: it imports the
    episode's modules (numpy, scipy, MuJoCo, numba, Pinocchio: ~1.7 s) once, where spawn imported
    them again in every worker of every pool. The workers run the same code on the same inputs as
    spawned ones, so every episode is the same bit for bit. Where there is no fork server (Windows): spawn."""
    context = multiprocessing.get_context(
        "forkserver" if "forkserver" in multiprocessing.get_all_start_methods() else "spawn"
    )
    if context.get_start_method() == "forkserver":
        context.set_forkserver_preload([__name__, episode.__module__])  # only read when the server starts
    return concurrent.futures.ProcessPoolExecutor(
        workers, mp_context=context, initializer=_worker_start, initargs=(os.getpid(),)
    )


def _worker_start(campaign: int) -> None:
    """Die with the campaign process (pid ``campaign``). The worker's parent is the fork server, which
    outlives the campaign while a worker lives (each worker holds the pipe whose end tells the
    server that its client is gone), so the parent-death signal alone would not do: a thread
    waits on the campaign's pidfd and kills the worker when it exits. Without pidfd_open (not
    Linux): the parent-death signal only, or nothing."""
    die_with_parent(os.getppid())  # a killed fork server takes its workers with it
    pidfd_open = getattr(os, "pidfd_open", None)
    if pidfd_open is None:
        return
    try:
        pidfd = pidfd_open(campaign)
    except ProcessLookupError:  # the campaign is already gone
        os.kill(os.getpid(), signal.SIGKILL)
    threading.Thread(target=_die_with, args=(pidfd,), daemon=True, name="die-with-campaign").start()


def _die_with(pidfd: int) -> None:
    select.select([pidfd], [], [])  # readable once the process has exited
    os.kill(os.getpid(), signal.SIGKILL)


def _pool_pass(episode: Episode, queue: collections.deque, workers: int, logs: pathlib.Path | None):
    """Run the queue until it is empty (returns []) or the pool breaks (returns the tasks in flight)."""
    executor = _pool(workers, episode)
    pending: dict[concurrent.futures.Future, Task] = {}
    try:
        while queue or pending:
            # A short window: an interrupt has little to cancel, and a broken pool few suspects.
            while queue and len(pending) < 2 * workers:
                try:
                    future = executor.submit(run_one, episode, queue[0][1], queue[0][0], logs)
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
                except Exception as error:
                    record = failure(
                        task[0], task[1].seed, f"error: {type(error).__name__}: {error}", traceback.format_exc()
                    )
                yield record
            if broken:
                return sorted([*broken, *pending.values()], key=lambda t: t[0])
        return []
    finally:
        executor.shutdown(wait=False, cancel_futures=True)


def _isolated(episode: Episode, task: Task, logs: pathlib.Path | None) -> typing.Iterator[dict]:
    executor = _pool(1, episode)
    try:
        record = executor.submit(run_one, episode, task[1], task[0], logs).result()
    except concurrent.futures.process.BrokenProcessPool as error:
        record = failure(task[0], task[1].seed, "crash: the worker process died", repr(error))
    except Exception as error:
        record = failure(task[0], task[1].seed, f"error: {type(error).__name__}: {error}", traceback.format_exc())
    finally:
        executor.shutdown(wait=False, cancel_futures=True)
    yield record


def ray_records(
    episode: Episode, tasks: list[Task], workers: int | None, address: str | None, logs: pathlib.Path | None = None
) -> typing.Iterator[dict]:
    """Records from Ray tasks, in completion order. Joins the cluster at ``address`` (or the one
    this process is already connected to); otherwise starts a local Ray with ``workers`` CPUs and
    stops it at the end. ``logs`` is a path on the worker's machine: with a cluster, one all its
    nodes share.

    A local Ray shares this process's fate by itself, but slowly: on Linux Ray starts its daemons
    with the parent-death signal (its "kernel fate sharing") and its workers exit with their
    raylet, while the raylet's dashboard and runtime-env agents wait for the dead GCS to time out
    (measured: all gone 61 s after a SIGKILL of the campaign, Ray 2.61). A joined cluster's
    processes are its own."""
    try:
        import ray
    except ImportError:
        raise CampaignError("backend: ray is not installed; pip install 'mobitasc[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(
            address=address, num_cpus=None if address else workers, include_dashboard=False, log_to_driver=False
        )  # episodes' own output would tear the progress bar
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
                    pending[remote.remote(episode, task[1], task[0], logs)] = task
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
