"""Worker processes for the per-episode host work of sampling and validation, grouped by scene.

Host-only. Sampling an episode or validating one needs its scene's grid, visibility graph and fields,
which each process builds once and caches (`scenes.field_cache.scene_cache`, `scenes.geodesics.scene_graph`),
so work is grouped by scene (`scene_chunks`) and the pool of spawned processes is kept between calls
(`run_chunks`), its caches warm; `shutdown_workers` stops it (also at interpreter exit). The results do not
depend on the number of workers: each task is a pure function of its arguments.
"""

from __future__ import annotations

import atexit
import collections
import concurrent.futures
import math
import multiprocessing
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from longhot_mjx.errors import ConfigError


def scene_chunks(keys: Sequence[Any], workers: int) -> list[list[int]]:
    """Positions ``0..len(keys)-1`` grouped by key, large groups split, largest first (load balance)."""
    groups: dict[Any, list[int]] = collections.defaultdict(list)
    for pos, key in enumerate(keys):
        groups[key].append(pos)
    limit = max(1, math.ceil(len(keys) / max(1, 2 * workers)))
    chunks = [g[i : i + limit] for g in groups.values() for i in range(0, len(g), limit)]
    return sorted(chunks, key=lambda c: (-len(c), c[0]))


def check_count(num_episodes: Any, workers: Any, start: Any = 0) -> None:
    """`ConfigError` unless the episode count and `start` are non-negative and `workers` positive ints."""

    def is_int(v: Any) -> bool:
        return not isinstance(v, bool) and isinstance(v, int | np.integer)

    if not is_int(num_episodes) or num_episodes < 0:
        raise ConfigError(f"num_episodes must be a non-negative integer, got {num_episodes!r}")
    if not is_int(workers) or workers < 1:
        raise ConfigError(f"workers must be a positive integer, got {workers!r}")
    if not is_int(start) or start < 0:
        raise ConfigError(f"start (the first episode index) must be a non-negative integer, got {start!r}")


_POOLS: dict[int, concurrent.futures.ProcessPoolExecutor] = {}


def shutdown_workers() -> None:
    """Stop the worker processes kept by `run_chunks` (also done at interpreter exit)."""
    while _POOLS:
        _, pool = _POOLS.popitem()
        pool.shutdown(wait=True, cancel_futures=True)


def _worker_pool(workers: int) -> concurrent.futures.ProcessPoolExecutor:
    """`workers` spawned processes, kept between calls (their scene caches stay warm)."""
    pool = _POOLS.get(workers)
    if pool is None:
        if not _POOLS:
            atexit.register(shutdown_workers)
        ctx = multiprocessing.get_context("spawn")
        pool = _POOLS[workers] = concurrent.futures.ProcessPoolExecutor(workers, mp_context=ctx)
    return pool


def run_chunks(
    fn: Callable[[Any], list[Any]],
    tasks: Sequence[Any],
    sizes: Sequence[int],
    workers: int,
    progress: Callable[[int], None] | None,
) -> list[list[Any]]:
    """``[fn(t) for t in tasks]``, in `workers` processes when > 1; `progress(size)` as each task is done.

    `fn` must be a module-level function. Errors are re-raised here, the first in task order; a worker
    that dies raises `concurrent.futures.process.BrokenProcessPool` instead of hanging.
    """
    results: list[list[Any] | None] = [None] * len(tasks)
    if workers <= 1 or len(tasks) <= 1:
        for i, task in enumerate(tasks):
            results[i] = fn(task)
            if progress:
                progress(sizes[i])
        return results  # type: ignore[return-value]
    pool = _worker_pool(workers)
    try:
        pending = [pool.submit(fn, task) for task in tasks]
        for i, fut in enumerate(pending):
            results[i] = fut.result()
            if progress:
                progress(sizes[i])
    except BaseException:
        # Do not leave the other tasks running: drop this pool (a later call starts a fresh one).
        _POOLS.pop(workers, None)
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    return results  # type: ignore[return-value]
