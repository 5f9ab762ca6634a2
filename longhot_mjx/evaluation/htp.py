"""`longhot evaluate` for HTP: B worlds stepped together on the device, one `HTPAgent` per world on the host.

Host-only. Methods (`HTP_METHODS`), by their two pluggable parts:

  htp-nearest-frontier                              F_O checkpoint (--closeness), object-nav checkpoint
                                                    (--checkpoint, agent kind "objectnav")
  htp-nearest-frontier-oracle-closeness             closeness = the training labels of the current frame
                                                    (ground truth), object-nav checkpoint
  htp-nearest-frontier-colour-nav                   F_O checkpoint, object-nav without a checkpoint
                                                    (`agent.ColourObjectNav`: colour detection + A*)
  htp-nearest-frontier-oracle-closeness-colour-nav  neither checkpoint

Every method's step also computes the colour detections of `evaluation.htp_step`: the colour object-nav
steers by them, and every agent uses them to keep the task's objects passable on its planning map
(`agent.PassableObjectsMap`). The metrics document gets an ``"htp"`` block: where closeness and
object-nav came from, the `HTPConfig`, the agent steps and their rate, B, groups and processes.

The loop (`evaluate_htp_pool`): the B slots run episodes of the pool in order; a slot whose episode ended
records it and starts the next episode in the same device call (continuous batching), a slot with no
episode left stays frozen and is skipped. The slots form `groups` groups stepped in turn: while the device
computes one group's step (JAX dispatches it asynchronously), the host runs the other group's agents, so
device and host work overlap. Optionally (`processes`), worker processes step a share of the agents
beside the main one; on this project's 2-core CPU that did not pay off (16 worlds, 2 groups, first 300
steps of default test episodes: 324 agent-steps/s with the agents in one process, 299 with one worker
beside it: the second core is busy with the device step), but it may where the device is a GPU and the
host has many cores. Records are those of `evaluation.evaluate` (same keys, same metrics, in pool order)
and depend only on the episode, the method, its checkpoints and the seed, not on B, groups or processes.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx.agents.htp.agent import (
    DELEGATE,
    ColourObjectNav,
    HTPAgent,
    HTPConfig,
    HTPObservation,
)
from longhot_mjx.agents.htp.astar import ControllerConfig
from longhot_mjx.env.config import TURN_LEFT, EnvConfig
from longhot_mjx.env.pool import EpisodePool, build_pool
from longhot_mjx.errors import CheckpointError, ConfigError
from longhot_mjx.evaluation.evaluate import (
    POOL_EPISODES,
    RECORD_KEYS,
    check_range,
    pool_chunks,
    summarize,
    with_range,
)
from longhot_mjx.evaluation.htp_step import StepSpec, init_batch, step_batch


@dataclasses.dataclass(frozen=True)
class HTPMethod:
    """An HTP variant: where its closeness and its object-nav actions come from."""

    name: str
    oracle_closeness: bool
    colour_nav: bool

    @property
    def needs_checkpoint(self) -> bool:
        """The object-nav checkpoint (--checkpoint) is needed."""
        return not self.colour_nav

    @property
    def needs_closeness(self) -> bool:
        """The F_O checkpoint (--closeness) is needed."""
        return not self.oracle_closeness


HTP_METHODS: dict[str, HTPMethod] = {
    m.name: m
    for m in (
        HTPMethod("htp-nearest-frontier", oracle_closeness=False, colour_nav=False),
        HTPMethod("htp-nearest-frontier-oracle-closeness", oracle_closeness=True, colour_nav=False),
        HTPMethod("htp-nearest-frontier-colour-nav", oracle_closeness=False, colour_nav=True),
        HTPMethod("htp-nearest-frontier-oracle-closeness-colour-nav", oracle_closeness=True, colour_nav=True),
    )
}


@dataclasses.dataclass(frozen=True)
class HTPSetup:
    """What a method needs on the device (`spec`, `params`) and says about itself (`provenance`)."""

    method: HTPMethod
    spec: StepSpec
    params: dict[str, Any]
    provenance: dict[str, Any]


def make_setup(
    name: str,
    config: EnvConfig,
    checkpoint: str | None = None,
    closeness: str | None = None,
    greedy_nav: bool = False,
) -> HTPSetup:
    """Load the checkpoints of HTP method `name` and check them against the task `config`.

    Raises:
      ConfigError: an unknown method, or a checkpoint given that the method does not use.
      CheckpointError: a missing checkpoint, or one trained for other images.
    """
    if name not in HTP_METHODS:
        raise ConfigError(f"unknown HTP method {name!r}; known: {', '.join(sorted(HTP_METHODS))}")
    method = HTP_METHODS[name]
    params: dict[str, Any] = {}
    prov: dict[str, Any] = {}
    closeness_config = None
    if method.needs_closeness:
        if closeness is None:
            raise CheckpointError(f"method {name!r} needs an F_O checkpoint folder (--closeness PATH)")
        from longhot_mjx.agents.htp.closeness import load_closeness

        loaded = load_closeness(closeness)
        _check_images(
            "F_O checkpoint " + str(closeness), loaded.config.resolution, loaded.config.max_depth, config
        )
        closeness_config = loaded.config
        params["closeness"] = loaded.params
        prov["closeness"] = {"checkpoint": str(closeness), "step": loaded.step}
    else:
        if closeness is not None:
            raise ConfigError(f"method {name!r} uses the oracle closeness and takes no --closeness")
        prov["closeness"] = "oracle (ground-truth labels of the current frame)"
    nav = None
    if method.needs_checkpoint:
        if checkpoint is None:
            raise CheckpointError(
                f"method {name!r} needs an object-nav checkpoint folder (--checkpoint PATH)"
            )
        from longhot_mjx.training.checkpoint import load_policy

        policy = load_policy(checkpoint, "objectnav")
        trained = policy.info.env_config
        _check_images(
            "object-nav checkpoint " + str(checkpoint), trained.resolution, trained.max_depth, config
        )
        nav = policy.network
        params["nav"] = policy.params
        prov["object_nav"] = {"checkpoint": str(checkpoint), "step": policy.info.step, "greedy": greedy_nav}
    else:
        if checkpoint is not None:
            raise ConfigError(f"method {name!r} uses the colour object-nav and takes no --checkpoint")
        prov["object_nav"] = "colour detection + A* (no checkpoint)"
    spec = StepSpec(
        env=config,
        closeness=closeness_config,
        nav=nav,
        greedy_nav=greedy_nav,
        detections=True,  # the colour object-nav, and the objects the planner treats as passable
    )
    return HTPSetup(method, spec, params, prov)


def htp_config_for(config: EnvConfig) -> HTPConfig:
    """The default `HTPConfig` with the task's hand capacity and motion."""
    controller = ControllerConfig(
        forward_step=config.forward_step, turn_degrees=config.turn_degrees, mark_collisions=False
    )
    return HTPConfig(
        hand_capacity=config.hand_capacity, forward_step=config.forward_step, controller=controller
    )


