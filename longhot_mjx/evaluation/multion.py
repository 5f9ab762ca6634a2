"""Evaluate a method on m-ON episodes and report MultiON's metrics (docs/task.md §9.4; host loop).

The flat methods (the scripted agent and the trained PPO kinds of `agents.kinds`' MultiON task) run as
the transport evaluation does: fixed-size batches of worlds, each batch one compiled `lax.while_loop` until
every world is done, the last batch padded with repeats that are dropped, pools of at most
`pool_episodes` episodes, and per-batch keys of one schedule (`evaluation.rollout.batch_schedule`), so the
same episodes, method, checkpoint and seed give the same records, and a part run with a range gives the
whole run's records for its episodes.

Entry points: `evaluate_multion_episodes` (-> the metrics.json document), `multion_policy` (a method's
batched policy), `format_multion_table` and `multion_markdown_table`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp

from longhot_mjx import provenance
from longhot_mjx.env.metrics import BINARY_METRICS, mean_ci95
from longhot_mjx.env.multion import METRIC_NAMES, RECORD_NAMES, MultiONConfig, MultiONEnv
from longhot_mjx.env.multion_pool import MultiONPool, build_multion_pool
from longhot_mjx.env.wrappers import VmapWrapper
from longhot_mjx.errors import ConfigError
from longhot_mjx.evaluation.evaluate import with_range
from longhot_mjx.evaluation.methods import Policy, checkpoint_env_settings
from longhot_mjx.evaluation.registry import get_method
from longhot_mjx.evaluation.rollout import POOL_EPISODES, batch_schedule, check_range, pool_chunks

#: Aggregated in metrics.json (the table's four and the others of the records).
AGGREGATED = (*METRIC_NAMES, "found", "false_found", "g_pl", "steps")
HEADERS = {"success": "Success", "progress": "Progress", "spl": "SPL", "ppl": "PPL"}


def multion_policy(method: str, pool: MultiONPool, config: MultiONConfig, checkpoint: str | None) -> Policy:
    """The batched policy of MultiON method `method` (a registered method of task ``multion``)."""
    m = get_method(method)
    if m.task != "multion" or m.family != "flat":
        raise ConfigError(f"method {method!r} is not a batched MultiON method")
    return m.build()(pool, config, checkpoint)


def rollout_multion_batch(
    env: VmapWrapper, policy: Policy, episodes: jnp.ndarray, key: jax.Array
) -> dict[str, jnp.ndarray]:
    """Run the worlds of pool episodes `episodes` (B,) to the end; the final records, each (B,)."""
    state = env.reset_to(episodes, key)
    pool = env.unwrapped.pool  # the env's (a jit argument of the caller), never a captured constant

    def cond(carry):
        return ~jnp.all(carry[0].pipeline_state.done)

    def body(carry):
        state, pcarry, key = carry
        key, sub = jax.random.split(key)
        action, pcarry = policy.act(pool, state, pcarry, sub)
        return env.step(state, action), pcarry, key

    state, _, _ = jax.lax.while_loop(cond, body, (state, policy.init(episodes.shape[0]), key))
    return {k: state.metrics[k] for k in RECORD_NAMES}


def evaluate_multion_pool(
    method: str,
    pool: MultiONPool,
    config: MultiONConfig,
    checkpoint: str | None = None,
    batch_size: int = 256,
    seed: int = 0,
    batches: Sequence[tuple[Any, int, jax.Array]] | None = None,
) -> list[dict[str, Any]]:
    """Per-episode records of `method` on every episode of `pool` (`batches`: as `evaluate_pool`'s)."""
    policy = multion_policy(method, pool, config, checkpoint)
    env = VmapWrapper(MultiONEnv(pool, dataclasses.replace(config, **policy.env_overrides)))
    # The env (its pool) is a jit argument, not a constant folded into the program.
    run = jax.jit(lambda env, eps, key: rollout_multion_batch(env, policy, eps, key))
    records: list[dict[str, Any]] = []
    schedule = batch_schedule(pool.size, batch_size, seed) if batches is None else batches
    for idx, real, sub in schedule:
        out = jax.device_get(run(env, jnp.asarray(idx, jnp.int32), sub))
        for j, ep in enumerate(idx[:real]):
            rec: dict[str, Any] = {"episode_id": pool.episode_ids[ep], "scene_id": pool.scene_ids[ep]}
            rec.update({k: float(out[k][j]) for k in RECORD_NAMES})
            rec["g_ref"] = float(pool.g_ref[ep])
            records.append(rec)
    return records


def config_run(method: str, config: MultiONConfig, checkpoint: str | None) -> MultiONConfig:
    """The config an evaluation runs with: a trained agent's observation settings from its checkpoint."""
    if checkpoint is None:
        return config
    from longhot_mjx.training.checkpoint import read_checkpoint_info
    from longhot_mjx.training.run import latest_checkpoint

    trained = read_checkpoint_info(latest_checkpoint(checkpoint)).env_config
    return dataclasses.replace(config, **checkpoint_env_settings(trained))


def aggregate_multion(records: Sequence[dict[str, Any]]) -> dict[str, dict]:
    """{name: {"mean", "ci95"}} of `AGGREGATED` (Wilson for success, normal intervals otherwise)."""
    return {k: mean_ci95([float(r[k]) for r in records], binary=k in BINARY_METRICS) for k in AGGREGATED}


def evaluate_multion_episodes(
    method: str,
    episodes: Sequence[Any],
    config: MultiONConfig,
    *,
    checkpoint: str | None = None,
    batch_size: int = 256,
    seed: int = 0,
    workers: int = 1,
    source: dict[str, Any] | None = None,
    pool_episodes: int = POOL_EPISODES,
    episode_range: tuple[int, int] | None = None,
) -> dict[str, Any]:
    """Evaluate `method` on m-ON `episodes` (pooled `pool_episodes` at a time) -> the metrics document."""
    if not episodes:
        raise ConfigError("no episodes to evaluate")
    if config.num_objects != episodes[0].num_objects:
        config = dataclasses.replace(config, num_objects=int(episodes[0].num_objects))
    t0 = time.perf_counter()
    n = len(episodes)
    schedule = list(batch_schedule(n, batch_size, seed))
    b = min(batch_size, n)
    first, last = check_range(n, episode_range, b)
    records: list[dict[str, Any]] = []
    for start, stop in [(first + a, first + z) for a, z in pool_chunks(last - first, pool_episodes, b)]:
        pool = build_multion_pool(episodes[start:stop], workers=workers)
        k = stop - start
        mine = [((idx - start) % k, real, key) for idx, real, key in schedule if start <= idx[0] < stop]
        records += evaluate_multion_pool(method, pool, config, checkpoint=checkpoint, batches=mine)
    doc: dict[str, Any] = {
        "task": "multion",
        "method": method,
        "checkpoint": checkpoint,
        "episodes": len(records),
        "commit": provenance.commit(),
        "device": provenance.device(),
        "source": with_range(source, n, episode_range),
        "env_config": dataclasses.asdict(config_run(method, config, checkpoint)),
    }
    doc.update(aggregate_multion(records))
    doc["seconds"] = round(time.perf_counter() - t0, 2)
    doc["records"] = records
    return doc


def _cell(doc: dict[str, Any], key: str, sep: str = ",") -> str:
    m, (lo, hi) = doc[key]["mean"], doc[key]["ci95"]
    return f"{100 * m:.1f} [{100 * lo:.1f}{sep}{100 * hi:.1f}]"


def format_multion_table(docs: Sequence[dict[str, Any]]) -> str:
    """A plain-text table: Success, Progress, SPL, PPL in percent with [95% CI]."""
    width, mw = 21, max([26, *(len(d["method"]) + 2 for d in docs)])
    header = f"{'Method':<{mw}}{'N':>6}  " + "".join(f"{HEADERS[k]:>{width}}" for k in METRIC_NAMES)
    lines = [header, "-" * len(header)]
    for d in docs:
        cells = "".join(f"{_cell(d, k):>{width}}" for k in METRIC_NAMES)
        lines.append(f"{d['method']:<{mw}}{d['episodes']:>6}  {cells}")
    return "\n".join(lines)


def multion_markdown_table(docs: Sequence[dict[str, Any]], labels: Sequence[str]) -> str:
    """A markdown table (one row per metrics document) and a numbered provenance list under it."""
    head = "| | Method | N | " + " | ".join(HEADERS[k] for k in METRIC_NAMES) + " |"
    rows = [head, "|---|---|---:|" + "---:|" * len(METRIC_NAMES)]
    for i, (label, d) in enumerate(zip(labels, docs, strict=True)):
        rows.append(
            f"| {i + 1} | {label} | {d['episodes']} | "
            + " | ".join(_cell(d, k, ", ") for k in METRIC_NAMES)
            + " |"
        )
    notes = [""]
    for i, d in enumerate(docs):
        ck = f", checkpoint `{d['checkpoint']}`" if d.get("checkpoint") else ""
        cmd = d.get("command") or "(command not recorded)"
        where = f"commit {d.get('commit', '?')}, {d.get('device', '?')}, {d['seconds']:.0f} s"
        notes.append(f"{i + 1}. `{cmd}` — {where}{ck}")
    return "\n".join(rows + notes) + "\n"


def read_multion_metrics(path: str) -> dict[str, Any]:
    """A metrics.json of a MultiON method (checked for what a table row needs)."""
    import json
    from pathlib import Path

    from longhot_mjx.errors import LongHotError

    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, ValueError) as err:
        raise LongHotError(f"{path}: not a readable metrics.json ({err})") from None
    if not isinstance(doc, dict) or doc.get("task") != "multion":
        raise LongHotError(f'{path}: not the metrics.json of a MultiON method (no "task": "multion")')
    missing = [k for k in ("method", "episodes", "seconds", *METRIC_NAMES) if k not in doc]
    if missing:
        raise LongHotError(f"{path}: lacks {missing}")
    return doc


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m longhot_mjx.evaluation.multion LABEL=METRICS_JSON ...``: print the markdown table."""
    import argparse
    import sys

    from longhot_mjx.errors import LongHotError

    ap = argparse.ArgumentParser(prog="python -m longhot_mjx.evaluation.multion", description=main.__doc__)
    ap.add_argument("entries", nargs="+", metavar="LABEL=METRICS_JSON")
    args = ap.parse_args(argv)
    labels, docs = [], []
    try:
        for e in args.entries:
            label, sep, path = e.rpartition("=")  # a label may hold "=", a path does not
            if not sep or not label or not path:
                raise LongHotError(f"{e!r} is not LABEL=METRICS_JSON")
            labels.append(label)
            docs.append(read_multion_metrics(path))
    except LongHotError as err:
        print(f"multion table: error: {err}", file=sys.stderr)
        return 2
    print(multion_markdown_table(docs, labels), end="")
    return 0


__all__ = [
    "AGGREGATED",
    "aggregate_multion",
    "evaluate_multion_episodes",
    "evaluate_multion_pool",
    "format_multion_table",
    "multion_markdown_table",
    "multion_policy",
    "read_multion_metrics",
    "rollout_multion_batch",
]


if __name__ == "__main__":
    raise SystemExit(main())
