"""The registry of agent kinds: what each trainable network reads, does and needs from its env.

An `AgentKind` is everything the rest of the package asks about an agent by name: the task it acts in
(the transport env, OracleMap-Waypoints' decision env over it, or HTP's object-nav env, each with its config
class, loader and env class), its action count, the inputs of its network (images or not, state vectors,
odometry, how many oracle-map channels), which network module builds it, and the env settings it needs
(``oracle_map``). Training, checkpoints, networks and evaluation look a kind up here instead of branching on
its name; a new kind is one `register_kind` call (plus its network inputs, if new).

    from longhot_mjx.agents.kinds import agent_kind
    kind = agent_kind("oraclemap_occ_obj")
    kind.map_channels, kind.env_overrides, kind.load_env_config(None, ["resolution=64"])
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterable
from typing import Any

from longhot_mjx.env.config import NUM_ACTIONS, EnvConfig, load_env_config
from longhot_mjx.env.multion import NUM_MULTION_ACTIONS, MultiONConfig, MultiONEnv, load_multion_config
from longhot_mjx.env.objectnav import (
    NUM_NAV_ACTIONS,
    NUM_TARGET_SLOTS,
    ObjectNavConfig,
    ObjectNavEnv,
    load_objectnav_config,
)
from longhot_mjx.env.transport import TransportEnv
from longhot_mjx.env.waypoints import NUM_DECISIONS, WaypointsConfig, WaypointsEnv, load_waypoints_config
from longhot_mjx.errors import ConfigError
from longhot_mjx.scenes.objects import K_MAX


@dataclasses.dataclass(frozen=True)
class Task:
    """An env family agents act in.

    Attributes:
      name: ``transport``, ``waypoints``, ``objectnav`` or ``multion``.
      config_class, load_config, env_class: its env config, the loader of its config files
        (``load_config(path, overrides)``) and its env (``env_class(pool, config)``).
      state_shapes: config -> {observation key: shape} of its non-visual state vectors.
      episode_objects: (train config, env config) -> K, the targets of the episodes it trains on.
      training_pool: (train config, K, workers, start=0) -> the episode pool it trains on (host): the
        train config's `num_episodes` episodes from index `start` sampled and pooled.
    """

    name: str
    config_class: type
    load_config: Callable[..., Any]
    env_class: type
    state_shapes: Callable[[Any], dict[str, tuple[int, ...]]]
    episode_objects: Callable[[Any, Any], int]
    training_pool: Callable[..., Any] = dataclasses.field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if self.training_pool is None:
            object.__setattr__(self, "training_pool", _transport_pool)


def _transport_pool(train: Any, k: int, workers: int, start: int = 0) -> Any:
    """Transport episodes `sample_episodes(split, level, num_episodes, K, episode_seed, start=start)`,
    pooled."""
    from longhot_mjx.env.pool import build_pool
    from longhot_mjx.scenes.episodes import sample_episodes

    episodes = sample_episodes(
        train.split, train.level, train.num_episodes, k, train.episode_seed, workers=workers, start=start
    )
    return build_pool(episodes, workers=workers)


def _multion_pool(train: Any, m: int, workers: int, start: int = 0) -> Any:
    """m-ON episodes `sample_multion_episodes(split, num_episodes, m, episode_seed, start=start)`, pooled
    (the train config's `level` does not apply)."""
    from longhot_mjx.env.multion_pool import build_multion_pool
    from longhot_mjx.scenes.multion_episodes import sample_multion_episodes

    episodes = sample_multion_episodes(
        train.split, train.num_episodes, m, train.episode_seed, workers=workers, start=start
    )
    return build_multion_pool(episodes, workers=workers)


TRANSPORT = Task(
    "transport",
    EnvConfig,
    load_env_config,
    TransportEnv,
    state_shapes=lambda c: {"hand": (c.num_objects + 1,), "goal_state": (c.num_objects,)},
    episode_objects=lambda train, env: env.num_objects,
)
# OracleMap-Waypoints' decision env: one action = a waypoint bin x {Pickup, Drop}, up to t_k transport steps.
WAYPOINTS = Task(
    "waypoints",
    WaypointsConfig,
    load_waypoints_config,
    WaypointsEnv,
    state_shapes=TRANSPORT.state_shapes,
    episode_objects=TRANSPORT.episode_objects,
)
# Object-nav episodes are transport episodes whose objects are the navigation targets; K is the train
# config's `objectnav_num_objects`.
OBJECTNAV = Task(
    "objectnav",
    ObjectNavConfig,
    load_objectnav_config,
    ObjectNavEnv,
    state_shapes=lambda c: {"target": (NUM_TARGET_SLOTS,)},
    episode_objects=lambda train, env: train.objectnav_num_objects,
)
# MultiON m-ON (docs/task.md §9): the current target's colour one-hot in place of O_h and O_g.
MULTION = Task(
    "multion",
    MultiONConfig,
    load_multion_config,
    MultiONEnv,
    state_shapes=lambda c: {"target": (K_MAX,)},
    episode_objects=lambda train, env: env.num_objects,
    training_pool=_multion_pool,
)


@dataclasses.dataclass(frozen=True)
class AgentKind:
    """One trainable agent (see the module docstring).

    Attributes:
      name: the kind's name in configs and checkpoints (``agent:``), e.g. ``oraclemap_occ_obj``.
      task: the env family it acts in.
      num_actions: size of its action set (the first `num_actions` actions of its task).
      state_inputs: observation keys of the non-visual vectors it reads, each through its own Dense layer,
        in this order (``hand``, ``goal_state`` for transport; ``target`` for object-nav).
      map_channels: oracle-map channels it reads (0: none; 1: occupancy; 2: occupancy and objects).
      env_overrides: env settings (config field -> value) it needs; `check_env` enforces them.
      description: one line for listings.
      network: the module that builds its network: ``flat`` (`agents.networks.ActorCritic`) or
        ``projneural`` (`agents.projneural.ProjNeuralActorCritic`).
      reads_images: its network reads RGB-D (the env must render); OracleMap-Waypoints reads none.
      reads_odometry: its network reads the ``odometry`` observation (ProjNeuralMap's pose).
    """

    name: str
    task: Task
    num_actions: int
    state_inputs: tuple[str, ...]
    map_channels: int = 0
    env_overrides: tuple[tuple[str, Any], ...] = ()
    description: str = ""
    network: str = "flat"
    reads_images: bool = True
    reads_odometry: bool = False

    def load_env_config(self, path: str | None = None, overrides: Iterable[str] = ()) -> Any:
        """Its task's env config from `path` (None: the packaged file) and dotted overrides, checked."""
        config = self.task.load_config(path, overrides)
        self.check_env(config)
        return config

    def make_env(self, pool: Any, config: Any) -> Any:
        """Its task's env over an episode pool."""
        return self.task.env_class(pool, config)

    def check_env(self, config: Any) -> None:
        """Raise `ConfigError` unless `config` is of its task, renders RGB-D (if read) and has its
        overrides."""
        if not isinstance(config, self.task.config_class):
            raise ConfigError(
                f"agent {self.name!r} needs a {self.task.config_class.__name__}, "
                f"got a {type(config).__name__}"
            )
        if self.reads_images and not config.render:
            raise ConfigError(f"agent {self.name!r} reads RGB-D: the env config needs render=true")
        for key, want in self.env_overrides:
            if getattr(config, key) != want:
                raise ConfigError(
                    f"agent {self.name!r} needs env {key}={want!r}, "
                    f"the env config has {getattr(config, key)!r}"
                )


AGENT_KINDS: dict[str, AgentKind] = {}


def register_kind(kind: AgentKind) -> AgentKind:
    """Add `kind` to the registry (its name must be new)."""
    if kind.name in AGENT_KINDS:
        raise ValueError(f"agent kind {kind.name!r} is registered already")
    AGENT_KINDS[kind.name] = kind
    return kind


def agent_kind(name: str) -> AgentKind:
    """The registered kind `name`; `ConfigError` naming the known ones otherwise."""
    try:
        return AGENT_KINDS[name]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown agent {name!r}; known: {', '.join(AGENT_KINDS)}") from None


_TRANSPORT_STATE = ("hand", "goal_state")
register_kind(
    AgentKind(
        "nomap",
        TRANSPORT,
        NUM_ACTIONS,
        _TRANSPORT_STATE,
        env_overrides=(("oracle_map", "none"),),
        description="flat recurrent PPO on RGB-D, O_h and O_g",
    )
)
register_kind(
    AgentKind(
        "oraclemap_occ",
        TRANSPORT,
        NUM_ACTIONS,
        _TRANSPORT_STATE,
        map_channels=1,
        env_overrides=(("oracle_map", "occ"),),
        description="NoMap plus the ground-truth occupancy map around the agent",
    )
)
register_kind(
    AgentKind(
        "oraclemap_occ_obj",
        TRANSPORT,
        NUM_ACTIONS,
        _TRANSPORT_STATE,
        map_channels=2,
        env_overrides=(("oracle_map", "occ_obj"),),
        description="NoMap plus the ground-truth occupancy and object map around the agent",
    )
)
register_kind(
    AgentKind(
        "oraclemap_waypoints",
        WAYPOINTS,
        NUM_DECISIONS,
        _TRANSPORT_STATE,
        map_channels=2,
        env_overrides=(("oracle_map", "occ_obj"),),
        description="OracleMap-Waypoints: a waypoint bin x {Pickup, Drop} per t_k steps, from the oracle map",
        reads_images=False,
    )
)
register_kind(
    AgentKind(
        "projneuralmap",
        TRANSPORT,
        NUM_ACTIONS,
        _TRANSPORT_STATE,
        env_overrides=(("oracle_map", "none"),),
        description="ProjNeuralMap: NoMap plus a top-down map of projected image features in its carry",
        network="projneural",
        reads_odometry=True,
    )
)
register_kind(
    AgentKind(
        "objectnav",
        OBJECTNAV,
        NUM_NAV_ACTIONS,
        ("target",),
        description="HTP's object-nav policy: RGB-D and a one-hot target, FORWARD/LEFT/RIGHT",
    )
)

for _name, _channels, _omap, _what in (
    ("nomap_multion", 0, "none", "NoMap on m-ON: recurrent PPO on RGB-D and the current target's one-hot"),
    ("oraclemap_occ_multion", 1, "occ", "NoMap on m-ON plus the ground-truth occupancy map"),
    ("oraclemap_occ_obj_multion", 2, "occ_obj", "NoMap on m-ON plus the occupancy and target map"),
):
    register_kind(
        AgentKind(
            _name,
            MULTION,
            NUM_MULTION_ACTIONS,
            ("target",),
            map_channels=_channels,
            env_overrides=(("oracle_map", _omap),),
            description=_what,
        )
    )
register_kind(
    AgentKind(
        "projneuralmap_multion",
        MULTION,
        NUM_MULTION_ACTIONS,
        ("target",),
        env_overrides=(("oracle_map", "none"),),
        description="ProjNeuralMap on m-ON: NoMap on m-ON plus the map of projected image features",
        network="projneural",
        reads_odometry=True,
    )
)

__all__ = [
    "AGENT_KINDS",
    "MULTION",
    "OBJECTNAV",
    "TRANSPORT",
    "WAYPOINTS",
    "AgentKind",
    "Task",
    "agent_kind",
    "register_kind",
]
