"""Policies that `longhot evaluate` can run, by name (each acts on a batch of worlds inside jit)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import State

from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.pool import EpisodePool

#: (state (batched), carry, key) -> (actions int32 (B,), carry)
ActFn = Callable[[State, Any, jax.Array], tuple[jnp.ndarray, Any]]


@dataclasses.dataclass(frozen=True)
class Policy:
    """A batched policy: `init(batch)` gives its carry (e.g. a recurrent state), `act` picks actions."""

    name: str
    init: Callable[[int], Any]
    act: ActFn
    #: What the environment must provide (e.g. render=False for privileged agents).
    env_overrides: dict[str, Any] = dataclasses.field(default_factory=dict)
    checkpoint: str | None = None


def scripted_policy(pool: EpisodePool, config: EnvConfig, checkpoint: str | None = None) -> Policy:
    """The privileged scripted agent (`agents.scripted`); needs no rendering."""
    from longhot_mjx.agents.scripted import scripted_action

    if checkpoint is not None:
        raise ValueError("the scripted method takes no checkpoint")

    def act(state: State, carry: Any, key: jax.Array) -> tuple[jnp.ndarray, Any]:
        keys = jax.random.split(key, state.reward.shape[0])
        return jax.vmap(lambda w, k: scripted_action(pool, w, config, k))(state.pipeline_state, keys), carry

    return Policy(name="scripted", init=lambda batch: (), act=act, env_overrides={"render": False})


#: name -> factory(pool, env_config, checkpoint) -> Policy
METHODS: dict[str, Callable[..., Policy]] = {
    "scripted": scripted_policy,
}


def make_policy(name: str, pool: EpisodePool, config: EnvConfig, checkpoint: str | None = None) -> Policy:
    """The policy of method `name` (one of `METHODS`)."""
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; known: {sorted(METHODS)}")
    return METHODS[name](pool, config, checkpoint)
