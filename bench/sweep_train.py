"""A training sweep: named variants of train configs run one after another on shared episode pools.

A sweep file (YAML) names a base train config, overrides common to every variant, and the variants (each a
list of KEY=VALUE overrides of the train config; env settings through ``env_overrides``, as in
``configs/train/*.yaml``). Variants that sample the same training episodes (split, level, num_episodes,
episode_seed, K) share one episode pool, built once, so a sweep spends its time training. Each variant is
an ordinary run folder (`training.run.run_training`: configs, progress.csv, summary.json, checkpoints) under
``--out/<name>/``, and its policy is exported to ``--out/<name>/policy`` for ``longhot evaluate``. A JSON
line per finished variant goes to ``--out/sweep.jsonl``: its overrides, throughput and the mean of the
training metrics over its last ``--tail`` updates (episode-weighted for the episode metrics).

    python bench/sweep_train.py --sweep configs/sweeps/nomap_recipe.yaml --out runs/sweep [--only A B]
        [--workers 15] [--tail 10]

A variant whose folder already holds a summary.json is skipped (a sweep can be resumed after a stop);
``--time-limit`` stops each variant after that many seconds of training (its summary says so).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import yaml

from longhot_mjx import provenance
from longhot_mjx.config import to_dict
from longhot_mjx.errors import ConfigError
from longhot_mjx.files import append_json_line

EPISODE_KEYS = ("split", "level", "num_episodes", "episode_seed")


def pool_key(config) -> tuple:
    """What decides a variant's training pool: its task's pool builder (transport, waypoints and object-nav
    share the transport episodes' one, MultiON has its own), its K and the episode-sampling keys."""
    from longhot_mjx.agents.kinds import agent_kind
    from longhot_mjx.training.ppo import load_task_config

    task = agent_kind(config.agent).task
    k = task.episode_objects(config, load_task_config(config))
    return (task.training_pool, k) + tuple(getattr(config, name) for name in EPISODE_KEYS)


def load_sweep(path: str) -> tuple[str, list[str], dict[str, list[str]]]:
    """(base config path, common overrides, {variant name: overrides}) of a sweep file."""
    with open(path) as f:
        data = yaml.safe_load(f)
    if not isinstance(data, dict) or not isinstance(data.get("variants"), dict) or not data["variants"]:
        raise ConfigError(f"{path}: a sweep file needs 'base' and a non-empty mapping 'variants'")
    base = data.get("base")
    if not isinstance(base, str):
        raise ConfigError(f"{path}: 'base' must be the path of a train config")
    common = [str(o) for o in data.get("common") or []]
    variants = {}
    for name, overrides in data["variants"].items():
        if not str(name).replace("_", "").replace("-", "").isalnum():
            raise ConfigError(f"{path}: variant name {name!r} must be letters, digits, '-' and '_'")
        variants[str(name)] = [str(o) for o in overrides or []]
    return base, common, variants


def tail_means(progress: Path, tail: int) -> dict[str, float]:
    """Means over the last `tail` rows of a progress.csv; episode metrics weighted by episodes finished."""
    with open(progress) as f:
        rows = list(csv.DictReader(f))[-tail:]
    if not rows:
        return {}
    episode_keys = ("success", "progress", "spl", "ppl", "energy", "picked", "steps", "g_pl")
    episode_keys += ("episode_return",)
    out: dict[str, float] = {}
    weights = [float(r.get("episodes") or 0.0) for r in rows]
    for key in rows[0]:
        vals = [float(r[key]) for r in rows if r.get(key) not in (None, "")]
        if len(vals) != len(rows):
            continue
        if key in episode_keys and sum(weights) > 0:
            out[key] = sum(v * w for v, w in zip(vals, weights, strict=True)) / sum(weights)
        else:
            out[key] = sum(vals) / len(vals)
    out["tail_episodes"] = sum(weights)
    return out


def main() -> None:
    from longhot_mjx.agents.kinds import agent_kind
    from longhot_mjx.training.checkpoint import export_policy
    from longhot_mjx.training.ppo import load_task_config, load_train_config
    from longhot_mjx.training.run import latest_checkpoint, run_training

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweep", required=True, help="sweep YAML file")
    ap.add_argument("--out", required=True, help="folder of the variants' run folders and sweep.jsonl")
    ap.add_argument("--only", nargs="*", default=None, help="run only these variants (in the file's order)")
    ap.add_argument("--workers", type=int, default=1, help="processes building each episode pool")
    ap.add_argument("--tail", type=int, default=10, help="updates averaged for the summary line")
    ap.add_argument(
        "--time-limit", type=float, default=None, help="seconds of training per variant (then it stops)"
    )
    args = ap.parse_args()

    base, common, variants = load_sweep(args.sweep)
    if args.only:
        unknown = sorted(set(args.only) - set(variants))
        if unknown:
            raise ConfigError(f"--only: no variants {unknown} in {args.sweep}; known: {sorted(variants)}")
        variants = {k: v for k, v in variants.items() if k in args.only}
    configs = {name: load_train_config(base, [*common, *ov]) for name, ov in variants.items()}
    out = Path(args.out)
    pools: dict[tuple, object] = {}
    for name, config in configs.items():
        run_dir = out / name
        if (run_dir / "summary.json").is_file():
            print(f"{name}: done already, skipped")
            continue
        kind = agent_kind(config.agent)
        key = pool_key(config)
        if key not in pools:
            pools[key] = kind.task.training_pool(config, key[1], args.workers)
        env = kind.make_env(pools[key], load_task_config(config))
        summary = run_training(
            config, run_dir, resume=True, env=env, tensorboard=False, time_limit=args.time_limit
        )
        export_policy(latest_checkpoint(run_dir), run_dir / "policy")
        row = {
            "bench": "sweep",
            "sweep": args.sweep,
            "variant": name,
            "overrides": [*common, *variants[name]],
            "agent": config.agent,
            "env_steps": summary["env_steps"],
            "steps_per_second": summary["steps_per_second"],
            "wall_time_s": summary["wall_time_s"],
            "tail": args.tail,
            "tail_means": tail_means(run_dir / "progress.csv", args.tail),
            "config": to_dict(config),
            "device": provenance.device(),
            "commit": provenance.commit(),
        }
        append_json_line(str(out / "sweep.jsonl"), row)
        m = row["tail_means"]
        print(
            f"{name}: {summary['env_steps'] / 1e6:.1f}M steps, "
            f"{(summary['steps_per_second'] or 0) / 1e3:.1f}K/s, "
            f"last {args.tail} updates: success {m.get('success', float('nan')):.3f} "
            f"progress {m.get('progress', float('nan')):.3f} ({m.get('tail_episodes', 0):.0f} episodes)",
            flush=True,
        )
    print(json.dumps({"sweep": args.sweep, "variants": list(configs)}))


if __name__ == "__main__":
    main()
