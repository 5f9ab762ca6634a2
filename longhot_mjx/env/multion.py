"""MultiON m-ON (3-ON by default) on the procedural apartments, for one world (jittable; docs/task.md §9).

The agent must find m target cylinders in a given order. Motion and collision are the transport rules'
(`rules.step_world`, the same FORWARD / TURN_LEFT / TURN_RIGHT ids), images come from the same ray caster
(only the episode's targets are drawn; found targets stay in the scene), distances from the pool's
target fields. brax `Env` interface; vmap and auto-reset live in `env.wrappers`.

Actions: int32 () in 0..3: FORWARD, TURN_LEFT, TURN_RIGHT, FOUND. A FOUND with the agent within
`success_distance` of the current target (geodesic distance from the target's field by default,
``success_measure: planar`` for the distance of centres) finds it and makes the next one current; a FOUND
anywhere else ends the episode (a failure). The episode also ends when the last target is found (success)
or after `max_steps` steps; after the end the world is frozen.

Observations (a dict):

  rgb          uint8   (R, R, 3)       egocentric colour (if `render`)
  depth        float32 (R, R, 1)       planar depth in metres, clipped to [0, max_depth] (if `render`)
  target       float32 (K_MAX,)        one-hot of the current target's palette colour (zeros once all
                                       are found): MultiON's object goal, in place of O_h and O_g
  odometry     float32 (3,)            x, y, yaw relative to the start pose (HTP's map)
  prev_action  int32   ()              the previous action, -1 at the start
  map          uint8   (S, S, C)       oracle map (OracleMap agents; object classes 1 + palette colour)

Reward (MultiON's): r = 1_success r_success + 1_found r_found + r_distance + 1_false r_false_found
+ r_slack, with r_distance the decrease of the geodesic distance to the current target (measured to the
target that was current before the step, so a find adds no jump) and r_success replacing r_found on the
last find. Metrics, as if the episode ended now: ``success``, ``progress`` (found / m), ``spl`` (success x
G_ref / max(G_ref, G_pl)), ``ppl`` (progress x the reference length to the last target found / max(that,
G_pl when it was found)), ``found``, ``false_found``, ``distance_to_target``, ``g_pl``, ``steps``.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.resources
import os
from collections.abc import Callable, Iterable
from typing import Any, Literal

import jax
import jax.numpy as jnp
from brax.envs.base import State
from flax import struct

from longhot_mjx.config import load_config
from longhot_mjx.env.base import PoolEnv, make_collides
from longhot_mjx.env.config import EnvConfig, _check_number
from longhot_mjx.env.fields import pooled_field_interp
from longhot_mjx.env.multion_pool import MultiONPool
from longhot_mjx.env.observations import odometry, oracle_map
from longhot_mjx.env.rules import HELD, IN_SCENE, WorldState, initial_world, step_world
from longhot_mjx.env.transport import next_state, step_outputs
from longhot_mjx.errors import EpisodeError, LongHotError
from longhot_mjx.render import raycast
from longhot_mjx.scenes import objects
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.scenes.objects import K_MAX

#: The m-ON action set: the motion ids of `env.config`, then FOUND.
FOUND = 3
NUM_MULTION_ACTIONS = 4
MULTION_ACTION_NAMES = ("FORWARD", "TURN_LEFT", "TURN_RIGHT", "FOUND")
REWARD_TERMS = ("success", "found", "distance", "false_found", "slack")
#: The table's metrics (docs/task.md §9.4) and the other per-episode records.
METRIC_NAMES = ("success", "progress", "spl", "ppl")
RECORD_NAMES = (*METRIC_NAMES, "found", "false_found", "distance_to_target", "g_pl", "steps")
CONFIG_FILE = "env/multion.yaml"
#: Where the oracle map's goal is put: MultiON has none, and no map cell lies this far.
_NOWHERE = 1.0e6


@dataclasses.dataclass(frozen=True)
class MultiONRewardConfig:
    """Reward constants (MultiON's defaults: success and each find 3.0, slack -0.01, no false-FOUND cost)."""

    success: float = 3.0
    found: float = 3.0
    #: Paid on the FOUND that ends the episode away from the current target (MultiON: off, or -2.5).
    false_found: float = 0.0
    slack: float = -0.01
    #: Scale of r_distance (1.0 = metres of geodesic decrease).
    distance: float = 1.0

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            _check_number(f"reward.{f.name}", getattr(self, f.name), float)


@dataclasses.dataclass(frozen=True)
class MultiONConfig:
    """The m-ON task; YAML twin ``configs/env/multion.yaml`` (see there for the choices)."""

    num_objects: int = 3
    max_steps: int = 2500
    forward_step: float = 0.25
    turn_degrees: float = 30.0
    success_distance: float = 1.5
    success_measure: Literal["geodesic", "planar"] = "geodesic"
    resolution: int = 64
    max_depth: float = 5.0
    oracle_map: Literal["none", "occ", "occ_obj"] = "none"
    map_size: int = 64
    map_extent: float = 10.0
    collision: Literal["analytic", "mjx"] = "analytic"
    render: bool = True
    reward: MultiONRewardConfig = dataclasses.field(default_factory=MultiONRewardConfig)

    def __post_init__(self) -> None:
        _check_number("num_objects", self.num_objects, int, 1, K_MAX)
        _check_number("success_distance", self.success_distance, float, 0.0, None, open_low=True)
        if self.success_measure not in ("geodesic", "planar"):
            raise ValueError(f"success_measure must be geodesic or planar, got {self.success_measure!r}")
        if not isinstance(self.reward, MultiONRewardConfig):
            raise ValueError(f"reward must be a MultiONRewardConfig, got {type(self.reward).__name__}")
        self.rules_config()  # motion, image and map settings checked as the transport config checks them

    def rules_config(self) -> EnvConfig:
        """The transport `EnvConfig` that drives motion and collision (docs/task.md §3.2)."""
        return EnvConfig(
            num_objects=self.num_objects,
            max_steps=self.max_steps,
            forward_step=self.forward_step,
            turn_degrees=self.turn_degrees,
            resolution=self.resolution,
            max_depth=self.max_depth,
            oracle_map=self.oracle_map,
            map_size=self.map_size,
            map_extent=self.map_extent,
            collision=self.collision,
            render=self.render,
        )


def load_multion_config(
    path: str | os.PathLike | None = None, overrides: Iterable[str] = ()
) -> MultiONConfig:
    """`MultiONConfig` from `path` (default: the packaged ``configs/env/multion.yaml``) and overrides."""
    if path is not None:
        return load_config(MultiONConfig, path, overrides)
    res = importlib.resources.files("longhot_mjx.configs").joinpath(CONFIG_FILE)
    with importlib.resources.as_file(res) as p:
        return load_config(MultiONConfig, p, overrides)


@struct.dataclass
class MultiONState:
    """The state of one m-ON world (brax `State.pipeline_state`).

    Attributes:
      world: the `WorldState` of the motion rules (pose, steps, G_pl, previous action, collision, done);
        its targets stay in the scene.
      current: int32 () index of the target to find next (m once all are found).
      found_path_length: float32 () G_pl when the latest target was found (PPL's path length).
      false_found: bool () the episode ended on a FOUND away from the current target.
    """

    world: WorldState
    current: jnp.ndarray
    found_path_length: jnp.ndarray
    false_found: jnp.ndarray

    @property
    def done(self) -> jnp.ndarray:
        return self.world.done

    @property
    def step(self) -> jnp.ndarray:
        """int32 (): steps taken (0 at the start of an episode)."""
        return self.world.step

    @property
    def episode(self) -> jnp.ndarray:
        return self.world.episode


def target_distance(pool: MultiONPool, ep: jnp.ndarray, slot: jnp.ndarray, xy: jnp.ndarray) -> jnp.ndarray:
    """float32 (): geodesic distance from `xy` (2,) to target `slot` of episode `ep` (bilinear look-up)."""
    d = pooled_field_interp(pool.target_fields, ep, pool.grid_origin[ep], pool.cell_size, xy)
    return d[jnp.clip(slot, 0, pool.num_objects - 1)]


def found_distance(
    pool: MultiONPool,
    config: MultiONConfig,
    ep: jnp.ndarray,
    slot: jnp.ndarray,
    xy: jnp.ndarray,
    geodesic: jnp.ndarray | None = None,
) -> jnp.ndarray:
    """float32 (): the distance that FOUND compares with `success_distance`: geodesic (`geodesic` if
    given, else looked up) or planar, by `config.success_measure`."""
    if config.success_measure == "planar":
        return jnp.linalg.norm(xy - pool.targets[ep, jnp.clip(slot, 0, pool.num_objects - 1)])
    return target_distance(pool, ep, slot, xy) if geodesic is None else geodesic


def colour_slots(pool: MultiONPool, ep: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
    """(positions float32 (K_MAX, 2), present bool (K_MAX,)): the episode's targets by palette colour."""
    colors = pool.target_color[ep]
    pos = jnp.zeros((K_MAX, 2), jnp.float32).at[colors].set(pool.targets[ep])
    return pos, jnp.zeros((K_MAX,), bool).at[colors].set(True)


def multion_render_scene(pool: MultiONPool, world: WorldState) -> raycast.RenderScene:
    """The `RenderScene` of a world: its episode's boxes and its m targets (container and goal absent)."""
    ep = world.episode
    m = pool.num_objects
    box_class = pool.box_class[ep]
    box_rgb = jnp.where(
        (box_class == objects.CLASS_WALL)[:, None],
        jnp.asarray(objects.WALL_RGB, jnp.float32),
        jnp.asarray(objects.FURNITURE_RGB, jnp.float32),
    )
    style_rgb, style_cls = raycast.cylinder_style()
    pad = raycast.NUM_CYLINDERS - m
    return raycast.RenderScene(
        box_min=pool.box_min[ep],
        box_max=pool.box_max[ep],
        box_rgb=box_rgb,
        box_class=box_class,
        box_valid=pool.box_valid[ep],
        cyl_xy=jnp.concatenate([pool.targets[ep], jnp.zeros((pad, 2), jnp.float32)]),
        cyl_rgb=jnp.asarray(style_rgb).at[:m].set(pool.target_rgb[ep]),
        cyl_class=jnp.asarray(style_cls),
        cyl_visible=jnp.arange(raycast.NUM_CYLINDERS) < m,
    )


@functools.lru_cache(maxsize=16)
def make_multion_renderer(
    resolution: int, max_depth: float
) -> Callable[[MultiONPool, WorldState], tuple[jnp.ndarray, jnp.ndarray]]:
    """(pool, world) -> (rgb uint8 (R, R, 3), depth float32 (R, R)); one function per image setting."""
    cam = CameraConfig(height_px=resolution, width_px=resolution, max_depth=max_depth)

    def render(pool: MultiONPool, world: WorldState) -> tuple[jnp.ndarray, jnp.ndarray]:
        rgb, depth, _ = raycast.render(multion_render_scene(pool, world), world.pose, cam)
        return rgb, depth

    return render


def _check_pool(pool: MultiONPool, config: MultiONConfig) -> None:
    if not isinstance(pool, MultiONPool):
        raise LongHotError(f"MultiONEnv needs a MultiONPool, got {type(pool).__name__}")
    if pool.num_objects != config.num_objects:
        raise EpisodeError(
            f"episode pool has m={pool.num_objects} targets but the MultiON config says num_objects="
            f"{config.num_objects}"
        )


class MultiONEnv(PoolEnv):
    """m-ON on one world over a `MultiONPool` (a pytree: the pool is data, see `env.base`)."""

    static_fields = ("config", "_rules", "_renderer", "_collides")

    def __init__(self, pool: MultiONPool, config: MultiONConfig | None = None, renderer: Any = None):
        config = MultiONConfig(num_objects=pool.num_objects) if config is None else config
        _check_pool(pool, config)
        self.pool = pool
        self.config = config
        self._rules = config.rules_config()
        if renderer is None and config.render:
            renderer = make_multion_renderer(config.resolution, config.max_depth)
        self._renderer = renderer
        self._collides = make_collides(config.collision, pool)

    @property
    def action_size(self) -> int:
        return NUM_MULTION_ACTIONS

    def reset(self, rng: jax.Array) -> State:
        """Start an episode drawn uniformly from the pool."""
        return self.reset_to(jax.random.randint(rng, (), 0, self.pool.size), rng)

    def reset_to(self, episode: jax.Array | int, rng: jax.Array | None = None) -> State:
        """Start pool episode `episode`."""
        s = self.initial_state(episode)
        zero = jnp.zeros((), jnp.float32)
        metrics = {f"reward/{k}": zero for k in REWARD_TERMS}
        metrics.update(self.metrics(s))
        info = {
            "rng": rng if rng is not None else jax.random.PRNGKey(0),
            "invalid_action": jnp.zeros((), bool),
            "episode_done": jnp.zeros((), bool),
            "episode_metrics": self.metrics(s),
        }
        return State(
            pipeline_state=s,
            obs=self._observe(s),
            reward=zero,
            done=jnp.zeros((), jnp.float32),
            metrics=metrics,
            info=info,
        )

    def initial_state(self, episode: jax.Array | int) -> MultiONState:
        """The `MultiONState` at the start of pool episode `episode`."""
        p, ep = self.pool, jnp.asarray(episode, jnp.int32)
        world = initial_world(ep, p.start_pose[ep], p.targets[ep], p.start_pose[ep, :2])
        return MultiONState(
            world=world,
            current=jnp.zeros((), jnp.int32),
            found_path_length=jnp.zeros((), jnp.float32),
            false_found=jnp.zeros((), bool),
        )

    def fresh_episode(self, rng: jax.Array) -> tuple[MultiONState, dict[str, jnp.ndarray]]:
        """A new episode drawn with `rng` (auto-reset); no info entry depends on it."""
        return self.initial_state(jax.random.randint(rng, (), 0, self.pool.size)), {}

    def transition(
        self, state: State, action: jax.Array
    ) -> tuple[MultiONState, jnp.ndarray, dict[str, jnp.ndarray], dict[str, Any]]:
        """The rules, rewards and metrics of one step, without the observation (see `finish`)."""
        action, valid = self.checked_action(
            action, f"the m-ON action set ({', '.join(MULTION_ACTION_NAMES)})"
        )
        before: MultiONState = state.pipeline_state
        p, ep, m = self.pool, before.world.episode, self.pool.num_objects
        active = ~before.done
        motion = jnp.where(action == FOUND, -1, action)
        world, _ = step_world(
            before.world, motion, jnp.zeros(2, jnp.float32), lambda xy: self._collides(p, ep, xy), self._rules
        )
        world = world.replace(prev_action=jnp.where(active, action, before.world.prev_action))
        d0 = target_distance(p, ep, before.current, before.world.pose[:2])
        d1 = target_distance(p, ep, before.current, world.pose[:2])
        is_found = active & (action == FOUND)
        near = self.within(ep, before.current, world.pose[:2], d1)
        hit = is_found & near
        wrong = is_found & ~near
        current = before.current + hit.astype(jnp.int32)
        last = hit & (current >= m)
        s = MultiONState(
            world=world.replace(done=world.done | last | wrong),
            current=current,
            found_path_length=jnp.where(hit, world.path_length, before.found_path_length),
            false_found=before.false_found | wrong,
        )
        cfg = self.config.reward
        terms = {
            "success": last * cfg.success,
            "found": (hit & ~last) * cfg.found,
            "distance": (d0 - d1) * cfg.distance,
            "false_found": wrong * cfg.false_found,
            "slack": jnp.asarray(cfg.slack),
        }
        terms = {k: jnp.where(active, v, 0.0).astype(jnp.float32) for k, v in terms.items()}
        reward, metrics, info = step_outputs(terms, self.metrics(s), state.info, valid, s.done)
        return s, reward, metrics, info

    def finish(
        self,
        state: State,
        s: MultiONState,
        reward: jnp.ndarray,
        metrics: dict[str, jnp.ndarray],
        info: dict[str, Any],
        done: jnp.ndarray | None = None,
    ) -> State:
        """Observe `s` and assemble the next `State`."""
        return next_state(state, s, self._observe(s), reward, s.done if done is None else done, metrics, info)

    # -- pieces shared with agents and tests ----------------------------------------------------

    def within(
        self, ep: jnp.ndarray, slot: jnp.ndarray, xy: jnp.ndarray, geodesic: jnp.ndarray
    ) -> jnp.ndarray:
        """bool (): a FOUND at `xy` finds target `slot` (`found_distance` within the success distance)."""
        d = found_distance(self.pool, self.config, ep, slot, xy, geodesic)
        return (d <= self.config.success_distance) & (slot < self.pool.num_objects)

    def metrics(self, s: MultiONState) -> dict[str, jnp.ndarray]:
        """The episode metrics of `s` as if it ended now (float32 scalars keyed by `RECORD_NAMES`)."""
        p, ep, m = self.pool, s.world.episode, self.pool.num_objects
        legs = p.legs[ep]
        found = s.current.astype(jnp.float32)
        ref = jnp.sum(jnp.where(jnp.arange(m) < s.current, legs, 0.0))  # reference to the last target found
        success = (s.current >= m).astype(jnp.float32)
        progress = found / m
        g_ref = jnp.sum(legs)
        distance = jnp.where(s.current < m, target_distance(p, ep, s.current, s.world.pose[:2]), 0.0).astype(
            jnp.float32
        )
        return {
            "success": success,
            "progress": progress,
            "spl": success * g_ref / jnp.maximum(jnp.maximum(g_ref, s.world.path_length), 1e-6),
            "ppl": progress * ref / jnp.maximum(jnp.maximum(ref, s.found_path_length), 1e-6),
            "found": found,
            "false_found": s.false_found.astype(jnp.float32),
            "distance_to_target": distance,
            "g_pl": s.world.path_length,
            "steps": s.world.step.astype(jnp.float32),
        }

    def _observe(self, s: MultiONState) -> dict[str, jnp.ndarray]:
        p, cfg, w = self.pool, self.config, s.world
        ep = w.episode
        colour = p.target_color[ep, jnp.clip(s.current, 0, p.num_objects - 1)]
        obs: dict[str, Any] = {
            "target": jax.nn.one_hot(colour, K_MAX, dtype=jnp.float32) * (s.current < p.num_objects),
            "odometry": odometry(w.pose, p.start_pose[ep]),
            "prev_action": w.prev_action,
        }
        if cfg.render:
            rgb, depth = self._renderer(p, w)
            obs["rgb"] = rgb
            obs["depth"] = depth[..., None]
        if cfg.oracle_map != "none":
            pos, present = colour_slots(p, ep)
            # The targets by colour slot (map class 1 + colour), no container, the goal nowhere.
            view = w.replace(
                target_pos=pos,
                target_status=jnp.where(present, IN_SCENE, HELD),
                container_held=jnp.ones((), bool),
            )
            obs["map"] = oracle_map(
                view,
                p.navigable,
                p.grid_origin[ep],
                p.grid_shape[ep],
                p.cell_size,
                jnp.full((2,), _NOWHERE, jnp.float32),
                cfg.map_size,
                cfg.map_extent,
                with_objects=cfg.oracle_map == "occ_obj",
            )
        return obs


__all__ = [
    "FOUND",
    "METRIC_NAMES",
    "MULTION_ACTION_NAMES",
    "NUM_MULTION_ACTIONS",
    "RECORD_NAMES",
    "REWARD_TERMS",
    "MultiONConfig",
    "MultiONEnv",
    "MultiONRewardConfig",
    "MultiONState",
    "load_multion_config",
    "make_multion_renderer",
    "multion_render_scene",
    "found_distance",
    "target_distance",
]
