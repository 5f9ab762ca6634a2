"""Throughput of the batched transport environment, rendering included: env steps per second under jit.

Random actions drive B worlds (auto-reset on, episodes drawn from a pool of default test episodes) for a
fixed number of steps inside one `lax.scan`; compilation and a warm-up call are excluded and every timed
call ends with `block_until_ready`. Device memory per world is (batched state + the compiled program's
temporary buffers) / B, from XLA's memory analysis of the timed program; the pool itself is shared.

    python bench/bench_env.py [--worlds 1024 4096 16384] [--res 64 128] [--steps 100] [--out results.jsonl]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time

import jax
import jax.numpy as jnp

from longhot_mjx import provenance
from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.pool import build_pool
from longhot_mjx.env.transport import TransportEnv
from longhot_mjx.env.wrappers import make_batched_env
from longhot_mjx.files import append_json_line
from longhot_mjx.scenes.episodes import sample_episodes


def measure(pool, cfg: EnvConfig, worlds: int, steps: int, repeats: int) -> dict:
    env = make_batched_env(TransportEnv(pool, cfg), worlds, auto_reset=True)

    def body(state, key):
        a = jax.random.randint(key, (worlds,), 0, 5)
        state = env.step(state, a)
        return state, state.reward

    @jax.jit
    def run(state, key):
        state, rewards = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state, jnp.sum(rewards)

    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    mem = run.lower(state, jax.random.PRNGKey(1)).compile().memory_analysis()
    state_bytes = sum(x.nbytes for x in jax.tree.leaves(state))
    t0 = time.perf_counter()
    state, r = run(state, jax.random.PRNGKey(1))
    jax.block_until_ready(r)
    compile_s = time.perf_counter() - t0
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        state, r = run(state, jax.random.PRNGKey(2 + i))
        jax.block_until_ready(r)
        times.append(time.perf_counter() - t0)
    best = min(times)
    return {
        "worlds": worlds,
        "resolution": cfg.resolution,
        "render": cfg.render,
        "collision": cfg.collision,
        "oracle_map": cfg.oracle_map,
        "steps_per_call": steps,
        "env_steps_per_s": worlds * steps / best,
        "median_env_steps_per_s": worlds * steps / sorted(times)[len(times) // 2],
        "compile_s": round(compile_s, 2),
        "bytes_per_world": round((state_bytes + mem.temp_size_in_bytes) / worlds),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, nargs="+", default=[1024, 4096, 16384])
    ap.add_argument("--res", type=int, nargs="+", default=[64, 128])
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=64, help="pool size (default test episodes)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument(
        "--extra", action="store_true", help="also time the other collision back-end, the oracle map"
    )
    ap.add_argument("--collision", choices=["mjx", "analytic"], default="mjx", help="collision back-end")
    ap.add_argument("--out", default=None, help="append JSON lines here")
    args = ap.parse_args()

    eps = sample_episodes("test", "default", args.episodes, 4, 0, args.workers)
    pool = build_pool(eps, workers=args.workers)
    head = {"device": provenance.device(), "commit": provenance.commit(), "pool_episodes": pool.size}
    print(json.dumps(head))
    configs = [EnvConfig(num_objects=4, resolution=r, collision=args.collision) for r in args.res]
    if args.extra:
        configs += [
            dataclasses.replace(configs[0], collision="analytic" if configs[0].collision == "mjx" else "mjx"),
            dataclasses.replace(configs[0], oracle_map="occ_obj"),
            dataclasses.replace(configs[0], render=False),
        ]
    rows = []
    for cfg in configs:
        for b in args.worlds:
            try:
                row = measure(pool, cfg, b, args.steps, args.repeats)
            except Exception as err:  # out of memory on a big batch: report and go on
                row = {
                    "worlds": b,
                    "resolution": cfg.resolution,
                    "collision": cfg.collision,
                    "error": repr(err)[:200],
                }
            row.update(head)
            rows.append(row)
            print(json.dumps(row), flush=True)
            append_json_line(args.out, row)


if __name__ == "__main__":
    main()
