"""Train HTP-GCN's F_E by Q-learning on HTP episodes of the training split played in the simulator.

    python -m longhot_mjx.evaluation.gcn_train --config configs/train/gcn.yaml --out DIR [key=value ...]

Each of ``rounds`` rounds plays ``episodes_per_round`` new training-split episodes (default level, K = 4,
at most ``max_episode_steps`` steps each) with HTP's evaluation loop (`evaluation.htp.evaluate_htp_pool`:
the batch step renders and encodes every frame with F_A inside jit) and agents whose explore module is
weighted by the current GCN acting epsilon-greedily (`agents.htp.gcn_scores.GraphExplorationScores`), with
the oracle closeness and the colour object-nav (no other learned part in the loop); their decisions and
r^e rewards become transitions (`training.gcn.EpisodeLog`) in the replay buffer, then
``updates_per_round`` jitted Q-learning updates follow (`training.gcn.make_update`). The result is
``DIR/checkpoint`` (an HTP-GCN checkpoint carrying its F_A, `agents.htp.gcn_checkpoint`) and
``DIR/metrics.json`` (the TD loss and mean Q along the updates, what the collection saw, provenance).
Same config and seed, same result (the epsilon draws are seeded per round and slot).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import jax
import numpy as np

from longhot_mjx.agents.htp.autoencoder import load_autoencoder
from longhot_mjx.agents.htp.gcn import init_gcn
from longhot_mjx.agents.htp.gcn_checkpoint import save_gcn
from longhot_mjx.agents.htp.gcn_scores import GraphExplorationScores
from longhot_mjx.config import to_dict
from longhot_mjx.errors import ConfigError, LongHotError
from longhot_mjx.evaluation.htp import evaluate_htp_pool
from longhot_mjx.evaluation.htp_setup import HTPSetup
from longhot_mjx.evaluation.htp_step import StepSpec
from longhot_mjx.evaluation.registry import htp_method
from longhot_mjx.files import write_json
from longhot_mjx.training.gcn import (
    EpisodeLog,
    GCNTrainConfig,
    ReplayBuffer,
    init_qstate,
    load_gcn_train_config,
    make_update,
)

#: The HTP variant the collection plays (its closeness and object-nav need no checkpoint).
COLLECT_METHOD = "htp-gcn-oracle-closeness-colour-nav"


@dataclasses.dataclass(frozen=True)
class CollectionScores:
    """Makes slot ``s``'s epsilon-greedy `GraphExplorationScores` of one round, seeded by
    ``(seed, round, s)`` and recording into its own `EpisodeLog` (picklable: with `processes` the agents'
    worker processes make them, and the logs come back through `evaluate_htp_pool`'s `harvest`)."""

    config: GCNTrainConfig
    params: Any
    epsilon: float
    round_index: int

    def for_slot(self, slot: int) -> GraphExplorationScores:
        return GraphExplorationScores(
            self.config.network,
            self.params,
            self.epsilon,
            seed=(self.config.seed, self.round_index, slot),
            log=EpisodeLog(self.config),
        )


def collect(
    config: GCNTrainConfig, pool: Any, env_config: Any, fa: Any, params: Any, round_index: int
) -> tuple[list[EpisodeLog], list[dict[str, Any]]]:
    """Play every episode of `pool` with the GCN `params` at the round's epsilon; (logs, records).

    The agents live in this process, or in ``config.processes`` worker processes; slot ``s``'s decisions
    and log depend on neither (its draws are seeded by the slot)."""
    b = min(config.batch_size, pool.size)
    scores = CollectionScores(
        config, jax.tree.map(np.asarray, params), config.epsilon(round_index), round_index
    )
    spec = StepSpec(env=env_config, detections=True, autoencoder=fa.config)
    setup = HTPSetup(htp_method(COLLECT_METHOD), spec, {"autoencoder": fa.params}, {}, scores=scores)
    harvest: dict[int, Any] = {}
    records = evaluate_htp_pool(
        COLLECT_METHOD,
        pool,
        env_config,
        setup=setup,
        batch_size=b,
        seed=config.seed + round_index,
        groups=config.groups,
        processes=config.processes,
        harvest=harvest,
    )
    logs = [harvest[s] for s in range(b)]
    for log in logs:
        log.finish()
    return logs, records


def run(config: GCNTrainConfig, out: str | Path, command: Sequence[str] = ()) -> dict[str, Any]:
    """Collect, train, write ``out/checkpoint`` and ``out/metrics.json`` (host)."""
    from longhot_mjx import provenance
    from longhot_mjx.env.config import load_env_config
    from longhot_mjx.env.pool import build_pool
    from longhot_mjx.scenes.episodes import sample_episodes

    out = Path(out)
    commit = provenance.commit()
    t_start = time.perf_counter()
    fa = load_autoencoder(config.autoencoder)
    if fa.config.latent != config.network.latent:
        raise ConfigError(
            f"the F_A gives {fa.config.latent}-d latents, network.latent is {config.network.latent}"
        )
    env_config = load_env_config(
        None,
        [f"num_objects={config.num_objects}", f"max_steps={config.max_episode_steps}"],
    )
    if fa.config.resolution != env_config.resolution:
        raise ConfigError(
            f"the F_A reads {fa.config.resolution} px frames, the env renders {env_config.resolution}"
        )
    total = config.rounds * config.episodes_per_round
    episodes = sample_episodes(
        config.split, config.level, total, config.num_objects, config.episode_seed, config.workers
    )
    print(f"device: {provenance.device()} | {total} {config.split} episodes", flush=True)
    qstate = init_qstate(init_gcn(config.network, jax.random.PRNGKey(config.seed)), config)
    update = make_update(config)
    buffer = ReplayBuffer(config.network, config.replay_capacity)
    rng = np.random.default_rng(config.seed)
    history: list[dict[str, float]] = []
    rounds: list[dict[str, Any]] = []
    collect_seconds = train_seconds = 0.0
    for r in range(config.rounds):
        t0 = time.perf_counter()
        chunk = episodes[r * config.episodes_per_round : (r + 1) * config.episodes_per_round]
        logs, records = collect(
            config, build_pool(chunk, workers=config.workers), env_config, fa, qstate.params, r
        )
        collect_seconds += time.perf_counter() - t0
        new = [t for log in logs for t in log.transitions]
        for t in new:
            buffer.add(t)
        t1 = time.perf_counter()
        losses, qs = [], []
        for _ in range(config.updates_per_round if buffer.size else 0):
            qstate, m = update(qstate, buffer.sample(rng, config.minibatch))
            losses.append(float(m["loss"]))
            qs.append(float(m["q"]))
        train_seconds += time.perf_counter() - t1
        history += [{"loss": a, "q": b} for a, b in zip(losses, qs, strict=True)]
        row = {
            "round": r,
            "epsilon": config.epsilon(r),
            "episodes": len(records),
            "steps": int(sum(log.steps for log in logs)),
            "decisions": int(sum(log.decisions for log in logs)),
            "transitions": len(new),
            "objects_found": int(sum(log.found for log in logs)),
            "all_found": int(sum(log.successes for log in logs)),
            "task_success": float(np.mean([rec["success"] for rec in records])) if records else None,
            "mean_reward": float(np.mean([t.reward for t in new])) if new else None,
            "td_loss_first": losses[0] if losses else None,
            "td_loss_last10": float(np.mean(losses[-10:])) if losses else None,
            "mean_q_last10": float(np.mean(qs[-10:])) if qs else None,
        }
        rounds.append(row)
        print(
            " | ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in row.items()),
            flush=True,
        )
    path = save_gcn(
        out / "checkpoint", qstate.params, config.network, fa, int(qstate.step), config, config.param_dtype
    )
    losses = [h["loss"] for h in history]
    metrics = {
        "model": "gcn",
        "training": {
            "updates": int(qstate.step),
            "replay_size": buffer.size,
            "td_loss_first10": float(np.mean(losses[:10])) if losses else None,
            "td_loss_last50": float(np.mean(losses[-50:])) if losses else None,
            "mean_q_last50": float(np.mean([h["q"] for h in history[-50:]])) if history else None,
            "collect_seconds": collect_seconds,
            "train_seconds": train_seconds,
            "seconds": time.perf_counter() - t_start,
        },
        "rounds": rounds,
        "data": {
            "split": config.split,
            "level": config.level,
            "num_objects": config.num_objects,
            "episodes": total,
            "max_episode_steps": config.max_episode_steps,
            "collection_method": COLLECT_METHOD,
            "autoencoder": {"checkpoint": str(config.autoencoder), "step": fa.step},
        },
        "checkpoint": "checkpoint",
        "checkpoint_bytes": sum(f.stat().st_size for f in path.rglob("*") if f.is_file()),
        "config": to_dict(config),
        "provenance": {
            "commit": commit,
            "device": provenance.device(),
            "command": list(command),
            "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        },
    }
    write_json(out / "metrics.json", metrics)
    return metrics


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; user errors print one line and return 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    p = argparse.ArgumentParser(
        prog="python -m longhot_mjx.evaluation.gcn_train",
        description="Train HTP-GCN's F_E by Q-learning; write DIR/checkpoint and DIR/metrics.json.",
    )
    p.add_argument("--config", default=None, help="YAML config (e.g. configs/train/gcn.yaml)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("overrides", nargs="*", help="dotted overrides, e.g. rounds=2 episodes_per_round=4")
    args = p.parse_args(argv)
    try:
        config = load_gcn_train_config(args.config, args.overrides)
        run(config, args.out, ["python", "-m", "longhot_mjx.evaluation.gcn_train", *argv])
    except LongHotError as err:
        print(f"gcn_train: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
