"""OracleMap-Waypoints' decision env against the transport env it drives, and what its planner costs.

One call, one device: the transport env as OracleMap (Occ+Obj) trains it (its oracle map, no rendering,
analytic collision) steps B worlds with random actions, then `WaypointsEnv` (one env step = a decision: a
distance field to the decision's bin on the local crop, relaxed up to ``field_iterations`` sweeps, then up
to t_k = 8 transport steps following it) steps B worlds with random decisions, once per
``--iterations`` value. Each runs inside one jitted `lax.scan` (compiled and warmed up first, timed with
`block_until_ready`, the reset outside the timing, the median of ``--rounds`` runs); rows give env steps
(decisions) per second and, for the decision env, the transport steps it could have run in that time (8 per
decision at most). The ratio between the rows is what the
decision env's planner costs on this device.

    python bench/bench_waypoints.py [--worlds 64] [--iterations 160 40 20 1] [--steps 256] [--rounds 3]
                                    [--out results.jsonl]
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax

from longhot_mjx import provenance
from longhot_mjx.env.config import load_env_config
from longhot_mjx.env.pool import build_pool
from longhot_mjx.env.transport import TransportEnv
from longhot_mjx.env.waypoints import NUM_DECISIONS, WaypointsEnv, load_waypoints_config
from longhot_mjx.env.wrappers import make_batched_env
from longhot_mjx.files import append_json_line
from longhot_mjx.scenes.episodes import sample_episodes

#: The observation settings of OracleMap (Occ+Obj) and Waypoints training (configs/train/*.yaml).
BASE = ["render=false", "oracle_map=occ_obj", "collision=analytic"]
#: The decision settings of configs/train/oraclemap_waypoints.yaml but the sweeps.
DECISION = ["decision_steps=8", "bin_range=5.0", "arrive_distance=0.4", "field_cells=80"]


def seconds(env, worlds: int, steps: int, actions: int, rounds: int) -> float:
    """Median wall seconds of `steps` batched env steps of `worlds` worlds with random actions over
    `rounds` timed runs (compiled and warmed up first; the reset is not timed)."""
    benv = make_batched_env(env, worlds)

    def run(state, key):
        def body(s, k):
            return benv.step(s, jax.random.randint(k, (worlds,), 0, actions)), None

        state, _ = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state.reward

    f = jax.jit(run)
    state = jax.jit(benv.reset)(jax.random.split(jax.random.PRNGKey(0), worlds))
    f(state, jax.random.PRNGKey(0)).block_until_ready()
    took = []
    for r in range(rounds):
        t = time.perf_counter()
        f(state, jax.random.PRNGKey(1 + r)).block_until_ready()
        took.append(time.perf_counter() - t)
    return statistics.median(took)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=64)
    ap.add_argument("--iterations", type=int, nargs="+", default=[160, 40, 20, 1])
    ap.add_argument("--steps", type=int, default=256, help="transport steps timed (decisions: an eighth)")
    ap.add_argument("--rounds", type=int, default=3, help="timed runs of each env (their median is kept)")
    ap.add_argument("--episodes", type=int, default=8, help="default test episodes in the pool")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    pool = build_pool(sample_episodes("test", "default", args.episodes, 4, 0))
    common = {"worlds": args.worlds, "rounds": args.rounds, "device": provenance.device()}
    common["commit"] = provenance.commit()
    t = seconds(TransportEnv(pool, load_env_config(None, BASE)), args.worlds, args.steps, 5, args.rounds)
    base = args.worlds * args.steps / t
    print(f"transport (Occ+Obj map, no rendering): {base:,.0f} env steps/s", flush=True)
    append_json_line(args.out, {"bench": "waypoints", "env": "transport", "env_steps_per_s": base, **common})
    decisions = max(1, args.steps // 8)
    for it in args.iterations:
        cfg = load_waypoints_config(None, [*BASE, *DECISION, f"field_iterations={it}"])
        took = seconds(WaypointsEnv(pool, cfg), args.worlds, decisions, NUM_DECISIONS, args.rounds)
        rate = args.worlds * decisions / took
        print(
            f"waypoints, field_iterations={it}: {rate:,.0f} decisions/s, at most {8 * rate:,.0f} transport "
            f"steps/s ({8 * rate / base:.3f}x the transport env)",
            flush=True,
        )
        row = {"bench": "waypoints", "env": "waypoints", "field_iterations": it, "decisions_per_s": rate}
        append_json_line(args.out, {**row, "transport_ratio": 8 * rate / base, **common})


if __name__ == "__main__":
    main()
