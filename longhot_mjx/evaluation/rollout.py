"""The batched rollout of a flat method and the schedule of an evaluation, shared by the evaluation
(`evaluation.evaluate`), its videos (`evaluation.video`), the object-nav evaluation and HTP's host loop.

A rollout runs a batch of B worlds of a pool, with one policy, as one compiled `lax.while_loop` until every
world is done (`rollout_batch`, built from `rollout_step`); the batched env is an argument of the program,
never a constant inside it (`env.base.PoolEnv`). An evaluation's batches and their keys come from
`batch_schedule` alone, so a part of an evaluation (`check_range`) and a pool chunk (`pool_chunks`) run the
very batches of the whole.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator

import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.metrics import METRIC_NAMES
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.env.transport import TransportEnv
from longhot_mjx.env.wrappers import VmapWrapper
from longhot_mjx.errors import ConfigError
from longhot_mjx.evaluation.methods import Policy
from longhot_mjx.evaluation.registry import make_policy

#: The final metrics of a world that an evaluation records (each a float per episode).
RECORD_KEYS = (*METRIC_NAMES, "g_pl", "steps")


def rollout_step(env: VmapWrapper, policy: Policy) -> Callable[[tuple], tuple]:
    """One step of a batched rollout: ``(state, policy carry, key) -> (state, policy carry, key)``."""
    pool = env.unwrapped.pool

    def body(carry):
        state, pcarry, key = carry
        key, sub = jax.random.split(key)
        action, pcarry = policy.act(pool, state, pcarry, sub)
        return env.step(state, action), pcarry, key

    return body


def rollout_batch(
    env: VmapWrapper, policy: Policy, episodes: jnp.ndarray, key: jax.Array
) -> dict[str, jnp.ndarray]:
    """Run the worlds of pool episodes `episodes` (B,) to the end; the final metrics, each (B,)."""
    batch = episodes.shape[0]
    state = env.reset_to(episodes, key)

    def cond(carry):
        state, _, _ = carry
        return ~jnp.all(state.pipeline_state.done)

    state, _, _ = jax.lax.while_loop(cond, rollout_step(env, policy), (state, policy.init(batch), key))
    return {k: state.metrics[k] for k in RECORD_KEYS}


def batch_schedule(size: int, batch_size: int, seed: int) -> Iterator[tuple[np.ndarray, int, jax.Array]]:
    """The batches of an evaluation of `size` pool episodes, in order.

    Yields (pool indices int (B,) with B = min(batch_size, size), the number of leading indices that
    are real (the last batch is padded with repeats), the batch's key).
    """
    batch = min(batch_size, size)
    key = jax.random.PRNGKey(seed)
    for start in range(0, size, batch):
        key, sub = jax.random.split(key)
        yield np.arange(start, start + batch) % size, min(batch, size - start), sub


def make_rollout(
    method: str, pool: EpisodePool, config: EnvConfig, checkpoint: str | None = None
) -> tuple[Policy, VmapWrapper]:
    """The policy of `method` and the batched environment it runs in (with the policy's env overrides)."""
    policy = make_policy(method, pool, config, checkpoint)
    config = dataclasses.replace(config, **policy.env_overrides)
    return policy, VmapWrapper(TransportEnv(pool, config))


#: Episodes held in one episode pool by `evaluate_episodes` (a large-scene episode's fields take ~8 MB).
POOL_EPISODES = 256


def pool_chunks(size: int, pool_episodes: int, multiple: int = 1) -> list[tuple[int, int]]:
    """(start, stop) of consecutive chunks of `size` episodes, each at most `pool_episodes` long (rounded
    down to a multiple of `multiple`, at least one `multiple`)."""
    if pool_episodes < 1:
        raise ConfigError(f"pool_episodes must be >= 1, got {pool_episodes}")
    step = max(pool_episodes // multiple, 1) * multiple
    return [(a, min(a + step, size)) for a in range(0, size, step)]


def check_range(size: int, episode_range: tuple[int, int] | None, multiple: int = 1) -> tuple[int, int]:
    """(start, stop) of the episodes to run of an evaluation of `size` (all of them for None).

    A part of an evaluation gives the records that the whole evaluation gives its episodes only if its
    batches are the whole's: `start` and (unless it is `size`) `stop` must be multiples of `multiple`
    (the batch size of a flat method; 1 for HTP, whose keys are per episode).
    """
    if episode_range is None:
        return 0, size
    start, stop = episode_range
    if not 0 <= start < stop <= size:
        raise ConfigError(f"episode range {start}:{stop} is not within the {size} episodes (0:{size})")
    if start % multiple or (stop != size and stop % multiple):
        raise ConfigError(
            f"episode range {start}:{stop}: start and stop (unless it is the last episode, {size}) must be "
            f"multiples of the batch size {multiple}, so that its batches are those of the whole evaluation"
        )
    return start, stop