def _check_images(what: str, resolution: int, max_depth: float, config: EnvConfig) -> None:
    if resolution != config.resolution or abs(max_depth - config.max_depth) > 1e-9:
        raise CheckpointError(
            f"{what} was trained on {resolution}x{resolution} images with depth clipped at {max_depth} m; "
            f"the evaluation renders {config.resolution}x{config.resolution} at {config.max_depth} m "
            "(set resolution / max_depth to match)"
        )


def host_observation(out: dict[str, np.ndarray], j: int) -> HTPObservation:
    """The `HTPObservation` of row `j` of a batch step's host outputs (`evaluation.htp_step.HOST_KEYS`)."""
    det = out.get("detections")
    return HTPObservation(
        depth=out["depth"][j],
        odometry=out["odometry"][j],
        hand=out["hand"][j],
        goal_state=out["goal_state"][j],
        closeness=out["closeness"][j],
        collided=bool(out["collided"][j]),
        detections=None if det is None else det[j],
    )


_OBS_KEYS = ("depth", "odometry", "hand", "goal_state", "closeness", "collided", "detections")


def make_agent(htp_config: HTPConfig, colour_nav: bool) -> HTPAgent:
    """One world's `HTPAgent`: colour object-nav, or delegation to the batch step's object-nav policy."""
    return HTPAgent(htp_config, ColourObjectNav(htp_config.min_detection_pixels) if colour_nav else None)


class _Agents:
    """The agents of some slots, stepped in this process: `submit` steps them, `collect` returns decisions."""

    def __init__(self, slots: Sequence[int], htp_config: HTPConfig, colour_nav: bool):
        self.agents = {int(s): make_agent(htp_config, colour_nav) for s in slots}
        self._done: list[tuple[int, int, bool]] = []

    def reset(self, slot: int, colours: np.ndarray) -> None:
        self.agents[int(slot)].reset(colours)

    def submit(self, slots: Sequence[int], obs: dict[str, np.ndarray]) -> None:
        self._done = _step_agents(self.agents, slots, obs)

    def collect(self) -> list[tuple[int, int, bool]]:
        return self._done

    def close(self) -> None:
        pass


def _step_agents(agents: dict[int, HTPAgent], slots: Sequence[int], obs: dict[str, np.ndarray]):
    out = []
    for j, s in enumerate(slots):
        d = agents[int(s)].step(host_observation(obs, j))
        out.append((d.action, d.nav_target, d.nav_reset))
    return out


