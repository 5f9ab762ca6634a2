"""The privileged scripted m-ON agent as an evaluation policy (the registry's ``scripted-multion``)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import State

from longhot_mjx.env.multion import MultiONConfig
from longhot_mjx.env.multion_pool import MultiONPool
from longhot_mjx.errors import ConfigError
from longhot_mjx.evaluation.methods import Policy


def multion_scripted_policy(
    pool: MultiONPool, config: MultiONConfig, checkpoint: str | None = None
) -> Policy:
    """The privileged scripted m-ON agent (`agents.multion_scripted`); needs no rendering. `act` reads the
    pool its rollout passes (`pool` here is not captured)."""
    from longhot_mjx.agents.multion_scripted import multion_scripted_action

    if checkpoint is not None:
        raise ConfigError("the scripted method takes no checkpoint")

    def act(pool: MultiONPool, state: State, carry: Any, key: jax.Array) -> tuple[jnp.ndarray, Any]:
        keys = jax.random.split(key, state.reward.shape[0])
        actions = jax.vmap(lambda s, k: multion_scripted_action(pool, s, config, k))(
            state.pipeline_state, keys
        )
        return actions, carry

    return Policy(name="scripted-multion", init=lambda batch: (), act=act, env_overrides={"render": False})
