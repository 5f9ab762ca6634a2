"""How many relaxation sweeps OracleMap-Waypoints' distance field needs: to converge, and to be exact around
the agent.

The decision env relaxes each decision's field (`env.waypoint_plan.distance_field`) until no value changes,
and under vmap every world of a batch sweeps until the slowest has converged. The follower only reads the
field near the agent, so this counts, for B random decisions from worlds a few decisions into default test
episodes (the config's 80-cell crop): the sweeps until the field stops changing, the sweep at which the
agent's cell is first reached, and the sweep after which the agent's 9 x 9 cells hold their converged
values; and each count's maximum over batches of ``--batch`` worlds (what one vmapped call runs).

    python bench/bench_waypoint_sweeps.py [--worlds 256] [--batch 64] [--out results.jsonl]
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np
from bench_waypoints import BASE, DECISION  # the script's folder is on sys.path (python bench/...)

from longhot_mjx import provenance
from longhot_mjx.env import waypoint_plan as wp
from longhot_mjx.env.pool import build_pool
from longhot_mjx.env.waypoints import NUM_BINS, NUM_DECISIONS, WaypointsEnv, load_waypoints_config
from longhot_mjx.env.wrappers import make_batched_env
from longhot_mjx.files import append_json_line
from longhot_mjx.scenes.episodes import sample_episodes

#: Sweeps run per world (more than any crop of 80 cells needed when measured).
MAX_SWEEPS = 400


def sweep_counts(pool, cfg, world, decision):
    """(converged, reached, near_exact) sweep counts of one world's plan for `decision` (jittable)."""
    plan = wp.make_plan(pool, world, decision, NUM_BINS, cfg.bin_range, cfg.field_cells, MAX_SWEEPS)
    free, _ = wp.local_grid(pool, world, cfg.field_cells)
    c = cfg.field_cells // 2
    f0 = jnp.where(plan.field == 0.0, 0.0, wp.UNREACHED).astype(jnp.float32)

    def body(carry, i):
        f, conv, reach, exact = carry
        g = wp.relax_sweep(f, free, pool.cell_size)
        conv = jnp.where((conv < 0) & jnp.all(g == f), i, conv)
        reach = jnp.where((reach < 0) & (g[c, c] < wp.UNREACHED), i + 1, reach)
        near = (
            jnp.abs(g[c - 4 : c + 5, c - 4 : c + 5] - plan.field[c - 4 : c + 5, c - 4 : c + 5]).max() < 1e-4
        )
        exact = jnp.where((exact < 0) & near, i + 1, exact)
        return (g, conv, reach, exact), None

    minus = jnp.int32(-1)
    (_, conv, reach, exact), _ = jax.lax.scan(body, (f0, minus, minus, minus), jnp.arange(MAX_SWEEPS))
    return conv, reach, exact


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=256)
    ap.add_argument("--batch", type=int, default=64, help="worlds per vmapped call (the per-batch maxima)")
    ap.add_argument("--decisions", type=int, default=5, help="random decisions run before the one measured")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    if args.worlds % args.batch:
        raise SystemExit(f"--worlds ({args.worlds}) must be a multiple of --batch ({args.batch})")
    pool = build_pool(sample_episodes("test", "default", 8, 4, 0))
    cfg = load_waypoints_config(None, [*BASE, *DECISION, f"field_iterations={MAX_SWEEPS}"])
    benv = make_batched_env(WaypointsEnv(pool, cfg), args.worlds)
    key = jax.random.PRNGKey(0)
    state = jax.jit(benv.reset)(jax.random.split(key, args.worlds))
    step = jax.jit(benv.step)
    for i in range(args.decisions):
        state = step(state, jax.random.randint(jax.random.fold_in(key, i), (args.worlds,), 0, NUM_DECISIONS))
    decision = jax.random.randint(jax.random.fold_in(key, 999), (args.worlds,), 0, NUM_DECISIONS)
    counts = jax.jit(jax.vmap(lambda w, d: sweep_counts(pool, cfg, w, d)))(state.pipeline_state, decision)
    conv, reach, exact = (np.asarray(x) for x in counts)
    ok = reach > 0
    # A world whose subgoal does not reach the agent: its sweeps are those to convergence.
    needed = np.where(ok, exact, conv)
    row = {
        "bench": "waypoint_sweeps",
        "worlds": args.worlds,
        "converged_median": float(np.median(conv)),
        "converged_max": int(conv.max()),
        "converged_max_per_batch": conv.reshape(-1, args.batch).max(1).tolist(),
        "agent_reached": int(ok.sum()),
        "reached_median": float(np.median(reach[ok])),
        "reached_max": int(reach[ok].max()),
        "near_exact_median": float(np.median(exact[ok])),
        "near_exact_max": int(exact[ok].max()),
        "near_exact_after_reached_max": int((exact[ok] - reach[ok]).max()),
        "needed_max_per_batch": needed.reshape(-1, args.batch).max(1).tolist(),
        "device": provenance.device(),
        "commit": provenance.commit(),
    }
    for k, v in row.items():
        print(f"{k}: {v}")
    append_json_line(args.out, row)


if __name__ == "__main__":
    main()
