"""`longhot evaluate` for HTP: B worlds stepped together on the device, one `HTPAgent` per world on the host.

Host-only. Methods (the registry's ``htp`` family, `evaluation.registry`), by their two pluggable parts:

  htp-nearest-frontier                              F_O checkpoint (--closeness), object-nav checkpoint
                                                    (--checkpoint, agent kind "objectnav")
  htp-nearest-frontier-oracle-closeness             closeness = the training labels of the current frame
                                                    (ground truth), object-nav checkpoint
  htp-nearest-frontier-colour-nav                   F_O checkpoint, object-nav without a checkpoint
                                                    (`agent.ColourObjectNav`: colour detection + A*)
  htp-nearest-frontier-oracle-closeness-colour-nav  neither checkpoint
  htp-cnn                                           as htp-nearest-frontier, and weighted frontier
                                                    exploration by F_E's scores (--exploration)
  htp-cnn-oracle-closeness-colour-nav               F_E only
  htp-gcn, htp-gcn-oracle-closeness-colour-nav      as htp-cnn*, with the F_E GCN's Q-values over the graph
                                                    (an HTP-GCN checkpoint, carrying its F_A, as
                                                    --exploration)

Every method's step also computes the colour detections of `evaluation.htp_step`: the colour object-nav
steers by them, and every agent uses them to keep the task's objects passable on its planning map
(`agent.PassableObjectsMap`). The metrics document gets an ``"htp"`` block: where closeness, object-nav
and (HTP-CNN) the exploration scores came from, the `HTPConfig`, the agent steps and their rate, B, groups
and processes.

The method's checkpoints are loaded and checked by `evaluation.htp_setup`; the agents live in the hosts of
`evaluation.htp_hosts` (this process, or worker processes); this module is the scheduler between them and
the device. The loop (`evaluate_htp_pool`, `_run`): the B slots run episodes of the pool in order; a slot
whose episode ended records it and starts the next episode in its next device call (continuous batching), a
slot with no episode left stays frozen and is skipped. The slots form `groups` device groups, each with its
own batch state and at most one call in flight (JAX dispatches it asynchronously): while the device computes
one group's step, the host runs another group's agents, so device and host work overlap. Optionally
(`processes`), the agents live in worker processes and this process only drives the device; a group's call
then steps the slots whose agent has decided and leaves the others as they are, so no world waits for the
agents of other processes (with one call for all, the slowest of 16 processes set the pace of every step).
Records are those of `evaluation.evaluate` (same keys, same metrics, in pool order) and depend only on the
episode, the method, its checkpoints and the seed, not on B, groups or processes.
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

from longhot_mjx.agents.htp.agent import DELEGATE, HTPConfig
from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.pool import EpisodePool, build_pool
from longhot_mjx.errors import ConfigError
from longhot_mjx.evaluation.evaluate import summarize, with_range
from longhot_mjx.evaluation.htp_hosts import OBS_KEYS, AgentWorkers, Decisions, LocalAgents, ProcessAgents
from longhot_mjx.evaluation.htp_setup import HTPSetup, htp_config_for, make_setup
from longhot_mjx.evaluation.htp_step import CONTROL_ROWS, init_batch, step_controls
from longhot_mjx.evaluation.rollout import POOL_EPISODES, RECORD_KEYS, check_range, pool_chunks

_ROW = {name: i for i, name in enumerate(CONTROL_ROWS)}  # row of each per-world input of `step_controls`


@dataclasses.dataclass
class RunStats:
    """Counts of a run: agent steps (one world, one step) and device calls; seconds stepping agents in
    this process or waiting for the agent processes (`host_seconds`), waiting for the device's outputs,
    dispatching device calls, and in all; the agent processes' busy seconds, summed."""

    agent_steps: int = 0
    device_calls: int = 0
    host_seconds: float = 0.0
    wait_seconds: float = 0.0
    dispatch_seconds: float = 0.0
    seconds: float = 0.0
    worker_seconds: float = 0.0

    @property
    def agent_steps_per_second(self) -> float:
        return self.agent_steps / self.seconds if self.seconds > 0 else 0.0


