"""End-to-end PPO training throughput: env + rendering + policy inference + the PPO update, env steps/s.

For each train config and batch size, one `Trainer` (its episode pool built once per config) runs
`--updates` updates after a first, compiling one; each timed update ends when its metrics reach the host.
The rate is env steps per update / (median update time), the env steps being transport steps: num_envs x
num_steps for the flat agents, the ``primitive_steps`` an update reports for OracleMap-Waypoints (whose one
PPO step is a decision of up to t_k transport steps; the row also gives its decisions per second). Several
configs in one call run one after the other on the same device (e.g. a baseline beside NoMap). Printed and
appended as JSON lines with the device and commit.

    python bench/bench_train.py --config configs/train/nomap.yaml [more configs] --worlds 1024 2048 4096
        [--updates 3] [--episodes 200] [--workers 16] [--out results.jsonl] [--memory] [KEY=VALUE ...]

With ``--memory`` each update is only compiled and XLA's memory analysis of it reported (bytes of arguments,
outputs and temporaries), e.g. to size ``grad_microbatches`` for a device. With ``--flops`` no env is built:
XLA's cost analysis of the network's forward pass over 256 observations (one time step) gives its
floating-point operations per observation (a PPO update runs it once per env step in the rollout and,
with its gradient, about three times per epoch).
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import jax

from longhot_mjx import provenance
from longhot_mjx.files import append_json_line
from longhot_mjx.training.ppo import build_env, load_train_config, make_train


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", required=True, nargs="+", help="train config(s), timed one after the other")
    ap.add_argument("overrides", nargs="*")
    ap.add_argument("--worlds", type=int, nargs="+", default=[2048])
    ap.add_argument("--updates", type=int, default=3)
    ap.add_argument("--episodes", type=int, default=200, help="episodes in the pool")
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--out", default=None)
    ap.add_argument(
        "--memory",
        action="store_true",
        help="only compile each update and report XLA's memory analysis (arguments, temporaries)",
    )
    ap.add_argument("--flops", action="store_true", help="only the network's forward FLOPs per observation")
    args = ap.parse_args()

    for config in args.config:
        if args.flops:
            append_json_line(args.out, flops_row(load_train_config(config, args.overrides)))
        else:
            bench_config(config, args)


def scaled_minibatches(base, worlds: int) -> int:
    """The config's minibatch size in worlds kept at `worlds` worlds (its own count at its own num_envs),
    so that a row times the config's recipe: as many Adam steps per world as it trains with."""
    per = base.num_envs // base.num_minibatches
    if worlds % per:
        raise SystemExit(f"--worlds {worlds} is not a multiple of the config's {per} worlds per minibatch")
    return worlds // per


def bench_config(path: str, args: argparse.Namespace) -> None:
    """Time (or, with ``--memory``, compile and measure) the updates of one train config."""
    base = load_train_config(path, [*args.overrides, f"num_episodes={args.episodes}"])
    env = build_env(base, workers=args.workers)
    for worlds in args.worlds:
        cfg = dataclasses.replace(base, num_envs=worlds, num_minibatches=scaled_minibatches(base, worlds))
        trainer = make_train(cfg, env)
        if args.memory:
            append_json_line(args.out, memory_row(cfg, trainer))
            continue
        compile_s, times, history = time_updates(trainer, jax.random.PRNGKey(0), args.updates)
        ppo_steps = worlds * cfg.num_steps
        # Transport steps per update: the decision env reports them; a flat agent's are its PPO steps.
        env_steps = statistics.median(h.get("primitive_steps", ppo_steps) for h in history[1:] or history)
        row = {
            "bench": "train",
            "agent": cfg.agent,
            "worlds": worlds,
            "num_steps": cfg.num_steps,
            "num_minibatches": cfg.num_minibatches,
            "update_epochs": cfg.update_epochs,
            "resolution": trainer.env.unwrapped.config.resolution,
            "compute_dtype": cfg.network.compute_dtype,
            "env_steps_per_update": env_steps,
            "ppo_steps_per_update": ppo_steps,
            "median_update_s": statistics.median(times),
            "env_steps_per_s": env_steps / statistics.median(times),
            "ppo_steps_per_s": ppo_steps / statistics.median(times),
            "first_update_s": compile_s,
            "devices": len(trainer.devices),
            "device": provenance.device(),
            "commit": provenance.commit(),
        }
        print(
            f"{cfg.agent} {worlds} worlds x {cfg.num_steps} steps, {cfg.num_minibatches} minibatches, "
            f"{cfg.network.compute_dtype} encoders: "
            f"{row['env_steps_per_s'] / 1e3:.1f}K env steps/s (update {row['median_update_s']:.2f} s, "
            f"first {compile_s:.1f} s) on {row['device']}",
            flush=True,
        )
        append_json_line(args.out, row)
        del trainer


