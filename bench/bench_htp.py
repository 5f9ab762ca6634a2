"""Throughput of HTP's evaluation loop: agent-steps per second (one world, one step) for B worlds.

The whole loop of `evaluation.htp.evaluate_htp_pool` is timed: the jitted batch step (transport rules,
rendering, closeness, colour detections or object-nav) and one `HTPAgent` per world on the host (map,
graph, frontiers, A*, controller), on default test episodes cut at ``--steps`` steps. Each configuration
runs B episodes in B slots (so every slot is busy until the cut), after a warm-up call of the same shapes
that compiles the step; host seconds (the agents) and the time spent waiting for the device are reported
beside the total.

    python bench/bench_htp.py [--worlds 1 8 16 32] [--groups 1 2] [--processes 0 1] [--steps 300]
                              [--out results.jsonl]
"""

from __future__ import annotations

import argparse
import json
import os

import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx import provenance
from longhot_mjx.env.config import load_env_config
from longhot_mjx.env.pool import build_pool
from longhot_mjx.evaluation.htp import RunStats, evaluate_htp_pool
from longhot_mjx.evaluation.htp_setup import make_setup
from longhot_mjx.evaluation.htp_step import CONTROL_ROWS, init_batch, step_controls
from longhot_mjx.evaluation.registry import htp_method_names
from longhot_mjx.files import append_json_line
from longhot_mjx.scenes.episodes import sample_episodes


def warm_up(setup, pool, sizes) -> None:
    """Compile the init and step programs for each group size."""
    for m in sorted(set(sizes)):
        idx = jnp.zeros(m, jnp.int32)
        batch, _ = init_batch(setup.spec, setup.spec.make_env(pool), setup.params, idx, idx)
        controls = jnp.zeros((len(CONTROL_ROWS), m), jnp.int32)
        out = step_controls(
            setup.spec, setup.spec.make_env(pool), setup.params, batch, controls, jax.random.PRNGKey(0)
        )[1]
        jax.block_until_ready(out)


def measure(
    method: str, pool, config, worlds: int, groups: int, processes: int, checkpoint, closeness
) -> dict:
    setup = make_setup(method, config, checkpoint, closeness)
    sizes = [len(p) for p in np.array_split(np.arange(worlds), min(groups, worlds)) if len(p)]
    warm_up(setup, pool, sizes)
    stats = RunStats()
    records = evaluate_htp_pool(
        method, pool, config, batch_size=worlds, groups=groups, setup=setup, stats=stats, processes=processes
    )
    return {
        "method": method,
        "worlds": worlds,
        "groups": groups,
        "processes": processes,
        "episodes": len(records),
        "max_steps": config.max_steps,
        "resolution": config.resolution,
        "collision": config.collision,
        "agent_steps": stats.agent_steps,
        "seconds": round(stats.seconds, 2),
        "agent_steps_per_s": round(stats.agent_steps_per_second, 1),
        "host_ms_per_agent_step": round(1000 * stats.host_seconds / max(stats.agent_steps, 1), 2),
        "wait_ms_per_call": round(1000 * stats.wait_seconds / max(stats.device_calls, 1), 2),
        "dispatch_ms_per_call": round(1000 * stats.dispatch_seconds / max(stats.device_calls, 1), 2),
        "agent_steps_per_call": round(stats.agent_steps / max(stats.device_calls, 1), 1),
        # The agent processes' share of the run spent stepping agents (1.0: never waiting).
        "worker_busy": round(stats.worker_seconds / (processes * stats.seconds), 3) if processes else None,
        "success": float(np.mean([r["success"] for r in records])),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--method", choices=htp_method_names(), default="htp-nearest-frontier-oracle-closeness-colour-nav"
    )
    ap.add_argument("--checkpoint", default=None, help="object-nav checkpoint (methods that need one)")
    ap.add_argument("--closeness", default=None, help="F_O checkpoint (methods that need one)")
    ap.add_argument("--worlds", type=int, nargs="+", default=[1, 8, 16, 32])
    ap.add_argument("--groups", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--processes", type=int, nargs="+", default=[0], help="extra agent processes")
    ap.add_argument("--steps", type=int, default=300, help="episodes are cut after this many steps")
    ap.add_argument("--collision", choices=["mjx", "analytic"], default="mjx")
    ap.add_argument("--workers", type=int, default=1, help="processes for episode sampling and fields")
    ap.add_argument("--out", default=None, help="append JSON lines here")
    args = ap.parse_args()

    config = load_env_config(
        None, ["num_objects=4", f"max_steps={args.steps}", f"collision={args.collision}"]
    )
    eps = sample_episodes("test", "default", max(args.worlds), 4, 0, args.workers)
    head = {"device": provenance.device(), "cpu": provenance.cpu_model(), "cpus": os.cpu_count()}
    head["commit"] = provenance.commit()
    print(json.dumps(head), flush=True)
    for b in args.worlds:
        pool = build_pool(eps[:b], workers=args.workers)
        for g in args.groups:
            for p in args.processes:
                if g > b or p >= b:
                    continue
                row = measure(args.method, pool, config, b, g, p, args.checkpoint, args.closeness)
                row.update(head)
                print(json.dumps(row), flush=True)
                append_json_line(args.out, row)


if __name__ == "__main__":
    main()