def evaluate_htp_pool(
    method: str,
    pool: EpisodePool,
    config: EnvConfig,
    *,
    checkpoint: str | None = None,
    closeness: str | None = None,
    exploration: str | None = None,
    batch_size: int = 16,
    seed: int = 0,
    groups: int = 2,
    htp_config: HTPConfig | None = None,
    setup: HTPSetup | None = None,
    stats: RunStats | None = None,
    processes: int = 0,
    index_offset: int = 0,
    local_agents: LocalAgents | None = None,
    harvest: dict[int, Any] | None = None,
) -> list[dict[str, Any]]:
    """Per-episode records (as `evaluation.evaluate.evaluate_pool`'s) of HTP method `method` on `pool`.

    Args:
      batch_size: worlds stepped together (slots). groups: device groups the slots are split into (see
        `_run`): the host steps one group's agents while the device steps another group.
      setup: an already loaded `make_setup` result (else loaded from `checkpoint` / `closeness`).
      stats: filled with the run's counts and timings if given.
      processes: worker processes holding the agents (slot ``s`` in process ``s % processes``), this
        process only dispatching device calls; 0: every agent in this process. The records do not
        depend on it.
      index_offset: pool episode ``e`` is episode ``index_offset + e`` of the evaluation (keys its
        object-nav sampling), for a pool that holds a later part of the evaluated episodes.
      local_agents: the agents of the slots, made by the caller (e.g. HTP-GCN's Q-learning collection,
        whose agents record their decisions); at least ``min(batch_size, pool.size)`` slots, in this
        process (not with `processes`).
      harvest: filled at the end with slot -> the ``log`` of its agent's exploration-score source (None
        where it keeps none), from this process or the agent processes: how Q-learning's collection gets
        its decisions back from agents that live in worker processes.
    """
    if pool.num_objects != config.num_objects:
        raise ConfigError(
            f"episode pool has K={pool.num_objects} targets but num_objects={config.num_objects}"
        )
    if batch_size < 1 or groups < 1:
        raise ConfigError(f"batch_size and groups must be >= 1, got {batch_size} and {groups}")
    if processes < 0:
        raise ConfigError(f"processes must be >= 0, got {processes}")
    setup = setup or make_setup(method, config, checkpoint, closeness, exploration=exploration)
    htp_config = htp_config or htp_config_for(config)
    colour_nav, scores = setup.method.colour_nav, setup.scores
    b = min(batch_size, pool.size)
    stats = stats if stats is not None else RunStats()
    if local_agents is not None:
        if processes:
            raise ConfigError("local_agents live in this process: not with processes")
        if not set(range(b)) <= set(local_agents.agents):
            raise ConfigError(f"local_agents must hold the slots 0..{b - 1}")
    if processes == 0:
        local = local_agents or LocalAgents(range(b), htp_config, colour_nav, scores)
        records = _run(pool, setup.spec, setup.params, local, None, b, groups, seed, stats, index_offset)
        if harvest is not None:
            harvest.update(local.harvest())
        return records
    p = min(processes, b)
    workers = AgentWorkers([range(w, b, p) for w in range(p)], htp_config, colour_nav, scores)
    try:
        records = _run(pool, setup.spec, setup.params, None, workers, b, groups, seed, stats, index_offset)
        if harvest is not None:
            harvest.update(workers.harvest())
        return records
    finally:
        workers.close()


# Phases of a slot in `_run`.
_AGENT, _READY, _DEVICE, _IDLE = 0, 1, 2, 3


@dataclasses.dataclass
class _Group:
    """One device group of slots: its batch state and the call in flight (outputs, the slots it steps)."""

    slots: np.ndarray  # int (G,) slot numbers, ascending
    batch: Any = None
    flight: tuple[Any, np.ndarray] | None = None  # device outputs, rows of `slots` they answer
    call: int = -1  # the number of the call in flight (calls are numbered in the order they were sent)