def time_updates(trainer, rng, updates: int) -> tuple[float, list[float], list[dict[str, float]]]:
    """(first update s, the next `updates` update times in s, every update's metrics) of a fresh run.

    Each update is timed until its metrics reach the host; the first one compiles."""
    runner = trainer.init(rng)
    times, history = [], []
    for _ in range(updates + 1):
        t0 = time.perf_counter()
        runner, m = trainer.update(runner)
        history.append({k: float(v) for k, v in jax.device_get(m).items()})
        times.append(time.perf_counter() - t0)
    return times[0], times[1:], history


def flops_row(cfg, batch: int = 256) -> dict:
    """XLA's count of the forward pass's floating-point operations per observation of `cfg`'s network."""
    import jax.numpy as jnp

    from longhot_mjx.agents.networks import count_params, dummy_obs, init_params
    from longhot_mjx.training.ppo import load_task_config

    env_config = load_task_config(cfg)
    net, params = init_params(cfg.agent, cfg.network, env_config, jax.random.PRNGKey(0))
    obs = dummy_obs(cfg.agent, env_config, batch)
    carry, resets = net.initial_carry(batch), jnp.ones((1, batch), bool)
    cost = jax.jit(net.apply).lower(params, carry, obs, resets).compile().cost_analysis()
    cost = cost[0] if isinstance(cost, list | tuple) else cost
    row = {
        "bench": "network_flops",
        "agent": cfg.agent,
        "map_size": getattr(env_config, "map_size", None),
        "resolution": env_config.resolution,
        "forward_flops_per_obs": float(cost["flops"]) / batch,
        "params": count_params(params),
        "device": provenance.device(),
        "commit": provenance.commit(),
    }
    print(
        f"{cfg.agent} (map {row['map_size']}, {row['resolution']} px): "
        f"{row['forward_flops_per_obs'] / 1e6:.1f} MFLOP per observation forward, "
        f"{row['params']:,} parameters",
        flush=True,
    )
    return row


def memory_row(cfg, trainer) -> dict:
    """XLA's memory analysis of one update of `cfg` (compiled, not run), printed."""
    mem = trainer.update_memory()
    row = {
        "bench": "train_memory",
        "agent": cfg.agent,
        "worlds": cfg.num_envs,
        "num_steps": cfg.num_steps,
        "num_minibatches": cfg.num_minibatches,
        "grad_microbatches": cfg.grad_microbatches,
        **{f"{k}_bytes": v for k, v in mem.items()},
        "devices": len(trainer.devices),
        "device": provenance.device(),
        "commit": provenance.commit(),
    }
    print(
        f"{cfg.agent} {cfg.num_envs} worlds, {cfg.num_minibatches} minibatches x {cfg.grad_microbatches} "
        f"gradient slices: temporaries {mem['temporaries'] / 2**30:.2f} GiB, arguments "
        f"{mem['arguments'] / 2**30:.2f} GiB on {row['device']}",
        flush=True,
    )
    return row


if __name__ == "__main__":
    main()