def _agent_process(conn, slots: Sequence[int], htp_config: HTPConfig, colour_nav: bool) -> None:
    """A worker process holding the agents of `slots` (see `_ProcessAgents`)."""
    import traceback

    # One thread each: the agent processes already fill the cores, and OpenCV's pool of one thread per
    # core in every one of them would contend for the cores on the map operations.
    cv2.setNumThreads(1)
    agents = _Agents(slots, htp_config, colour_nav)
    conn.send(("ready", None))
    while True:
        msg = conn.recv()
        if msg is None:
            return
        resets, step_slots, obs = msg
        try:
            for slot, colours in resets:
                agents.reset(slot, colours)
            agents.submit(step_slots, obs)
            conn.send(("ok", agents.collect()))
        except Exception:  # report to the parent, which raises
            conn.send(("error", traceback.format_exc()))


class _ProcessAgents:
    """The agents of some slots in a worker process (spawned: the parent runs JAX's threads)."""

    def __init__(self, slots: Sequence[int], htp_config: HTPConfig, colour_nav: bool):
        import multiprocessing

        ctx = multiprocessing.get_context("spawn")
        self._conn, child = ctx.Pipe()
        self._proc = ctx.Process(
            target=_agent_process, args=(child, list(map(int, slots)), htp_config, colour_nav), daemon=True
        )
        self._proc.start()
        self._resets: list[tuple[int, np.ndarray]] = []

    def wait_ready(self) -> None:
        """Block until the worker has imported its modules and built its agents."""
        status, _ = self._conn.recv()
        if status != "ready":
            raise RuntimeError("an HTP agent process did not start")

    def reset(self, slot: int, colours: np.ndarray) -> None:
        self._resets.append((int(slot), np.asarray(colours)))

    def submit(self, slots: Sequence[int], obs: dict[str, np.ndarray]) -> None:
        self._conn.send((self._resets, list(map(int, slots)), obs))
        self._resets = []

    def collect(self) -> list[tuple[int, int, bool]]:
        status, value = self._conn.recv()
        if status != "ok":
            raise RuntimeError(f"an HTP agent process failed:\n{value}")
        return value

    def close(self) -> None:
        try:
            self._conn.send(None)
        except (BrokenPipeError, OSError):
            pass
        self._proc.join(timeout=5)
        if self._proc.is_alive():
            self._proc.terminate()


@dataclasses.dataclass
class _Group:
    """One group of slots: its pool episodes, device batch and pending outputs."""

    slots: np.ndarray  # int (G,) slot numbers
    batch: Any = None
    out: Any = None
    episode: np.ndarray | None = None  # int (G,) evaluation index of each slot's episode, -1 when idle


@dataclasses.dataclass
class RunStats:
    """Counts of a run: agent steps (one world, one step); seconds in the agents, waiting for the device's
    outputs, dispatching device calls, and in all."""

    agent_steps: int = 0
    device_calls: int = 0
    host_seconds: float = 0.0
    wait_seconds: float = 0.0
    dispatch_seconds: float = 0.0
    seconds: float = 0.0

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
    batch_size: int = 16,
    seed: int = 0,
    groups: int = 2,
    htp_config: HTPConfig | None = None,
    setup: HTPSetup | None = None,
    stats: RunStats | None = None,
    processes: int = 0,
    index_offset: int = 0,
) -> list[dict[str, Any]]:
    """Per-episode records (as `evaluation.evaluate.evaluate_pool`'s) of HTP method `method` on `pool`.

    Args:
      batch_size: worlds stepped at once (slots). groups: slot groups stepped in turn (see module doc).
      setup: an already loaded `make_setup` result (else loaded from `checkpoint` / `closeness`).
      stats: filled with the run's counts and timings if given.
      processes: worker processes that step a share of the agents beside this one (slot ``s`` goes to
        process ``s % (processes + 1)``, 0 being this one); the records do not depend on it.
      index_offset: pool episode ``e`` is episode ``index_offset + e`` of the evaluation (keys its
        object-nav sampling), for a pool that holds a later part of the evaluated episodes.
    """
    if pool.num_objects != config.num_objects:
        raise ConfigError(
            f"episode pool has K={pool.num_objects} targets but num_objects={config.num_objects}"
        )
    if batch_size < 1 or groups < 1:
        raise ConfigError(f"batch_size and groups must be >= 1, got {batch_size} and {groups}")
    setup = setup or make_setup(method, config, checkpoint, closeness)
    htp_config = htp_config or htp_config_for(config)
    spec, params = setup.spec, setup.params
    colour_nav = setup.method.colour_nav
    n = pool.size
    b = min(batch_size, n)
    if processes < 0:
        raise ConfigError(f"processes must be >= 0, got {processes}")
    owners = processes + 1
    hosts: list[_Agents | _ProcessAgents] = [_Agents(range(0, b, owners), htp_config, colour_nav)]
    cv2_threads = cv2.getNumThreads()
    if processes > 0:
        cv2.setNumThreads(1)  # this process's agents beside the agent processes: one thread each, as theirs
    try:
        workers = [_ProcessAgents(range(w, b, owners), htp_config, colour_nav) for w in range(1, owners)]
        hosts += workers
        for w in workers:
            w.wait_ready()
        stats = stats if stats is not None else RunStats()
        return _run(pool, spec, params, hosts, b, groups, seed, stats, index_offset)
    finally:
        for h in hosts:
            h.close()
        cv2.setNumThreads(cv2_threads)


