"""Batching and auto-reset around `TransportEnv` and `ObjectNavEnv` (jittable; mujoco_playground/brax style).

The auto-reset wrapper needs from the core env: ``transition(state, action) -> (pipeline_state, reward,
metrics, info)``, ``finish(state, pipeline_state, reward, metrics, info, done=...)``, a ``done`` flag on
the pipeline state and, optionally, ``fresh_episode(rng) -> (pipeline_state, info entries)`` (without
it, the transport env's pool draw is used).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper

from longhot_mjx.env.transport import TransportEnv
from longhot_mjx.errors import LongHotError


def _transport_fresh_episode(core: TransportEnv, rng: jax.Array) -> tuple[Any, dict[str, jax.Array]]:
    """A new transport episode drawn from the pool, and the info entries that depend on it."""
    fresh = core.initial_world(jax.random.randint(rng, (), 0, core.pool.size))
    return fresh, {"initial_goal_distance": core.initial_goal_distance(fresh)}


class AutoResetWrapper(Wrapper):
    """On ``done``, start a new episode drawn from the pool in the same step (observed once).

    The finished episode's metrics stay in ``info["episode_metrics"]`` with ``info["episode_done"]`` set,
    and ``done`` is 1 for that step, so training code can log them and cut the returns there.
    """

    def __init__(self, env: Env):
        super().__init__(env)
        self._core = env.unwrapped

    def step(self, state: State, action: jax.Array) -> State:
        core = self._core
        world, reward, metrics, info = core.transition(state, action)
        rng, sub = jax.random.split(info["rng"])
        if hasattr(core, "fresh_episode"):
            fresh, fresh_info = core.fresh_episode(sub)
        else:
            fresh, fresh_info = _transport_fresh_episode(core, sub)
        done = world.done
        next_world = jax.tree.map(lambda a, b: jnp.where(done, a, b), fresh, world)
        info = dict(info)
        info["rng"] = rng
        for key, value in fresh_info.items():
            info[key] = jnp.where(done, value, info[key])
        return core.finish(state, next_world, reward, metrics, info, done=done)


class VmapWrapper(Wrapper):
    """Many worlds at once: ``reset(rng (B, 2))`` and ``step(state, action (B,))``."""

    def __init__(self, env, batch_size: int | None = None):
        super().__init__(env)
        self.batch_size = batch_size

    def reset(self, rng: jax.Array) -> State:
        if rng.ndim != 2:
            if self.batch_size is None:
                raise LongHotError(f"VmapWrapper.reset expects a batch of keys (B, 2), got shape {rng.shape}")
            rng = jax.random.split(rng, self.batch_size)
        if self.batch_size is not None and rng.shape[0] != self.batch_size:
            raise LongHotError(f"VmapWrapper.reset: {rng.shape[0]} keys for a batch of {self.batch_size}")
        return jax.vmap(self.env.reset)(rng)

    def step(self, state: State, action: jax.Array) -> State:
        action = jnp.asarray(action)
        batch = state.reward.shape[0]
        if action.shape != (batch,):
            raise LongHotError(f"VmapWrapper.step expects actions of shape ({batch},), got {action.shape}")
        if not isinstance(action, jax.core.Tracer):
            bad = (action < 0) | (action >= self.env.action_size)
            if bool(jnp.any(bad)):
                raise LongHotError(
                    f"actions outside the action set 0..{self.env.action_size - 1} at batch indices "
                    f"{jnp.nonzero(bad)[0].tolist()}"
                )
        return jax.vmap(self.env.step)(state, action)

    def reset_to(self, episodes: jax.Array, rng: jax.Array | None = None) -> State:
        """Start the given pool episodes (B,) in the B worlds (`rng` seeds later auto-resets)."""
        core = self.env.unwrapped
        episodes = jnp.asarray(episodes, jnp.int32)
        keys = jax.random.split(jax.random.PRNGKey(0) if rng is None else rng, episodes.shape[0])
        return jax.vmap(core.reset_to)(episodes, keys)


def make_batched_env(env: Env, batch_size: int, auto_reset: bool = True) -> VmapWrapper:
    """`VmapWrapper(AutoResetWrapper(env))` (or without auto-reset)."""
    inner = AutoResetWrapper(env) if auto_reset else env
    return VmapWrapper(inner, batch_size)
