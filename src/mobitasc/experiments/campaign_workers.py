"""A campaign's episodes, run by a worker: one episode isolated from its failures, on a local
process pool or on Ray (see :mod:`mobitasc.experiments.campaign`)."""

from __future__ import annotations

import collections
import concurrent.futures
import importlib
import math
import multiprocessing
import time
import traceback
import typing

import numpy as np

from mobitasc.experiments.scenario import (
    Scenario,
    ScenarioError,
)

Episode = typing.Callable[[Scenario], dict]


class CampaignError(ScenarioError):
    """A campaign that cannot start or resume; the message names the option or file at fault."""


# One episode per worker and one worker per CPU: threaded BLAS or numba pools inside the workers
# would only fight over the same cores (idle BLAS threads spin). Read by the libraries when a worker
# loads them, so they are set in this process's environment, which the workers inherit.
THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS")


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
    except Exception as error:
        return failure(
            index,
            scenario.seed,
            f"error: {type(error).__name__}: {error}",
            traceback.format_exc(),
            time.perf_counter() - start,
        )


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


def _isolated(episode: Episode, task: Task) -> typing.Iterator[dict]:
    executor = _pool(1)
    try:
        record = executor.submit(run_one, episode, task[1], task[0]).result()
    except concurrent.futures.process.BrokenProcessPool as error:
        record = failure(task[0], task[1].seed, "crash: the worker process died", repr(error))
    except Exception as error:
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