def _run(
    pool,
    spec,
    params,
    local: LocalAgents | None,
    workers: AgentWorkers | None,
    b: int,
    groups: int,
    seed: int,
    stats: RunStats,
    offset: int = 0,
) -> list[dict[str, Any]]:
    """The loop of `evaluate_htp_pool`: the agents of the B slots are in this process (`local`) or in
    agent processes (`workers`, slot ``s`` in ``s % len(workers.procs)``).

    The slots form `groups` device groups of consecutive slots, each with its own batch state and at
    most one device call in flight. Each slot is in one phase: its agent is deciding (`_AGENT`), its
    decision waits for the device (`_READY`), the device is stepping it (`_DEVICE`), or it has no episode
    left (`_IDLE`). A group's call steps its ready slots (the others keep their state, `step_controls`);
    when its outputs are back, each host gets its slots of the group as one job. So while a host steps one
    group's agents the device steps another group, and with agent processes no slot waits for the
    agents of other processes: a world's step is sent as soon as its group has no call in flight. A slot
    whose episode ended records it and starts the pool's next episode in its next call (continuous
    batching). Records depend only on the episode, the method, its checkpoints and the seed.
    """
    n = pool.size
    colours = np.asarray(pool.target_color)
    g_ref = np.asarray(pool.g_ref)
    key = jax.random.PRNGKey(seed)
    t_start = time.perf_counter()
    env = spec.make_env(pool)  # the jitted steps take it as an argument: the pool is data

    n_hosts = 1 if workers is None else len(workers.procs)
    owner = np.arange(b) % n_hosts

    def host_of(s: int) -> LocalAgents | ProcessAgents:
        return local if workers is None else workers.procs[owner[s]]

    episode = np.arange(b)  # pool episode of each slot, -1 when idle
    phase = np.full(b, _DEVICE)
    controls = np.zeros((len(CONTROL_ROWS), b), np.int32)
    records: dict[int, dict[str, Any]] = {}
    next_episode = b

    grps = [_Group(slots=p) for p in np.array_split(np.arange(b), min(groups, b)) if len(p)]
    for g in grps:
        idx = jnp.asarray(g.slots, jnp.int32)
        g.batch, out = init_batch(spec, env, params, idx, idx + offset)
        g.flight = (out, np.arange(len(g.slots)))
        for s in g.slots:
            host_of(s).reset(s, colours[s], (seed, int(s) + offset))

    def route(g: _Group, out: dict[str, Any], rows: np.ndarray) -> None:
        """Record ended episodes, start the next ones, and send the other slots' observations."""
        nonlocal next_episode
        jobs: dict[int, list[int]] = {}
        for j in rows:
            s = int(g.slots[j])
            e = int(episode[s])
            if out["done"][j]:
                rec: dict[str, Any] = {"episode_id": pool.episode_ids[e], "scene_id": pool.scene_ids[e]}
                rec.update({k: float(out["metrics"][k][j]) for k in RECORD_KEYS})
                rec["g_ref"] = float(g_ref[e])
                records[e] = rec
                if next_episode < n:
                    episode[s] = next_episode
                    host_of(s).reset(s, colours[next_episode], (seed, next_episode + offset))
                    controls[:, s] = 0
                    controls[_ROW["reset"], s] = 1
                    controls[_ROW["reset_episode"], s] = next_episode
                    controls[_ROW["reset_index"], s] = next_episode + offset
                    phase[s] = _READY
                    next_episode += 1
                else:
                    episode[s], phase[s] = -1, _IDLE
                continue
            phase[s] = _AGENT
            jobs.setdefault(int(owner[s]), []).append(int(j))
        for _, js in sorted(jobs.items()):
            r = np.asarray(js, np.int64)
            host_of(int(g.slots[r[0]])).submit(g.slots[r], {k: out[k][r] for k in OBS_KEYS if k in out})

    def decided(slots: np.ndarray, decisions: Decisions) -> None:
        for s, (action, target, fresh) in zip(slots, decisions, strict=True):
            if action == DELEGATE and spec.nav is None:
                raise ConfigError("an agent delegated to object-nav but the method has no object-nav network")
            controls[:, s] = 0
            controls[_ROW["actions"], s] = action
            controls[_ROW["nav_target"], s] = max(target, 0)
            controls[_ROW["nav_reset"], s] = fresh
            phase[s] = _READY
        stats.agent_steps += len(slots)

    def fetch(g: _Group) -> None:
        assert g.flight is not None
        t0 = time.perf_counter()
        out = jax.device_get(g.flight[0])
        stats.wait_seconds += time.perf_counter() - t0
        rows, g.flight = g.flight[1], None
        route(g, out, rows)

    calls = 0
    while any(g.flight is not None for g in grps) or (phase != _IDLE).any():
        if local is not None and local.queued:  # step one group's agents while the device works
            t0 = time.perf_counter()
            decided(*local.run_one())
            stats.host_seconds += time.perf_counter() - t0
        if workers is not None:
            while (got := workers.get(block=False)) is not None:
                decided(got[0], got[1])
                stats.worker_seconds += got[2]
        for g in grps:  # send every group that can go
            if g.flight is None and (phase[g.slots] == _READY).any():
                act = phase[g.slots] == _READY
                c = controls[:, g.slots].copy()
                c[_ROW["active"]] = act
                t0 = time.perf_counter()
                g.batch, out = step_controls(spec, env, params, g.batch, jnp.asarray(c), key)
                stats.dispatch_seconds += time.perf_counter() - t0
                stats.device_calls += 1
                g.flight, g.call = (out, np.flatnonzero(act)), calls
                calls += 1
                phase[g.slots[act]] = _DEVICE
        for g in grps:  # take back what the device has done
            if g.flight is not None and g.flight[0]["done"].is_ready():
                fetch(g)
        if (local is not None and local.queued) or any(
            g.flight is None and (phase[g.slots] == _READY).any() for g in grps
        ):
            continue
        flying = [g for g in grps if g.flight is not None]
        if workers is not None and workers.outstanding:  # nothing to send: wait for a decision
            t0 = time.perf_counter()
            got = workers.get(block=not flying)
            stats.host_seconds += time.perf_counter() - t0
            if got is not None:
                decided(got[0], got[1])
                stats.worker_seconds += got[2]
                continue
        if flying:  # nothing else to do: wait for the call sent first
            fetch(min(flying, key=lambda g: g.call))
    stats.seconds += time.perf_counter() - t_start
    return [records[e] for e in range(n)]


