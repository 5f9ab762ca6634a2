"""Data-parallel PPO scaling: one global batch of worlds split over 1, 2, 4, ... devices of this host.

For each device count n, a `Trainer` of the train config (the same `num_envs`, seed and episode pool for
every n) runs ``--updates`` updates after a first, compiling one. Reported per n: env steps/s (global batch x
num_steps / median update time), the scaling efficiency rate_n / (n x rate_1) against the first count given,
and the largest relative difference of the per-update learning metrics (return, success, losses) from that
run: data parallelism must not change the curve beyond floating-point reordering. JSON lines with the device.

    python bench/bench_scaling.py --config configs/train/nomap.yaml --devices 1 2 4 8 [--updates 10]
        [--episodes 200] [--workers 16] [--out results.jsonl] [KEY=VALUE ...]

On a CPU, ``XLA_FLAGS=--xla_force_host_platform_device_count=4`` gives 4 devices to try it on (the rates of
forced CPU devices say nothing about GPUs).
"""

from __future__ import annotations

import argparse
import statistics

import jax
from bench_train import time_updates

from longhot_mjx import provenance
from longhot_mjx.files import append_json_line
from longhot_mjx.training.ppo import build_env, load_train_config, make_train

# Metrics that follow the learning (compared across device counts); timings and counters are left out.
CURVE = ("episode_return", "success", "loss", "policy_loss", "value_loss", "entropy", "grad_norm")


def run(cfg, env, n: int, updates: int) -> tuple[float, float, list[dict[str, float]]]:
    """(median update s, first update s, per-update metrics) of `updates` + 1 updates on n devices."""
    trainer = make_train(cfg, env, devices=jax.devices()[:n])
    first_s, times, history = time_updates(trainer, jax.random.PRNGKey(cfg.seed), updates)
    return statistics.median(times), first_s, history


def curve_gap(a: list[dict[str, float]], b: list[dict[str, float]]) -> float:
    """Largest |a - b| / max(1, |a|) over the `CURVE` metrics of every update."""
    gaps = [
        abs(x[k] - y[k]) / max(1.0, abs(x[k])) for x, y in zip(a, b, strict=True) for k in CURVE if k in x
    ]
    return max(gaps, default=0.0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", required=True)
    ap.add_argument("overrides", nargs="*")
    ap.add_argument("--devices", type=int, nargs="+", default=[1, 2, 4, 8])
    ap.add_argument("--updates", type=int, default=10, help="timed updates per device count")
    ap.add_argument("--episodes", type=int, default=200, help="episodes in the pool")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default=None)
    args = ap.parse_args()

    have = len(jax.devices())
    counts = [n for n in args.devices if n <= have]
    if not counts:
        ap.error(f"none of --devices {args.devices} fits the {have} device(s) here")
    cfg = load_train_config(args.config, [*args.overrides, f"num_episodes={args.episodes}"])
    env = build_env(cfg, workers=args.workers)
    base: tuple[float, list[dict[str, float]]] | None = None
    for n in counts:
        median_s, first_s, history = run(cfg, env, n, args.updates)
        rate = cfg.num_envs * cfg.num_steps / median_s
        base = base or (rate / n, history)
        row = {
            "bench": "scaling",
            "agent": cfg.agent,
            "worlds": cfg.num_envs,
            "num_steps": cfg.num_steps,
            "devices": n,
            "updates": args.updates,
            "median_update_s": median_s,
            "first_update_s": first_s,
            "env_steps_per_s": rate,
            "efficiency": rate / (n * base[0]),
            "curve_gap": curve_gap(base[1], history),
            "device": provenance.device(),
            "commit": provenance.commit(),
        }
        print(
            f"{cfg.agent} {cfg.num_envs} worlds on {n} device(s): {rate / 1e3:.1f}K env steps/s, "
            f"efficiency {row['efficiency']:.2f}, curve gap {row['curve_gap']:.1e} (first update "
            f"{first_s:.1f} s) on {row['device']}",
            flush=True,
        )
        append_json_line(args.out, row)


if __name__ == "__main__":
    main()
