"""Run a method on an episode set and report the paper's metrics (host loop around a jitted rollout).

Episodes run in fixed-size batches of worlds (the last batch is padded with repeats that are dropped), each
batch as one compiled `lax.while_loop` until every world is done, so the same program serves every batch.
Evaluation is deterministic: the same episodes, method, checkpoint and seed give the same records.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx import provenance
from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.metrics import METRIC_NAMES, aggregate
from longhot_mjx.env.pool import EpisodePool, build_pool
from longhot_mjx.errors import ConfigError
from longhot_mjx.evaluation.methods import env_config_run
from longhot_mjx.evaluation.rollout import (
    POOL_EPISODES,
    RECORD_KEYS,
    batch_schedule,
    check_range,
    make_rollout,
    pool_chunks,
    rollout_batch,
)
from longhot_mjx.evaluation.video import check_video_request, write_episode_videos
from longhot_mjx.files import write_json  # noqa: F401 (re-exported: commands write metrics.json with it)
from longhot_mjx.scenes.records import dataset_version


def evaluate_pool(
    method: str,
    pool: EpisodePool,
    config: EnvConfig,
    checkpoint: str | None = None,
    batch_size: int = 256,
    seed: int = 0,
    batches: Sequence[tuple[np.ndarray, int, jax.Array]] | None = None,
) -> list[dict[str, Any]]:
    """Per-episode records of `method` on every episode of `pool`.

    `batches`: the (pool indices, real count, key) to run instead of `batch_schedule(pool.size,
    batch_size, seed)` (`evaluate_episodes` passes its share of a longer schedule for each pool chunk).
    """
    policy, env = make_rollout(method, pool, config, checkpoint)
    # The env (its pool) is an argument of the program, not a constant inside it (`env.base.PoolEnv`).
    run = jax.jit(lambda env, eps, key: rollout_batch(env, policy, eps, key))
    records: list[dict[str, Any]] = []
    schedule = batch_schedule(pool.size, batch_size, seed) if batches is None else batches
    for idx, real, sub in schedule:
        out = jax.device_get(run(env, jnp.asarray(idx, jnp.int32), sub))
        for j, ep in enumerate(idx[:real]):
            rec: dict[str, Any] = {"episode_id": pool.episode_ids[ep], "scene_id": pool.scene_ids[ep]}
            rec.update({k: float(out[k][j]) for k in RECORD_KEYS})
            rec["g_ref"] = float(pool.g_ref[ep])
            records.append(rec)
    return records


def summarize(
    method: str,
    records: Sequence[dict[str, Any]],
    config: EnvConfig,
    *,
    checkpoint: str | None = None,
    source: dict[str, Any] | None = None,
    seconds: float | None = None,
) -> dict[str, Any]:
    """The metrics.json document: aggregate metrics with 95% CIs, provenance and per-episode records."""
    doc: dict[str, Any] = {
        "method": method,
        "checkpoint": checkpoint,
        "episodes": len(records),
        "commit": provenance.commit(),
        "device": provenance.device(),
        "source": source or {},
        "env_config": dataclasses.asdict(config),
    }
    doc.update(aggregate(records))
    if seconds is not None:
        doc["seconds"] = round(seconds, 2)
    doc["records"] = list(records)
    return doc


def with_range(
    source: dict[str, Any] | None,
    size: int,
    episode_range: tuple[int, int] | None,
    episodes: Sequence[Any] = (),
) -> dict:
    """`source` with ``"range": [start, stop]`` and ``"of": size`` when only a part of it ran, and the
    `episodes`' generator version as ``"dataset_version"`` (the version G_ref and G_ref^R come from)."""
    source = dict(source or {})
    version = dataset_version(episodes)
    if version is not None:
        source["dataset_version"] = version
    if episode_range is not None:
        source["range"] = [int(episode_range[0]), int(episode_range[1])]
        source["of"] = int(size)
    return source