def evaluate_htp_episodes(
    method: str,
    episodes: Sequence[Any],
    config: EnvConfig,
    *,
    checkpoint: str | None = None,
    closeness: str | None = None,
    exploration: str | None = None,
    batch_size: int = 16,
    seed: int = 0,
    workers: int = 1,
    groups: int = 2,
    processes: int = 0,
    htp_config: HTPConfig | None = None,
    source: dict[str, Any] | None = None,
    videos: int = 0,
    video_dir: str | Path | None = None,
    pool_episodes: int = POOL_EPISODES,
    episode_range: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Build the pool of `episodes`, evaluate HTP method `method` and return the metrics document
    (`evaluation.evaluate.summarize`'s, plus the HTP config and where closeness and object-nav came from).

    Episodes are pooled `pool_episodes` at a time; the records do not depend on it (an episode's keys
    come from its index in `episodes`). With `episode_range` (start, stop) only those episodes run, with
    the keys of the whole evaluation."""
    if videos:
        raise ConfigError("episode videos (--video) are not available for HTP methods yet")
    first, last = check_range(len(episodes), episode_range)
    setup = make_setup(method, config, checkpoint, closeness, exploration=exploration)
    htp_config = htp_config or htp_config_for(config)
    t0 = time.perf_counter()
    stats = RunStats()
    records: list[dict[str, Any]] = []
    for start, stop in [(first + a, first + z) for a, z in pool_chunks(last - first, pool_episodes)]:
        records += evaluate_htp_pool(
            method,
            build_pool(episodes[start:stop], workers=workers),
            config,
            batch_size=batch_size,
            seed=seed,
            groups=groups,
            htp_config=htp_config,
            setup=setup,
            stats=stats,
            processes=processes,
            index_offset=start,
        )
    doc = summarize(
        method,
        records,
        config,
        checkpoint=checkpoint,
        source=with_range(source, len(episodes), episode_range, episodes),
        seconds=time.perf_counter() - t0,
    )
    doc["htp"] = {
        **setup.provenance,
        "config": dataclasses.asdict(htp_config),
        "agent_steps": stats.agent_steps,
        "agent_steps_per_second": round(stats.agent_steps_per_second, 1),
        "batch": min(batch_size, last - first),
        "groups": groups,
        "processes": processes,
    }
    return doc


__all__ = [
    "RunStats",
    "evaluate_htp_episodes",
    "evaluate_htp_pool",
]
