"""Batching and auto-reset around the package's envs (jittable; mujoco_playground/brax style).

The auto-reset wrapper uses the protocol `env.base.PoolEnv` declares: ``transition``, ``finish`` and
``fresh_episode``, and a ``done`` flag on the pipeline state. Like the envs, the wrappers are pytrees
whose only data is the core env's episode pool, so a wrapped env passes into jit as an argument.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State, Wrapper

from longhot_mjx.env.base import PoolEnv
from longhot_mjx.errors import LongHotError


def _register(cls: type, static: tuple[str, ...]) -> type:
    """Register wrapper class `cls` as a pytree: child ``env``, static attributes `static`."""

    def flatten(w: Wrapper) -> tuple[tuple[Env], tuple[Any, ...]]:
        return (w.env,), tuple(getattr(w, name) for name in static)

    def unflatten(aux: tuple[Any, ...], children: tuple[Env]) -> Wrapper:
        w = object.__new__(cls)
        w.env = children[0]
        for name, value in zip(static, aux, strict=True):
            setattr(w, name, value)
        w.__post_unflatten__()
        return w

    jax.tree_util.register_pytree_node(cls, flatten, unflatten)
    return cls


class AutoResetWrapper(Wrapper):
    """On ``done``, start a new episode drawn from the pool in the same step (observed once).

    The finished episode's metrics stay in ``info["episode_metrics"]`` with ``info["episode_done"]`` set,
    and ``done`` is 1 for that step, so training code can log them and cut the returns there.
    """

    def __init__(self, env: Env):
        super().__init__(env)
        self.__post_unflatten__()

    def __post_unflatten__(self) -> None:
        self._core = self.env.unwrapped
        if not isinstance(self._core, PoolEnv):
            raise LongHotError(f"AutoResetWrapper needs a PoolEnv, got {type(self._core).__name__}")

    def step(self, state: State, action: jax.Array) -> State:
        core = self._core
        world, reward, metrics, info = core.transition(state, action)
        rng, sub = jax.random.split(info["rng"])
        fresh, fresh_info = core.fresh_episode(sub)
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

    def __post_unflatten__(self) -> None:
        pass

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


_register(AutoResetWrapper, ())
_register(VmapWrapper, ("batch_size",))


def make_batched_env(env: Env, batch_size: int, auto_reset: bool = True) -> VmapWrapper:
    """`VmapWrapper(AutoResetWrapper(env))` (or without auto-reset)."""
    inner = AutoResetWrapper(env) if auto_reset else env
    return VmapWrapper(inner, batch_size)
