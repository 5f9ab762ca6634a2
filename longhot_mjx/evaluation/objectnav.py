"""Evaluation of HTP's object-nav policy on its own task: one navigation to each object of each episode.

For every episode and every one of its K + 2 objects (targets, container, goal) that does not already lie
within the success distance of the start, the policy of an ``objectnav`` checkpoint navigates from the start
pose in `ObjectNavEnv`, configured as in training (the checkpoint's `ObjectNavConfig`), until it reaches the
object or runs out of steps. The tasks run in fixed-size batches of worlds, each batch one compiled
`lax.while_loop` (the last padded with repeats that are dropped); actions are sampled with the batch's key,
so the same episodes, checkpoint, batch size and seed give the same records.

Records: ``episode_id``, ``scene_id``, ``object`` (index 0..K+1), ``object_name``, and the env's metrics
``success``, ``spl``, ``distance_to_target`` (geodesic, m, at the end), ``path_length`` (m), ``steps``.
The document aggregates ``success`` (Wilson interval) and ``spl`` (normal interval). Host loop; the rollout
is jitted.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx import provenance
from longhot_mjx.env.metrics import mean_ci95
from longhot_mjx.env.objectnav import METRIC_NAMES, ObjectNavEnv, near_start
from longhot_mjx.env.pool import EpisodePool, build_pool
from longhot_mjx.evaluation.rollout import batch_schedule
from longhot_mjx.scenes.records import dataset_version

#: Aggregated metrics of an object-nav evaluation (each record holds all of `METRIC_NAMES`).
NAV_TABLE = ("success", "spl")


def object_names(num_objects: int) -> list[str]:
    """Names of an episode's K + 2 objects in object-index order."""
    return [f"target {k}" for k in range(num_objects)] + ["container", "goal"]


def navigation_tasks(pool: EpisodePool, success_distance: float) -> np.ndarray:
    """int32 (T, 2) (pool episode, object index) of every object farther than `success_distance` (planar)
    from its episode's start (the env's `near_start` rule), in episode order then object order (host)."""
    near = jax.vmap(lambda ep: near_start(pool, ep, success_distance))(jnp.arange(pool.size))
    return np.argwhere(~np.asarray(near)).astype(np.int32)


def _rollout(env: ObjectNavEnv, loaded: Any, tasks: jnp.ndarray, key: jax.Array) -> dict[str, jnp.ndarray]:
    """Run the worlds of `tasks` (B, 2) to the end; each metric of `METRIC_NAMES`, (B,)."""
    b = tasks.shape[0]
    key, k_reset = jax.random.split(key)
    state = jax.vmap(env.reset_to)(tasks[:, 0], jax.random.split(k_reset, b), tasks[:, 1])

    def cond(carry):
        return ~jnp.all(carry[0].pipeline_state.done)

    def body(carry):
        state, pcarry, key = carry
        key, sub = jax.random.split(key)
        actions, pcarry = loaded.act(pcarry, state.obs, state.pipeline_state.world.step == 0, sub)
        return jax.vmap(env.step)(state, actions), pcarry, key

    state, _, _ = jax.lax.while_loop(cond, body, (state, loaded.initial_carry(b), key))
    return {k: state.metrics[k] for k in METRIC_NAMES}


def evaluate_objectnav_pool(
    pool: EpisodePool, checkpoint: str, batch_size: int = 256, seed: int = 0
) -> tuple[list[dict[str, Any]], dict[str, Any]]:
    """Records of the object-nav policy of `checkpoint` on every navigation task of `pool`, and the
    `ObjectNavConfig` (as a dict) it ran with."""
    from longhot_mjx.errors import CheckpointError
    from longhot_mjx.training.checkpoint import load_policy
    from longhot_mjx.training.run import latest_checkpoint

    loaded = load_policy(str(latest_checkpoint(checkpoint)), "objectnav")
    config = loaded.info.env_config
    env = ObjectNavEnv(pool, config)
    tasks = navigation_tasks(pool, config.success_distance)
    if len(tasks) == 0:
        raise CheckpointError(
            "no navigation task: every object lies within the success distance of its start"
        )
    run = jax.jit(lambda env, t, key: _rollout(env, loaded, t, key))  # the pool as data, not a constant
    names = object_names(pool.num_objects)
    records: list[dict[str, Any]] = []
    for idx, real, key in batch_schedule(len(tasks), batch_size, seed):
        out = jax.device_get(run(env, jnp.asarray(tasks[idx]), key))
        for j in range(real):
            ep, obj = (int(v) for v in tasks[idx[j]])
            records.append(
                {
                    "episode_id": pool.episode_ids[ep] if pool.episode_ids else str(ep),
                    "scene_id": pool.scene_ids[ep] if pool.scene_ids else "",
                    "object": obj,
                    "object_name": names[obj],
                    **{k: float(out[k][j]) for k in METRIC_NAMES},
                }
            )
    return records, dataclasses.asdict(config)


def with_version(source: dict[str, Any] | None, episodes: Sequence[Any]) -> dict[str, Any]:
    """`source` with the `episodes`' dataset version as ``"dataset_version"`` (when they carry one)."""
    version = dataset_version(episodes)
    return {**(source or {}), **({"dataset_version": version} if version is not None else {})}


def evaluate_objectnav_episodes(
    episodes: Sequence[Any],
    checkpoint: str,
    *,
    batch_size: int = 256,
    seed: int = 0,
    workers: int = 1,
    source: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Build the pool of `episodes`, evaluate the object-nav checkpoint on it; the metrics document."""
    t0 = time.perf_counter()
    pool = build_pool(list(episodes), workers=workers)
    records, config = evaluate_objectnav_pool(pool, checkpoint, batch_size, seed)
    doc: dict[str, Any] = {
        "method": "objectnav",
        "checkpoint": checkpoint,
        "episodes": len(episodes),
        "tasks": len(records),
        "commit": provenance.commit(),
        "device": provenance.device(),
        "source": with_version(source, episodes),
        "env_config": config,
    }
    doc.update({k: mean_ci95([r[k] for r in records], binary=k == "success") for k in NAV_TABLE})
    doc["by_object"] = {
        kind: {k: mean_ci95([r[k] for r in group], binary=k == "success") for k in NAV_TABLE}
        | {"tasks": len(group)}
        for kind, group in _by_kind(records).items()
    }
    doc["seconds"] = round(time.perf_counter() - t0, 2)
    doc["records"] = records
    return doc


def _by_kind(records: Sequence[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    groups: dict[str, list[dict[str, Any]]] = {"target": [], "container": [], "goal": []}
    for r in records:
        groups["target" if r["object_name"].startswith("target") else r["object_name"]].append(r)
    return {k: v for k, v in groups.items() if v}


def format_objectnav_table(doc: dict[str, Any]) -> str:
    """Success and SPL (percent, [95% CI]) over all tasks and by kind of object."""
    rows = [("all", doc["tasks"], doc)] + [(k, v["tasks"], v) for k, v in doc["by_object"].items()]
    lines = [f"{'objectnav':<12}{'tasks':>7}{'Success':>22}{'SPL':>22}", "-" * 63]
    for name, n, d in rows:
        cells = "".join(
            f"{100 * d[k]['mean']:>8.1f} [{100 * d[k]['ci95'][0]:.1f},{100 * d[k]['ci95'][1]:.1f}]".rjust(22)
            for k in NAV_TABLE
        )
        lines.append(f"{name:<12}{n:>7}{cells}")
    return "\n".join(lines)
