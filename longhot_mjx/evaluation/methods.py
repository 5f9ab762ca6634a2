"""The batched policies of the flat methods (each acts on a batch of worlds inside jit); which exist, by
name, is the method registry's (`evaluation.registry.make_policy`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import State

from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.pool import EpisodePool

#: (pool, state (batched), carry, key) -> (actions int32 (B,), carry); the pool is the env's, passed in
#: as data by the rollout (`env.base.PoolEnv`), never captured.
ActFn = Callable[[EpisodePool, State, Any, jax.Array], tuple[jnp.ndarray, Any]]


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
    # `pool` is not captured: `act` reads the pool its rollout passes.
    """The privileged scripted agent (`agents.scripted`); needs no rendering."""
    from longhot_mjx.agents.scripted import scripted_action
    from longhot_mjx.errors import ConfigError

    if checkpoint is not None:
        raise ConfigError("the scripted method takes no checkpoint")

    def act(pool: EpisodePool, state: State, carry: Any, key: jax.Array) -> tuple[jnp.ndarray, Any]:
        keys = jax.random.split(key, state.reward.shape[0])
        return jax.vmap(lambda w, k: scripted_action(pool, w, config, k))(state.pipeline_state, keys), carry

    return Policy(name="scripted", init=lambda batch: (), act=act, env_overrides={"render": False})


#: The env settings that a trained flat agent's checkpoint fixes (what it observes): an evaluation runs
#: with the checkpoint's values, records them, and refuses a --set that contradicts them.
CHECKPOINT_ENV_FIELDS = ("render", "oracle_map", "resolution", "max_depth", "map_size", "map_extent")


def checkpoint_env_settings(trained: EnvConfig) -> dict[str, Any]:
    """The `CHECKPOINT_ENV_FIELDS` of the env config an agent was trained with."""
    return {f: getattr(trained, f) for f in CHECKPOINT_ENV_FIELDS}


def env_config_run(method: str, config: EnvConfig, checkpoint: str | None) -> EnvConfig:
    """The task config an evaluation of `method` runs with: `config` with a trained agent's observation
    settings from its checkpoint (`checkpoint_env_settings`); reads only the checkpoint's JSON files.

    (The scripted agent's rollout also turns rendering off, a speed switch on which no record depends.)
    """
    if method == "scripted" or checkpoint is None:
        return config
    from longhot_mjx.training.checkpoint import read_checkpoint_info
    from longhot_mjx.training.run import latest_checkpoint

    trained = read_checkpoint_info(latest_checkpoint(checkpoint)).env_config
    return dataclasses.replace(config, **checkpoint_env_settings(trained))


def checkpoint_policy(kind: str) -> Callable[..., Policy]:
    """A factory of the trained flat agent `kind` (`agents.kinds.AGENT_KINDS`) loaded from a checkpoint
    folder.

    The GRU carry is zeroed where a world's episode starts (its step counter is 0); actions are sampled
    from the policy with the rollout's key. The env gets the checkpoint's rendering and oracle map settings.
    """

    def factory(pool: EpisodePool, config: EnvConfig, checkpoint: str | None = None) -> Policy:
        from longhot_mjx.errors import CheckpointError
        from longhot_mjx.training.checkpoint import load_policy

        name = kind.replace("_", "-")
        if checkpoint is None:
            raise CheckpointError(f"method {name!r} needs a checkpoint folder (--checkpoint PATH)")
        from longhot_mjx.training.run import latest_checkpoint

        checkpoint = str(latest_checkpoint(checkpoint))  # a run folder means its newest checkpoint
        loaded = load_policy(checkpoint, kind)
        trained = loaded.info.env_config
        if trained.num_objects != pool.num_objects:
            raise CheckpointError(
                f"{checkpoint}: the agent was trained with K={trained.num_objects} targets, "
                f"the episodes have K={pool.num_objects}"
            )
        overrides = checkpoint_env_settings(trained)

        def act(pool: EpisodePool, state: State, carry: Any, key: jax.Array) -> tuple[jnp.ndarray, Any]:
            resets = state.pipeline_state.step == 0
            actions, carry = loaded.act(carry, state.obs, resets, key)
            return actions, carry

        return Policy(
            name=name, init=loaded.initial_carry, act=act, env_overrides=overrides, checkpoint=str(checkpoint)
        )

    return factory
