"""Digests of the programs the throughput benchmarks time, to check that a refactoring left them unchanged.

Prints the sha256 (first 16 hex digits) and length of the StableHLO text (no source locations) of:

* ``env``: `bench/bench_env.py`'s timed program, a `lax.scan` of `steps` batched transport steps over
  `worlds` worlds (64x64 RGB-D, analytic collision, random actions, auto-reset) on a pool of 8 default
  test episodes;
* ``train``: one PPO update of `bench/bench_train.py` for ``configs/train/nomap.yaml`` with `train_worlds`
  worlds x 16 steps and one minibatch, on 8 training episodes.

Two checkouts whose digests agree compile the same programs, so their throughput differs only by noise.
Lowering compiles nothing and runs nothing (a minute on a 2-core CPU, most of it sampling the episodes).

    python bench/program_digest.py [--worlds 64] [--steps 20] [--train-worlds 32]
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib

import jax

from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.pool import build_pool
from longhot_mjx.env.transport import TransportEnv
from longhot_mjx.env.wrappers import make_batched_env
from longhot_mjx.scenes.episodes import sample_episodes
from longhot_mjx.training.ppo import build_env, load_train_config, make_train


def digest(text: str) -> str:
    return f"{hashlib.sha256(text.encode()).hexdigest()[:16]} ({len(text)} characters)"


def env_program(worlds: int, steps: int) -> str:
    pool = build_pool(sample_episodes("test", "default", 8, 4, 0, 1), workers=1)
    cfg = EnvConfig(num_objects=4, resolution=64, collision="analytic")
    env = make_batched_env(TransportEnv(pool, cfg), worlds, auto_reset=True)

    def body(state, key):
        state = env.step(state, jax.random.randint(key, (worlds,), 0, 5))
        return state, state.reward

    run = jax.jit(lambda state, key: jax.lax.scan(body, state, jax.random.split(key, steps)))
    state = jax.eval_shape(env.reset, jax.random.PRNGKey(0))
    return run.lower(state, jax.random.PRNGKey(1)).as_text()


def train_program(worlds: int) -> str:
    cfg = load_train_config("configs/train/nomap.yaml", ["num_episodes=8", "num_steps=16"])
    cfg = dataclasses.replace(cfg, num_envs=worlds, num_minibatches=1)
    trainer = make_train(cfg, build_env(cfg, workers=1))
    runner = jax.eval_shape(trainer.init, jax.random.PRNGKey(0))
    return trainer.update_program.lower(trainer.env_arg, runner).as_text()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", type=int, default=64)
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--train-worlds", type=int, default=32)
    args = ap.parse_args()
    print("env", digest(env_program(args.worlds, args.steps)), flush=True)
    print("train", digest(train_program(args.train_worlds)), flush=True)


if __name__ == "__main__":
    main()
