"""The base of the package's environments: one world over an episode pool, as a JAX pytree (jittable).

`PoolEnv` is brax's `Env` with two additions that every env of the package (`TransportEnv`,
`ObjectNavEnv`, ...) shares:

- **The pool is data.** An env is a pytree whose only child is its `EpisodePool`; its config and its
  compiled parts (the renderer, the collision test) are static. A jitted function that takes the env as an
  argument therefore receives the pool as traced arrays instead of baking hundreds of MB of fields into
  the program as constants, and `with_pool` swaps in another pool of the same shapes without recompiling
  (the evaluation's pool chunks, a training pool refreshed with new episodes). This is the one way the
  package passes episodes into jit: training, evaluation, videos, HTP and the gymnasium env all do it.
- **The auto-reset protocol is declared**: `transition` (rules, rewards and metrics of a step, no
  observation), `finish` (observe and assemble the next `State`) and `fresh_episode` (a new episode drawn
  from the pool, for `env.wrappers.AutoResetWrapper`).

Subclasses set `action_size` and implement `reset`, `reset_to`, `transition`, `finish` and
`fresh_episode`; `static_fields` lists the attributes besides
``pool`` that the pytree carries as static data (each hashable).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, ClassVar

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import Env, State

from longhot_mjx.env.collision import analytic_collides
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.errors import LongHotError

#: (pool, episode, xy (2,)) -> bool (): the agent disc at xy would touch an obstacle of that episode.
CollidesFn = Callable[[EpisodePool, jnp.ndarray, jnp.ndarray], jnp.ndarray]


def pool_analytic_collides(pool: EpisodePool, ep: jnp.ndarray, xy: jnp.ndarray) -> jnp.ndarray:
    """The analytic disc-box test against episode `ep`'s boxes (`env.collision`)."""
    return analytic_collides(xy, pool.box_min[ep], pool.box_max[ep], pool.box_valid[ep])


def make_collides(kind: str, pool: EpisodePool) -> CollidesFn:
    """The collision test of back-end `kind` ("analytic" or "mjx") for pools with `pool`'s box slots."""
    if kind == "analytic":
        return pool_analytic_collides
    if kind == "mjx":
        from longhot_mjx.env.mjx_collision import make_mjx_collides

        return make_mjx_collides(pool.slots)
    raise LongHotError(f"collision must be analytic or mjx, got {kind!r}")


class PoolEnv(Env):
    """One world over an `EpisodePool` (see the module docstring)."""

    #: Attributes besides ``pool`` carried as the pytree's static data (hashable; compared by value).
    static_fields: ClassVar[tuple[str, ...]] = ("config", "_renderer", "_collides")
    pool: EpisodePool

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        jax.tree_util.register_pytree_node(cls, cls._flatten, functools.partial(_unflatten, cls))

    def _flatten(self) -> tuple[tuple[EpisodePool], tuple[Any, ...]]:
        return (self.pool,), tuple(getattr(self, name) for name in self.static_fields)

    def with_pool(self, pool: EpisodePool) -> PoolEnv:
        """The same env over another pool (same shapes: the compiled programs are reused)."""
        statics = tuple(getattr(self, name) for name in self.static_fields)
        return _unflatten(type(self), statics, (pool,))

    # -- brax Env interface ---------------------------------------------------------------------

    @property
    def observation_size(self) -> dict[str, tuple[int, ...]]:
        """Shapes of the observation dict's entries."""
        obs = jax.eval_shape(self.reset, jax.random.PRNGKey(0)).obs
        return {k: tuple(np.shape(v)) for k, v in obs.items()}

    @property
    def backend(self) -> str:
        return "mjx"

    def step(self, state: State, action: jax.Array) -> State:
        """One step: `transition`, then `finish`."""
        pipeline, reward, metrics, info = self.transition(state, action)
        return self.finish(state, pipeline, reward, metrics, info)

    # -- shared pieces --------------------------------------------------------------------------

    def checked_action(
        self, action: jax.Array, what: str = "the action set"
    ) -> tuple[jnp.ndarray, jnp.ndarray]:
        """(action int32 (), valid bool ()): a concrete action outside 0..action_size-1 raises
        `LongHotError` (naming `what`, the action set); inside jit an invalid one becomes -1 (a no-op) and
        ``valid`` is False, for ``info["invalid_action"]``."""
        action = jnp.asarray(action)
        n = self.action_size
        if action.shape != ():
            raise LongHotError(
                f"{type(self).__name__}.step takes one action of shape (), got shape {action.shape}"
            )
        if not isinstance(action, jax.core.Tracer):
            a = int(action)
            if not 0 <= a < n:
                raise LongHotError(f"action {a} is outside {what} 0..{n - 1}")
        valid = (action >= 0) & (action < n)
        return jnp.where(valid, action, -1).astype(jnp.int32), valid

    # -- the auto-reset protocol (subclasses) ---------------------------------------------------

    def reset(self, rng: jax.Array) -> State:
        """Start an episode drawn from the pool with `rng`."""
        raise NotImplementedError

    def reset_to(self, episode: jax.Array | int, rng: jax.Array | None = None) -> State:
        """Start pool episode `episode` (`rng` seeds what the episode draws later)."""
        raise NotImplementedError

    def transition(self, state: State, action: jax.Array) -> tuple[Any, jnp.ndarray, dict, dict]:
        """(pipeline state, reward, metrics, info) of one step, without the observation."""
        raise NotImplementedError

    def finish(
        self,
        state: State,
        pipeline: Any,
        reward: jnp.ndarray,
        metrics: dict[str, jnp.ndarray],
        info: dict[str, Any],
        done: jnp.ndarray | None = None,
    ) -> State:
        """Observe `pipeline` and assemble the next `State` (``done``: default the pipeline's own)."""
        raise NotImplementedError

    def fresh_episode(self, rng: jax.Array) -> tuple[Any, dict[str, jnp.ndarray]]:
        """(pipeline state of a new episode drawn with `rng`, the info entries that depend on it)."""
        raise NotImplementedError


def _unflatten(cls: type, statics: tuple[Any, ...], children: tuple[EpisodePool]) -> PoolEnv:
    env = object.__new__(cls)
    for name, value in zip(cls.static_fields, statics, strict=True):
        object.__setattr__(env, name, value)
    env.pool = children[0]
    return env


__all__ = ["CollidesFn", "PoolEnv", "make_collides", "pool_analytic_collides"]
