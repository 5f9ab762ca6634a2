"""The PPO run's configuration (`TrainConfig`, read from ``configs/train/*.yaml``) and the training env it
names (`build_env`): host code, shared by `training.ppo`, the run driver and the sweeps.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Iterable

from longhot_mjx.agents.kinds import AGENT_KINDS, agent_kind
from longhot_mjx.agents.networks import NetworkConfig
from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.objectnav import ObjectNavConfig, ObjectNavEnv
from longhot_mjx.env.transport import TransportEnv


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Recurrent PPO run: agent, task source and hyper-parameters
    (MultiON's values, docs/task.md §7, as defaults)."""

    #: A registered agent kind (`agents.kinds`): nomap, oraclemap_occ, oraclemap_occ_obj, objectnav, ...
    agent: str = "nomap"
    network: NetworkConfig = dataclasses.field(default_factory=NetworkConfig)
    #: Env config YAML (None: the packaged configs/env/transport.yaml, or objectnav.yaml for the objectnav
    #: agent) and dotted overrides on top of it.
    env_config: str | None = None
    env_overrides: tuple[str, ...] = ()
    #: Training episodes: `sample_episodes(split, level, num_episodes, K, episode_seed)`; K is the env
    #: config's num_objects, or `objectnav_num_objects` for object-nav (its targets are their objects).
    objectnav_num_objects: int = 4
    split: str = "train"
    level: str = "default"
    num_episodes: int = 1000
    episode_seed: int = 0
    #: The run trains on this many consecutive sets of `num_episodes` episodes in turn (set i: episodes
    #: i * num_episodes ... of the same stream), an equal share of the updates each, so that
    #: episode_sets x num_episodes distinct episodes train it with num_episodes on the device
    #: (`training.episode_sets`; the next set is built on the host while the current one trains).
    episode_sets: int = 1
    seed: int = 0
    num_envs: int = 64
    num_steps: int = 128
    total_env_steps: int = 40_000_000
    update_epochs: int = 2
    num_minibatches: int = 4
    lr: float = 2.5e-4
    adam_eps: float = 1e-5
    anneal_lr: bool = True
    clip_eps: float = 0.2
    anneal_clip: bool = True
    clip_value: bool = True
    normalize_advantages: bool = True
    gamma: float = 0.99
    gae_lambda: float = 0.95
    ent_coef: float = 0.01
    vf_coef: float = 0.5
    max_grad_norm: float = 0.2
    #: Unroll the epoch x minibatch loops: XLA:CPU runs convolution gradients inside a while loop about
    #: 8x slower (measured), at the price of a longer compile; scan (False) compiles faster.
    unroll_minibatches: bool = False
    #: Each minibatch's gradient summed over this many equal slices of its worlds (`lax.scan`): the same
    #: update (advantages normalised over the whole minibatch) in 1/grad_microbatches of the activation
    #: memory, for agents whose minibatch does not fit the device (the oracle maps at 2,048 worlds).
    grad_microbatches: int = 1

    def __post_init__(self) -> None:
        if self.agent not in AGENT_KINDS:
            raise ValueError(f"agent must be one of {', '.join(AGENT_KINDS)}, got {self.agent!r}")
        names = ("num_envs", "num_steps", "total_env_steps", "update_epochs", "num_minibatches")
        for name in (*names, "grad_microbatches", "episode_sets"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if self.num_envs % self.num_minibatches:
            raise ValueError(
                f"num_envs ({self.num_envs}) must be a multiple of num_minibatches ({self.num_minibatches})"
            )
        per_minibatch = self.num_envs // self.num_minibatches
        if per_minibatch % self.grad_microbatches:
            raise ValueError(
                f"a minibatch's worlds (num_envs / num_minibatches = {per_minibatch}) "
                f"must be a multiple of grad_microbatches ({self.grad_microbatches})"
            )
        if self.total_env_steps < self.num_envs * self.num_steps:
            raise ValueError(
                f"total_env_steps ({self.total_env_steps}) is less than one rollout "
                f"(num_envs x num_steps = {self.num_envs * self.num_steps})"
            )
        if self.episode_sets > self.num_updates:
            raise ValueError(
                f"episode_sets ({self.episode_sets}) exceeds the run's {self.num_updates} updates "
                "(each set trains at least one update)"
            )
        if not (0 < self.gamma <= 1 and 0 <= self.gae_lambda <= 1):
            raise ValueError("gamma must be in (0, 1] and gae_lambda in [0, 1]")
        if self.lr <= 0 or self.clip_eps <= 0 or self.max_grad_norm <= 0:
            raise ValueError("lr, clip_eps and max_grad_norm must be positive")

    @property
    def num_updates(self) -> int:
        """PPO updates in the run: total_env_steps // (num_envs * num_steps)."""
        return self.total_env_steps // (self.num_envs * self.num_steps)


def load_train_config(path: str | os.PathLike | None = None, overrides: Iterable[str] = ()) -> TrainConfig:
    """A `TrainConfig` from a YAML file (e.g. ``configs/train/nomap.yaml``) and dotted overrides (host)."""
    from longhot_mjx.config import load_config

    return load_config(TrainConfig, path, overrides)


def load_task_config(config: TrainConfig) -> EnvConfig | ObjectNavConfig:
    """The env config of `config` (host): its agent kind's task config, checked for the agent's needs."""
    return agent_kind(config.agent).load_env_config(config.env_config, config.env_overrides)


def build_env(config: TrainConfig, workers: int = 1) -> TransportEnv | ObjectNavEnv:
    """The training env of `config` (host): its env config, episodes sampled and pooled (`workers`
    processes), agent checked."""
    kind = agent_kind(config.agent)
    env_config = load_task_config(config)
    k = kind.task.episode_objects(config, env_config)
    return kind.make_env(kind.task.training_pool(config, k, workers), env_config)


__all__ = ["TrainConfig", "build_env", "load_task_config", "load_train_config"]