def format_table(docs: Sequence[dict[str, Any]]) -> str:
    """A paper-style table: mean and [95% CI] per metric; percentages except Energy (a ratio)."""
    names = ("Success", "Progress", "SPL", "PPL", "Energy", "Picked", "SPL-R", "PPL-R")
    width = 21
    mw = max([22, *(len(d["method"]) + 2 for d in docs)])
    header = f"{'Method':<{mw}}{'N':>6}  " + "".join(f"{n:>{width}}" for n in names)
    lines = [header, "-" * len(header)]
    for d in docs:
        cells = []
        for k in METRIC_NAMES:
            if k not in d:  # a document from before SPL-R and PPL-R
                cells.append("—")
                continue
            m, (lo, hi) = d[k]["mean"], d[k]["ci95"]
            scale, fmt = (1.0, ".2f") if k == "energy" else (100.0, ".1f")
            cells.append(f"{scale * m:{fmt}} [{scale * lo:{fmt}},{scale * hi:{fmt}}]")
        lines.append(f"{d['method']:<{mw}}{d['episodes']:>6}  " + "".join(f"{c:>{width}}" for c in cells))
    return "\n".join(lines)


def evaluate_episodes(
    method: str,
    episodes: Sequence[Any],
    config: EnvConfig,
    *,
    checkpoint: str | None = None,
    batch_size: int = 256,
    seed: int = 0,
    workers: int = 1,
    source: dict[str, Any] | None = None,
    videos: int = 0,
    video_dir: str | Path | None = None,
    pool_episodes: int = POOL_EPISODES,
    episode_range: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Build the pool of `episodes`, evaluate `method` on it and return the metrics document.

    Episodes are pooled `pool_episodes` at a time (rounded to whole batches; the records do not depend on
    it, the batches and their keys being those of one pool of all the episodes). With `episode_range`
    (start, stop) only those episodes run, with the batches and keys of the whole evaluation, so parts
    evaluated apart (on several machines, say) give the whole run's records (`check_range`, `merge_docs`).

    With `videos` = V > 0, the first V episodes are also recorded as videos into `video_dir`
    (`evaluation.video.write_episode_videos`), listed under the document's ``"videos"``; ``"seconds"``
    counts the evaluation only.
    """
    check_video_request(videos, len(episodes), video_dir)
    t0 = time.perf_counter()
    n = len(episodes)
    schedule = list(batch_schedule(n, batch_size, seed))
    b = min(batch_size, n)
    first, last = check_range(n, episode_range, b)
    if videos and first:
        raise ConfigError("episode videos are recorded from the first episodes: not with a range from > 0")
    records: list[dict[str, Any]] = []
    chunks = [(first + a, first + z) for a, z in pool_chunks(last - first, pool_episodes, b)]
    if videos > chunks[0][1]:
        raise ConfigError(f"--video {videos} is more than the {chunks[0][1]} episodes pooled at once")
    for start, stop in chunks:
        pool = build_pool(episodes[start:stop], workers=workers)
        m = stop - start
        # This chunk's batches of the whole schedule, with its keys; indices local, padding within it.
        mine = [((idx - start) % m, real, key) for idx, real, key in schedule if start <= idx[0] < stop]
        records += evaluate_pool(method, pool, config, checkpoint=checkpoint, batches=mine)
    doc = summarize(
        method,
        records,
        env_config_run(method, config, checkpoint),  # what ran: with the checkpoint's observation settings
        checkpoint=checkpoint,
        source=with_range(source, n, episode_range, episodes),
        seconds=time.perf_counter() - t0,
    )
    if videos:  # recorded in the first chunk's pool: its batches are the evaluation's first ones
        if len(chunks) > 1:
            pool = build_pool(episodes[: chunks[0][1]], workers=workers)
        doc["videos"] = write_episode_videos(
            method,
            pool,
            config,
            videos,
            Path(video_dir),
            checkpoint=checkpoint,
            batch_size=batch_size,
            seed=seed,
            records=records,
        )
    return doc
