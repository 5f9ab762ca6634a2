"""Object navigation, the task of HTP's object-nav policy (paper §3.1.4), on the transport machinery.

One world, jittable, brax `Env` interface (vmap and auto-reset: `longhot_mjx.env.wrappers`). An episode is a
pool episode plus one *target object* among its K + 2 objects (object index ``0..K-1`` its targets, ``K``
the container, ``K + 1`` the goal). The agent starts at the episode's start pose; every object stands in
its initial place and is rendered there. Motion and collision are `rules.step_world`'s (the same action
ids), RGB-D comes from `env.render`, geodesic distances from the pool's fields.

Observations (a dict):

  rgb          uint8   (R, R, 3)       egocentric colour (if `ObjectNavConfig.render`)
  depth        float32 (R, R, 1)       planar depth in metres, clipped to [0, max_depth] (if `render`)
  target       float32 (K_MAX + 2,)    one-hot of the target: a target by its palette colour index
                                       (`objects.TARGET_NAMES`), then the container (K_MAX), the goal
                                       (K_MAX + 1)
  prev_action  int32   ()              the previous action, -1 at the start

Actions: int32 () in 0..2 (FORWARD, TURN_LEFT, TURN_RIGHT); anything else is an error at the boundary
(inside `jit` it is a flagged no-op, ``info["invalid_action"]``). Reward (paper's r^n):

  r = 1[reached] r_obj + r_slack + r_d2o + r_collision,

r_d2o the decrease of the geodesic distance to the target (bilinear look-up in its distance field), each
term under ``metrics["reward/<term>"]``. *Reached* means within d_th = `success_distance` of the target's
centre, by planar distance of centres (default; like the pickup rule) or by geodesic distance; the episode
ends on success or after `max_steps`. Metrics: ``success``, ``spl`` (success x d0 / max(path length, d0),
d0 the geodesic start distance), ``distance_to_target`` (geodesic, m), ``path_length`` (m), ``steps``.

Target draw: uniform over the episode's K + 2 objects, leaving out any already within d_th at the start
(all of them eligible again if that would leave none).
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import os
from collections.abc import Callable, Iterable
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import State
from flax import struct

from longhot_mjx.config import load_config
from longhot_mjx.env.base import PoolEnv, make_collides
from longhot_mjx.env.config import EnvConfig, _check_number
from longhot_mjx.env.fields import pooled_field_interp
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.env.render import make_pool_renderer
from longhot_mjx.env.rules import WorldState, initial_world, step_world
from longhot_mjx.env.transport import next_state, step_outputs
from longhot_mjx.errors import EpisodeError, LongHotError
from longhot_mjx.scenes.objects import K_MAX

#: The object-nav action set: FORWARD, TURN_LEFT, TURN_RIGHT (ids as in `env.config`).
NUM_NAV_ACTIONS = 3
NAV_ACTION_NAMES = ("FORWARD", "TURN_LEFT", "TURN_RIGHT")
#: Length of the target one-hot: K_MAX colour slots, the container, the goal.
NUM_TARGET_SLOTS = K_MAX + 2
CONTAINER_SLOT = K_MAX
GOAL_SLOT = K_MAX + 1
REWARD_TERMS = ("obj", "slack", "d2o", "collision")
METRIC_NAMES = ("success", "spl", "distance_to_target", "path_length", "steps")
#: The packaged YAML twin of `ObjectNavConfig`.
CONFIG_FILE = "env/objectnav.yaml"


@dataclasses.dataclass(frozen=True)
class NavRewardConfig:
    """Reward constants of r^n (MultiON's values for success and slack)."""

    obj: float = 3.0
    slack: float = -0.01
    collision: float = -0.01
    #: Scale of r_d2o (1.0 = metres of geodesic decrease).
    d2o: float = 1.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check_number(f"reward.{f.name}", getattr(self, f.name), float)


@dataclasses.dataclass(frozen=True)
class ObjectNavConfig:
    """The object-nav task; YAML twin ``configs/env/objectnav.yaml`` (see there for the choices)."""

    #: d_th (m, docs/task.md §7 default).
    success_distance: float = 1.0
    #: "planar" distance of centres (as the pickup rule) or "geodesic" (the target's distance field).
    success_measure: Literal["planar", "geodesic"] = "planar"
    #: Start-object geodesics of the default level stay under ~30 m (~120 FORWARD steps plus turns).
    max_steps: int = 500
    resolution: int = 64
    max_depth: float = 5.0
    #: Render RGB-D inside the step (off for fast rule tests).
    render: bool = True
    collision: Literal["analytic", "mjx"] = "analytic"
    reward: NavRewardConfig = dataclasses.field(default_factory=NavRewardConfig)

    def __post_init__(self) -> None:
        # The transport config's ranges (an int32 step counter, image sizes) and finite positive lengths.
        _check_number("success_distance", self.success_distance, float, 0.0, None, open_low=True)
        _check_number("max_depth", self.max_depth, float, 0.0, None, open_low=True)
        _check_number("max_steps", self.max_steps, int, 1, 10_000_000)
        _check_number("resolution", self.resolution, int, 1, 1024)
        if self.success_measure not in ("planar", "geodesic"):
            raise ValueError(f"success_measure must be planar or geodesic, got {self.success_measure!r}")
        if self.collision not in ("analytic", "mjx"):
            raise ValueError(f"collision must be analytic or mjx, got {self.collision!r}")
        if not isinstance(self.render, bool):
            raise ValueError(f"render must be true or false, got {self.render!r}")
        if not isinstance(self.reward, NavRewardConfig):
            raise ValueError(f"reward must be a NavRewardConfig, got {type(self.reward).__name__}")

    def rules_config(self, num_objects: int) -> EnvConfig:
        """The transport `EnvConfig` that drives motion, collision and rendering (docs/task.md §3 motion)."""
        return EnvConfig(
            num_objects=num_objects,
            max_steps=self.max_steps,
            resolution=self.resolution,
            max_depth=self.max_depth,
            collision=self.collision,
            render=self.render,
        )


def load_objectnav_config(
    path: str | os.PathLike | None = None, overrides: Iterable[str] = ()
) -> ObjectNavConfig:
    """`ObjectNavConfig` from `path` (default: the packaged ``configs/env/objectnav.yaml``) and overrides."""
    if path is not None:
        return load_config(ObjectNavConfig, path, overrides)
    res = importlib.resources.files("longhot_mjx.configs").joinpath(CONFIG_FILE)
    with importlib.resources.as_file(res) as p:
        return load_config(ObjectNavConfig, p, overrides)


@struct.dataclass
class NavState:
    """The state of one object-nav world (brax `State.pipeline_state`).

    Attributes:
      world: the `WorldState` (pose, steps, path length, collision flag, done; objects stay in place).
      target: int32 () object index: 0..K-1 a target, K the container, K + 1 the goal.
      target_xy: float32 (2,) the target object's position.
      start_distance: float32 () geodesic distance from the start pose to the target (SPL's reference).
      reached: bool () the agent came within d_th of the target.
    """

    world: WorldState
    target: jnp.ndarray
    target_xy: jnp.ndarray
    start_distance: jnp.ndarray
    reached: jnp.ndarray

    @property
    def done(self) -> jnp.ndarray:
        """bool (): the episode has ended."""
        return self.world.done


def object_positions(pool: EpisodePool, ep: jnp.ndarray) -> jnp.ndarray:
    """float32 (K + 2, 2): the episode's targets, container and goal."""
    return jnp.concatenate([pool.targets[ep], pool.container[ep][None], pool.goal[ep][None]])


def near_start(pool: EpisodePool, ep: jnp.ndarray, success_distance: float) -> jnp.ndarray:
    """bool (K + 2,): the episode's objects already within `success_distance` (planar) of its start."""
    start = pool.start_pose[ep, :2]
    return jnp.linalg.norm(object_positions(pool, ep) - start, axis=-1) <= success_distance


def object_slots(pool: EpisodePool, ep: jnp.ndarray) -> jnp.ndarray:
    """int32 (K + 2,): each object's one-hot slot (targets by colour index, then container and goal)."""
    return jnp.concatenate([pool.target_color[ep], jnp.array([CONTAINER_SLOT, GOAL_SLOT], jnp.int32)])


def object_distances(pool: EpisodePool, ep: jnp.ndarray, xy: jnp.ndarray) -> jnp.ndarray:
    """float32 (K + 2,): geodesic distance from point xy (2,) to each object (bilinear field look-up)."""
    o, c = pool.grid_origin[ep], pool.cell_size
    return jnp.concatenate(
        [
            pooled_field_interp(pool.target_fields, ep, o, c, xy),
            pooled_field_interp(pool.container_field, ep, o, c, xy)[None],
            pooled_field_interp(pool.goal_field, ep, o, c, xy)[None],
        ]
    )


def _check_pool(pool: EpisodePool) -> None:
    """Host-side checks that the one-hot is well defined for every episode of `pool`."""
    if not 1 <= pool.num_objects <= K_MAX:
        raise EpisodeError(f"episode pool has K={pool.num_objects} targets; object-nav needs 1..{K_MAX}")
    colors = np.asarray(pool.target_color)
    if colors.min() < 0 or colors.max() >= K_MAX:
        raise EpisodeError(f"episode pool has target colours outside the palette 0..{K_MAX - 1}")
    for i, row in enumerate(colors):
        if len(set(row.tolist())) != len(row):
            eid = pool.episode_ids[i] if i < len(pool.episode_ids) else str(i)
            raise EpisodeError(
                f"episode {eid}: target colours {row.tolist()} repeat, so a one-hot is ambiguous"
            )


class ObjectNavEnv(PoolEnv):
    """Navigate to one object of a pool episode, named by a one-hot (one world; see the module doc)."""

    static_fields = ("config", "_rules", "_renderer", "_collides")

    def __init__(
        self,
        pool: EpisodePool,
        config: ObjectNavConfig | None = None,
        renderer: Callable[[EpisodePool, WorldState], tuple[jnp.ndarray, jnp.ndarray]] | None = None,
    ):
        config = ObjectNavConfig() if config is None else config
        _check_pool(pool)
        self.pool = pool
        self.config = config
        self._rules = config.rules_config(pool.num_objects)
        if renderer is None and config.render:
            renderer = make_pool_renderer(self._rules)
        self._renderer = renderer
        self._collides = make_collides(config.collision, pool)

    @property
    def action_size(self) -> int:
        return NUM_NAV_ACTIONS

    @property
    def num_choices(self) -> int:
        """Objects per episode that can be the target: K + 2."""
        return self.pool.num_objects + 2

    def reset(self, rng: jax.Array) -> State:
        """Start a pool episode and a target object, both drawn with `rng`."""
        k_ep, k_rest = jax.random.split(rng)
        ep = jax.random.randint(k_ep, (), 0, self.pool.size)
        return self.reset_to(ep, k_rest)

    def reset_to(
        self, episode: jax.Array | int, rng: jax.Array | None = None, target: jax.Array | int | None = None
    ) -> State:
        """Start pool episode `episode` with object index `target` (0..K+1), or one drawn with `rng`."""
        rng = jax.random.PRNGKey(0) if rng is None else rng
        k_obj, k_next = jax.random.split(rng)
        ep = jnp.asarray(episode, jnp.int32)
        if target is None:
            obj = self.draw_target(ep, k_obj)
        else:
            obj = jnp.asarray(target, jnp.int32)
            if not isinstance(obj, jax.core.Tracer) and not 0 <= int(obj) < self.num_choices:
                raise LongHotError(f"target object {int(obj)} is outside 0..{self.num_choices - 1} (K + 2)")
        nav = self.initial_state(ep, obj)
        zero = jnp.zeros((), jnp.float32)
        metrics = {f"reward/{k}": zero for k in REWARD_TERMS}
        metrics.update(self._metrics(nav))
        info = {
            "rng": k_next,
            "invalid_action": jnp.zeros((), bool),
            "episode_done": jnp.zeros((), bool),
            "episode_metrics": self._metrics(nav),
        }
        return State(
            pipeline_state=nav,
            obs=self._observe(nav),
            reward=zero,
            done=jnp.zeros((), jnp.float32),
            metrics=metrics,
            info=info,
        )

    # -- pieces shared with the auto-reset wrapper ----------------------------------------------

    def draw_target(self, episode: jnp.ndarray, rng: jax.Array) -> jnp.ndarray:
        """int32 (): a uniform object index among those farther than d_th from the start (see module doc)."""
        near = near_start(self.pool, episode, self.config.success_distance)
        eligible = jnp.where(jnp.all(near), jnp.ones_like(near), ~near)
        logits = jnp.where(eligible, 0.0, -jnp.inf)
        return jax.random.categorical(rng, logits).astype(jnp.int32)

    def initial_state(self, episode: jnp.ndarray, target: jnp.ndarray) -> NavState:
        """The `NavState` at the start of pool episode `episode` with object index `target`."""
        p, ep = self.pool, jnp.asarray(episode, jnp.int32)
        world = initial_world(ep, p.start_pose[ep], p.targets[ep], p.container[ep])
        obj = jnp.asarray(target, jnp.int32)
        return NavState(
            world=world,
            target=obj,
            target_xy=object_positions(p, ep)[obj],
            start_distance=object_distances(p, ep, world.pose[:2])[obj],
            reached=jnp.zeros((), bool),
        )

    def fresh_episode(self, rng: jax.Array) -> tuple[NavState, dict[str, jnp.ndarray]]:
        """A new episode and target drawn with `rng` (for auto-reset); no info entry depends on it."""
        k_ep, k_obj = jax.random.split(rng)
        ep = jax.random.randint(k_ep, (), 0, self.pool.size)
        return self.initial_state(ep, self.draw_target(ep, k_obj)), {}

    def transition(
        self, state: State, action: jax.Array
    ) -> tuple[NavState, jnp.ndarray, dict[str, jnp.ndarray], dict[str, Any]]:
        """Motion, reward terms and metrics of one step, without the observation (see `finish`)."""
        action, valid = self.checked_action(
            action, f"the object-nav action set ({', '.join(NAV_ACTION_NAMES)})"
        )
        before: NavState = state.pipeline_state
        p, ep = self.pool, before.world.episode
        world, events = step_world(
            before.world, action, p.goal[ep], lambda xy: self._collides(p, ep, xy), self._rules
        )
        d0 = object_distances(p, ep, before.world.pose[:2])[before.target]
        d1 = object_distances(p, ep, world.pose[:2])[before.target]
        active = ~before.done
        reached_now = active & self._within(world.pose[:2], before.target_xy, d1)
        nav = before.replace(
            world=world.replace(done=world.done | reached_now), reached=before.reached | reached_now
        )
        cfg = self.config.reward
        terms = {
            "obj": reached_now * cfg.obj,
            "slack": jnp.asarray(cfg.slack),
            "d2o": (d0 - d1) * cfg.d2o,
            "collision": events.collided * cfg.collision,
        }
        terms = {k: jnp.where(active, v, 0.0).astype(jnp.float32) for k, v in terms.items()}
        reward, metrics, info = step_outputs(terms, self._metrics(nav, d1), state.info, valid, nav.done)
        return nav, reward, metrics, info

    def finish(
        self,
        state: State,
        nav: NavState,
        reward: jnp.ndarray,
        metrics: dict[str, jnp.ndarray],
        info: dict[str, Any],
        done: jnp.ndarray | None = None,
    ) -> State:
        """Observe `nav` and assemble the next `State`."""
        return next_state(
            state, nav, self._observe(nav), reward, nav.done if done is None else done, metrics, info
        )

    # -- internals ------------------------------------------------------------------------------

    def _within(self, xy: jnp.ndarray, target_xy: jnp.ndarray, geodesic: jnp.ndarray) -> jnp.ndarray:
        d = geodesic if self.config.success_measure == "geodesic" else jnp.linalg.norm(xy - target_xy)
        return d <= self.config.success_distance

    def _metrics(self, nav: NavState, distance: jnp.ndarray | None = None) -> dict[str, jnp.ndarray]:
        w = nav.world
        if distance is None:
            distance = object_distances(self.pool, w.episode, w.pose[:2])[nav.target]
        success = nav.reached.astype(jnp.float32)
        ref = nav.start_distance
        spl = success * ref / jnp.maximum(jnp.maximum(w.path_length, ref), 1e-6)
        return {
            "success": success,
            "spl": spl.astype(jnp.float32),
            "distance_to_target": jnp.asarray(distance, jnp.float32),
            "path_length": w.path_length,
            "steps": w.step.astype(jnp.float32),
        }

    def _observe(self, nav: NavState) -> dict[str, jnp.ndarray]:
        w = nav.world
        slot = object_slots(self.pool, w.episode)[nav.target]
        obs: dict[str, Any] = {
            "target": jax.nn.one_hot(slot, NUM_TARGET_SLOTS, dtype=jnp.float32),
            "prev_action": w.prev_action,
        }
        if self.config.render:
            rgb, depth = self._renderer(self.pool, w)
            obs["rgb"] = rgb
            obs["depth"] = depth[..., None]
        return obs


__all__ = [
    "CONTAINER_SLOT",
    "GOAL_SLOT",
    "METRIC_NAMES",
    "NAV_ACTION_NAMES",
    "NUM_NAV_ACTIONS",
    "NUM_TARGET_SLOTS",
    "REWARD_TERMS",
    "NavRewardConfig",
    "NavState",
    "ObjectNavConfig",
    "ObjectNavEnv",
    "load_objectnav_config",
    "object_distances",
    "object_positions",
    "object_slots",
]
