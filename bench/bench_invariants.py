"""Long random play (default 10^7 env steps) checking every invariant of `env.invariants` at every step.

    python bench/bench_invariants.py [--worlds 4096] [--steps 10000000] [--episodes 64] [--render]

Prints the totals, the steps per second, the device and the commit; exits non-zero if any invariant failed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import jax
import jax.numpy as jnp

from longhot_mjx import provenance
from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.invariants import invariants
from longhot_mjx.env.pool import build_pool
from longhot_mjx.env.transport import TransportEnv
from longhot_mjx.env.wrappers import make_batched_env
from longhot_mjx.scenes.episodes import sample_episodes
from longhot_mjx.scenes.floorplan import AGENT_RADIUS


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=4096)
    ap.add_argument("--steps", type=int, default=10_000_000, help="total env steps (worlds x iterations)")
    ap.add_argument("--chunk", type=int, default=250, help="iterations per compiled call")
    ap.add_argument("--episodes", type=int, default=64)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--render", action="store_true", help="render RGB-D too (slower)")
    ap.add_argument("--max-steps", type=int, default=500, help="episode length, short so resets happen often")
    args = ap.parse_args()

    pool = build_pool(
        sample_episodes("test", "default", args.episodes, 4, 1, args.workers), workers=args.workers
    )
    cfg = EnvConfig(num_objects=4, render=args.render, max_steps=args.max_steps, resolution=32)
    env = make_batched_env(TransportEnv(pool, cfg), args.worlds)
    b = args.worlds

    def body(carry, key):
        state, acc = carry
        a = jax.random.choice(key, 5, (b,), p=jnp.array([0.4, 0.15, 0.15, 0.15, 0.15]))
        state = env.step(state, a)
        inv = invariants(pool, state)
        ok = inv["one_place"] & inv["observed"] & inv["capacity"] & inv["finite"]
        acc = {
            "min_clearance": jnp.minimum(acc["min_clearance"], inv["clearance"]),
            "violations": acc["violations"] + (~ok).astype(jnp.int32),
            "episodes_ended": acc["episodes_ended"] + jnp.sum(state.done).astype(jnp.int32),
            "deliveries": acc["deliveries"] + jnp.sum(state.metrics["reward/goal"] > 0).astype(jnp.int32),
        }
        return (state, acc), None

    run = jax.jit(lambda carry, keys: jax.lax.scan(body, carry, keys)[0])
    acc = {
        "min_clearance": jnp.float32(1e9),
        "violations": jnp.int32(0),
        "episodes_ended": jnp.int32(0),
        "deliveries": jnp.int32(0),
    }
    carry = (jax.jit(env.reset)(jax.random.PRNGKey(0)), acc)
    iters = max(1, -(-args.steps // (b * args.chunk)))  # at least --steps
    key = jax.random.PRNGKey(1)
    carry = run(carry, jax.random.split(key, args.chunk))  # compile + first chunk
    jax.block_until_ready(carry)
    t0 = time.perf_counter()
    for i in range(iters - 1):
        carry = run(carry, jax.random.split(jax.random.fold_in(key, i + 1), args.chunk))
    jax.block_until_ready(carry)
    seconds = time.perf_counter() - t0
    totals = {k: float(v) for k, v in jax.device_get(carry[1]).items()}
    out = {
        "env_steps": iters * args.chunk * b,
        "worlds": b,
        "render": args.render,
        **totals,
        "timed_env_steps_per_s": (iters - 1) * args.chunk * b / seconds if iters > 1 else None,
        "device": provenance.device(),
        "commit": provenance.commit(),
    }
    print(json.dumps(out))
    ok = totals["violations"] == 0 and totals["min_clearance"] >= AGENT_RADIUS - 1e-4
    print("all invariants held" if ok else "INVARIANT VIOLATED")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