def _run(
    pool, spec, params, hosts, b: int, groups: int, seed: int, stats: RunStats, offset: int = 0
) -> list[dict[str, Any]]:
    """The loop of `evaluate_htp_pool` over `hosts` (agents of slot ``s`` in ``hosts[s % len(hosts)]``)."""
    owners = len(hosts)
    n = pool.size
    colours = np.asarray(pool.target_color)
    g_ref = np.asarray(pool.g_ref)
    key = jax.random.PRNGKey(seed)
    t_start = time.perf_counter()

    parts = [p for p in np.array_split(np.arange(b), min(groups, b)) if len(p)]
    grps = [_Group(slots=p, episode=p.copy()) for p in parts]
    for g in grps:
        idx = jnp.asarray(g.slots, jnp.int32)
        g.batch, g.out = init_batch(spec, pool, params, idx, idx + offset)
        for s in g.slots:
            hosts[s % owners].reset(s, colours[s])
    next_episode = b
    records: dict[int, dict[str, Any]] = {}

    while any((g.episode >= 0).any() for g in grps):
        for g in grps:
            if not (g.episode >= 0).any():
                continue
            t0 = time.perf_counter()
            out = jax.device_get(g.out)
            stats.wait_seconds += time.perf_counter() - t0
            t0 = time.perf_counter()
            m = len(g.slots)
            actions = np.full(m, TURN_LEFT, np.int32)
            nav_target = np.zeros(m, np.int32)
            nav_reset = np.zeros(m, bool)
            reset = np.zeros(m, bool)
            reset_ep = np.zeros(m, np.int32)
            jobs: list[list[int]] = [[] for _ in hosts]  # rows of `out` each host steps
            for j, s in enumerate(g.slots):
                e = int(g.episode[j])
                if e < 0:
                    continue
                if out["done"][j]:
                    rec: dict[str, Any] = {"episode_id": pool.episode_ids[e], "scene_id": pool.scene_ids[e]}
                    rec.update({k: float(out["metrics"][k][j]) for k in RECORD_KEYS})
                    rec["g_ref"] = float(g_ref[e])
                    records[e] = rec
                    if next_episode < n:
                        g.episode[j] = next_episode
                        reset[j], reset_ep[j] = True, next_episode
                        hosts[s % owners].reset(s, colours[next_episode])
                        next_episode += 1
                    else:
                        g.episode[j] = -1
                    continue
                jobs[s % owners].append(j)
            for w in (*range(1, owners), 0):  # the workers first: this process steps its share meanwhile
                rows = np.asarray(jobs[w], np.int64)
                obs = {k: out[k][rows] for k in _OBS_KEYS if k in out}
                hosts[w].submit(g.slots[rows], obs)
            for w in range(owners):
                for j, (action, target, fresh) in zip(jobs[w], hosts[w].collect(), strict=True):
                    if action == DELEGATE and spec.nav is None:
                        raise ConfigError(
                            "an agent delegated to object-nav but the method has no object-nav network"
                        )
                    actions[j], nav_target[j], nav_reset[j] = action, max(target, 0), fresh
                    stats.agent_steps += 1
            stats.host_seconds += time.perf_counter() - t0
            if not (g.episode >= 0).any():
                continue
            t0 = time.perf_counter()
            g.batch, g.out = step_batch(
                spec,
                pool,
                params,
                g.batch,
                jnp.asarray(actions),
                jnp.asarray(nav_target),
                jnp.asarray(nav_reset),
                jnp.asarray(reset),
                jnp.asarray(reset_ep),
                jnp.asarray(reset_ep + offset),
                key,
            )
            stats.dispatch_seconds += time.perf_counter() - t0
            stats.device_calls += 1
    stats.seconds += time.perf_counter() - t_start
    return [records[e] for e in range(n)]


def evaluate_htp_episodes(
    method: str,
    episodes: Sequence[Any],
    config: EnvConfig,
    *,
    checkpoint: str | None = None,
    closeness: str | None = None,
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
    setup = make_setup(method, config, checkpoint, closeness)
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
        source=with_range(source, len(episodes), episode_range),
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
    "HTP_METHODS",
    "HTPMethod",
    "HTPSetup",
    "RunStats",
    "evaluate_htp_episodes",
    "evaluate_htp_pool",
    "htp_config_for",
    "make_setup",
]
