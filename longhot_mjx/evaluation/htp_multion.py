"""`longhot evaluate` for HTP on m-ON: B MultiON worlds on the device, one `MultiONHTPAgent` per world.

Host-only. The methods are the transport HTP variants (`evaluation.htp_methods`) with the suffix
``-multion``; each loads its checkpoints as the transport one does (`evaluation.htp.make_setup`: F_O from
``--closeness`` unless oracle closeness, the object-nav policy from ``--checkpoint`` unless colour
object-nav) and runs them on the m-ON batch step (`evaluation.htp_multion_step`).

The loop is synchronous: every call steps all B slots; a slot whose episode ended records it and starts
the pool's next episode in the same call (continuous batching), and a slot with no episode left is idle.
The object-nav policy samples with a key per world from (seed, the episode's evaluation index, its step),
so a record depends only on the episode, the method, its checkpoints and the seed, not on B or on how the
episodes are pooled. Records have the keys of `evaluation.multion` (`env.multion.RECORD_NAMES`), plus
``g_ref`` and the ids; the document gets an ``"htp"`` block (closeness and object-nav sources, F_O^th, the
`HTPConfig`, the agent steps and their rate).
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
from longhot_mjx.agents.htp.agent import ColourObjectNav, HTPConfig, HTPObservation
from longhot_mjx.agents.htp.multion import MULTION_THRESHOLD, MultiONHTPAgent
from longhot_mjx.env.multion import RECORD_NAMES, MultiONConfig
from longhot_mjx.env.multion_pool import MultiONPool, build_multion_pool
from longhot_mjx.errors import ConfigError
from longhot_mjx.evaluation.evaluate import with_range
from longhot_mjx.evaluation.htp import htp_config_for, make_setup
from longhot_mjx.evaluation.htp_multion_step import MultiONStepSpec, init_multion_batch, step_multion_batch
from longhot_mjx.evaluation.multion import aggregate_multion
from longhot_mjx.evaluation.rollout import POOL_EPISODES, check_range, pool_chunks

SUFFIX = "-multion"


@dataclasses.dataclass(frozen=True)
class MultiONHTPSetup:
    """A method's device side (`spec`, `params`), its agents' config and its provenance."""

    name: str
    colour_nav: bool
    spec: MultiONStepSpec
    params: dict[str, Any]
    htp_config: HTPConfig
    provenance: dict[str, Any]
    scores: Any = None


def make_multion_setup(
    name: str,
    config: MultiONConfig,
    checkpoint: str | None = None,
    closeness: str | None = None,
    threshold: float = MULTION_THRESHOLD,
    exploration: str | None = None,
    htp_sets: Sequence[str] = (),
) -> MultiONHTPSetup:
    """Load the checkpoints of HTP method `name` (``htp-...-multion``) for the m-ON task `config`.

    Raises:
      ConfigError / CheckpointError: as `evaluation.htp.make_setup`.
    """
    if not name.endswith(SUFFIX):
        raise ConfigError(f"{name!r} is not an HTP method of m-ON (they end in {SUFFIX!r})")
    base = make_setup(
        name[: -len(SUFFIX)], config.rules_config(), checkpoint, closeness, exploration=exploration
    )
    spec = MultiONStepSpec(
        env=config,
        closeness=base.spec.closeness,
        oracle_sampling=base.spec.oracle_sampling,
        label_range=base.spec.label_range,
        nav=base.spec.nav,
        greedy_nav=base.spec.greedy_nav,
        exploration=base.spec.exploration,
        autoencoder=base.spec.autoencoder,
    )
    # F_O^th of m-ON unless ``--set htp.closeness_threshold=...`` says otherwise.
    htp = htp_config_for(config.rules_config(), [f"closeness_threshold={threshold}", *htp_sets])
    prov = {**base.provenance, "closeness_threshold": htp.closeness_threshold}
    return MultiONHTPSetup(name, base.method.colour_nav, spec, base.params, htp, prov, base.scores)


def _agent(setup: MultiONHTPSetup) -> MultiONHTPAgent:
    cfg = setup.htp_config
    nav = ColourObjectNav(cfg.min_detection_pixels) if setup.colour_nav else None
    # HTP-CNN's `FrameExplorationScores` or HTP-GCN's `GCNScoresFactory` (`evaluation.htp_setup`).
    return MultiONHTPAgent(cfg, nav, setup.scores() if setup.scores is not None else None)


def _observation(out: dict[str, np.ndarray], j: int) -> HTPObservation:
    fe, z = out.get("exploration"), out.get("latent")
    return HTPObservation(
        depth=out["depth"][j],
        odometry=out["odometry"][j],
        hand=np.zeros(0),
        goal_state=np.zeros(0),
        closeness=out["closeness"][j],
        collided=bool(out["collided"][j]),
        detections=out["detections"][j],
        exploration=None if fe is None else fe[j],
        latent=None if z is None else z[j],
    )


def evaluate_htp_multion_pool(
    setup: MultiONHTPSetup, pool: MultiONPool, batch_size: int = 16, seed: int = 0, index_offset: int = 0
) -> tuple[list[dict[str, Any]], int]:
    """(records in pool order, agent steps) of the method of `setup` on every episode of `pool`.

    Pool episode ``e`` is episode ``index_offset + e`` of the evaluation (it keys its sampling).
    """
    n = pool.size
    b = min(batch_size, n)
    colours = np.asarray(pool.target_color)
    g_ref = np.asarray(pool.g_ref)
    key = jax.random.PRNGKey(seed)
    agents = [_agent(setup) for _ in range(b)]
    episode = np.arange(b)  # pool episode of each slot, -1 when idle
    for s in range(b):
        agents[s].reset(colours[s])
    idx = jnp.arange(b, dtype=jnp.int32)
    batch, out = init_multion_batch(setup.spec, pool, setup.params, idx, idx + index_offset)
    records: dict[int, dict[str, Any]] = {}
    next_episode, steps = b, 0
    while True:
        out = jax.device_get(out)
        controls = np.zeros((6, b), np.int32)  # actions, nav_target, nav_reset, reset, episode, index
        controls[1] = -1
        for s in range(b):
            e = int(episode[s])
            if e < 0:
                continue
            if out["done"][s]:
                rec: dict[str, Any] = {"episode_id": pool.episode_ids[e], "scene_id": pool.scene_ids[e]}
                rec.update({k: float(out["metrics"][k][s]) for k in RECORD_NAMES})
                rec["g_ref"] = float(g_ref[e])
                records[e] = rec
                if next_episode < n:
                    episode[s] = next_episode
                    agents[s].reset(colours[next_episode])
                    controls[3:, s] = (1, next_episode, next_episode + index_offset)
                    next_episode += 1
                else:
                    episode[s] = -1
                continue
            d = agents[s].step(_observation(out, s), int(out["current"][s]))
            controls[:3, s] = (d.action, d.nav_target, int(d.nav_reset))
            steps += 1
        if (episode < 0).all():
            break
        c = jnp.asarray(controls)
        batch, out = step_multion_batch(
            setup.spec, pool, setup.params, batch, c[0], c[1], c[2] != 0, c[3] != 0, c[4], c[5], key
        )
    return [records[e] for e in range(n)], steps


def evaluate_htp_multion_episodes(
    name: str,
    episodes: Sequence[Any],
    config: MultiONConfig,
    *,
    checkpoint: str | None = None,
    closeness: str | None = None,
    exploration: str | None = None,
    htp_sets: Sequence[str] = (),
    batch_size: int = 16,
    seed: int = 0,
    workers: int = 1,
    source: dict[str, Any] | None = None,
    pool_episodes: int = POOL_EPISODES,
    episode_range: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Evaluate HTP method `name` on m-ON `episodes` -> the metrics document (``"htp"`` block included)."""
    if not episodes:
        raise ConfigError("no episodes to evaluate")
    config = dataclasses.replace(config, num_objects=int(episodes[0].num_objects))
    setup = make_multion_setup(
        name, config, checkpoint, closeness, exploration=exploration, htp_sets=htp_sets
    )
    t0 = time.perf_counter()
    n = len(episodes)
    first, last = check_range(n, episode_range)
    records: list[dict[str, Any]] = []
    steps = 0
    for start, stop in [(first + a, first + z) for a, z in pool_chunks(last - first, pool_episodes)]:
        pool = build_multion_pool(episodes[start:stop], workers=workers)
        recs, k = evaluate_htp_multion_pool(setup, pool, batch_size, seed, index_offset=start)
        records += recs
        steps += k
    seconds = time.perf_counter() - t0
    doc: dict[str, Any] = {
        "task": "multion",
        "method": name,
        "checkpoint": checkpoint,
        "episodes": len(records),
        "commit": provenance.commit(),
        "device": provenance.device(),
        "source": with_range(source, n, episode_range),
        "env_config": dataclasses.asdict(config),
    }
    doc.update(aggregate_multion(records))
    doc["seconds"] = round(seconds, 2)
    doc["htp"] = {
        **setup.provenance,
        "htp_config": dataclasses.asdict(setup.htp_config),
        "agent_steps": steps,
        "agent_steps_per_second": round(steps / max(seconds, 1e-9), 1),
        "batch": min(batch_size, n),
    }
    doc["records"] = records
    return doc


__all__ = [
    "MultiONHTPSetup",
    "evaluate_htp_multion_episodes",
    "evaluate_htp_multion_pool",
    "make_multion_setup",
]
