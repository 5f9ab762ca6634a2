"""`longhot evaluate` for HTP: B worlds stepped together on the device, one `HTPAgent` per world on the host.

Host-only. Methods (`HTP_METHODS`), by their two pluggable parts:

  htp-nearest-frontier                              F_O checkpoint (--closeness), object-nav checkpoint
                                                    (--checkpoint, agent kind "objectnav")
  htp-nearest-frontier-oracle-closeness             closeness = the training labels of the current frame
                                                    (ground truth), object-nav checkpoint
  htp-nearest-frontier-colour-nav                   F_O checkpoint, object-nav without a checkpoint
                                                    (`agent.ColourObjectNav`: colour detection + A*)
  htp-nearest-frontier-oracle-closeness-colour-nav  neither checkpoint

The loop (`evaluate_htp_pool`): the B slots run episodes of the pool in order; a slot whose episode ended
records it and starts the next episode in the same device call (continuous batching), a slot with no
episode left stays frozen and is skipped. The slots form `groups` groups stepped in turn: while the device
computes one group's step (JAX dispatches it asynchronously), the host runs the other group's agents, so
device and host work overlap. Records are those of `evaluation.evaluate` (same keys, same metrics, in
pool order) and depend only on the episode, the method, its checkpoints and the seed, not on B or groups.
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

from longhot_mjx.agents.htp.agent import (
    DELEGATE,
    ColourObjectNav,
    HTPAgent,
    HTPConfig,
    HTPObservation,
)
from longhot_mjx.env.config import TURN_LEFT, EnvConfig
from longhot_mjx.env.pool import EpisodePool, build_pool
from longhot_mjx.errors import CheckpointError, ConfigError
from longhot_mjx.evaluation.evaluate import RECORD_KEYS, summarize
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
        detections=method.colour_nav,
    )
    return HTPSetup(method, spec, params, prov)


def _check_images(what: str, resolution: int, max_depth: float, config: EnvConfig) -> None:
    if resolution != config.resolution or abs(max_depth - config.max_depth) > 1e-9:
        raise CheckpointError(
            f"{what} was trained on {resolution}x{resolution} images with depth clipped at {max_depth} m; "
            f"the evaluation renders {config.resolution}x{config.resolution} at {config.max_depth} m "
            "(set resolution / max_depth to match)"
        )


def _observation(out: dict[str, np.ndarray], j: int) -> HTPObservation:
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
) -> list[dict[str, Any]]:
    """Per-episode records (as `evaluation.evaluate.evaluate_pool`'s) of HTP method `method` on `pool`.

    Args:
      batch_size: worlds stepped at once (slots). groups: slot groups stepped in turn (see module doc).
      setup: an already loaded `make_setup` result (else loaded from `checkpoint` / `closeness`).
      stats: filled with the run's counts and timings if given.
    """
    if pool.num_objects != config.num_objects:
        raise ConfigError(
            f"episode pool has K={pool.num_objects} targets but num_objects={config.num_objects}"
        )
    if batch_size < 1 or groups < 1:
        raise ConfigError(f"batch_size and groups must be >= 1, got {batch_size} and {groups}")
    setup = setup or make_setup(method, config, checkpoint, closeness)
    htp_config = htp_config or HTPConfig(hand_capacity=config.hand_capacity, forward_step=config.forward_step)
    spec, params = setup.spec, setup.params
    colour_nav = setup.method.colour_nav
    n = pool.size
    b = min(batch_size, n)
    agents = [
        HTPAgent(htp_config, ColourObjectNav(htp_config.min_detection_pixels) if colour_nav else None)
        for _ in range(b)
    ]
    colours = np.asarray(pool.target_color)
    g_ref = np.asarray(pool.g_ref)
    key = jax.random.PRNGKey(seed)
    stats = stats if stats is not None else RunStats()
    t_start = time.perf_counter()

    parts = [p for p in np.array_split(np.arange(b), min(groups, b)) if len(p)]
    grps = [_Group(slots=p, episode=p.copy()) for p in parts]
    for g in grps:
        idx = jnp.asarray(g.slots, jnp.int32)
        g.batch, g.out = init_batch(spec, pool, params, idx, idx)
        for s in g.slots:
            agents[s].reset(colours[s])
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
                        agents[s].reset(colours[next_episode])
                        next_episode += 1
                    else:
                        g.episode[j] = -1
                    continue
                decision = agents[s].step(_observation(out, j))
                if decision.action == DELEGATE and spec.nav is None:
                    raise ConfigError(
                        "an agent delegated to object-nav but the method has no object-nav network"
                    )
                actions[j] = decision.action
                nav_target[j] = max(decision.nav_target, 0)
                nav_reset[j] = decision.nav_reset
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
                jnp.asarray(reset_ep),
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
    htp_config: HTPConfig | None = None,
    source: dict[str, Any] | None = None,
    videos: int = 0,
    video_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Build the pool of `episodes`, evaluate HTP method `method` and return the metrics document
    (`evaluation.evaluate.summarize`'s, plus the HTP config and where closeness and object-nav came from)."""
    if videos:
        raise ConfigError("episode videos (--video) are not available for HTP methods yet")
    setup = make_setup(method, config, checkpoint, closeness)
    htp_config = htp_config or HTPConfig(hand_capacity=config.hand_capacity, forward_step=config.forward_step)
    t0 = time.perf_counter()
    pool = build_pool(episodes, workers=workers)
    stats = RunStats()
    records = evaluate_htp_pool(
        method,
        pool,
        config,
        batch_size=batch_size,
        seed=seed,
        groups=groups,
        htp_config=htp_config,
        setup=setup,
        stats=stats,
    )
    doc = summarize(
        method, records, config, checkpoint=checkpoint, source=source, seconds=time.perf_counter() - t0
    )
    doc["htp"] = {
        **setup.provenance,
        "config": dataclasses.asdict(htp_config),
        "agent_steps": stats.agent_steps,
        "agent_steps_per_second": round(stats.agent_steps_per_second, 1),
        "batch": min(batch_size, pool.size),
        "groups": groups,
    }
    return doc


__all__ = [
    "HTP_METHODS",
    "HTPMethod",
    "HTPSetup",
    "RunStats",
    "evaluate_htp_episodes",
    "evaluate_htp_pool",
    "make_setup",
]
