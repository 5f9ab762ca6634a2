"""The Long-HOT transport environment for one world (jittable; vmap and auto-reset live in wrappers).

Follows brax's `Env` interface (``reset(rng) -> State``, ``step(state, action) -> State`` with brax's
`State`: ``pipeline_state`` holds the `WorldState`). Observations (a dict):

  rgb          uint8   (R, R, 3)   egocentric colour (if `EnvConfig.render`)
  depth        float32 (R, R, 1)   planar depth in metres, clipped to [0, max_depth] (if `render`)
  odometry     float32 (3,)        x, y, yaw relative to the start pose
  hand         float32 (K + 1,)    O_h: held targets, then the container
  goal_state   float32 (K,)        O_g: delivered targets
  prev_action  int32   ()          the previous action, -1 at the start
  map          int32   (S, S, C)   oracle map (OracleMap agents only; C = 1 for Occ, 2 for Occ+Obj)

Actions: int32 () in 0..4 (FORWARD, TURN_LEFT, TURN_RIGHT, PICKUP, DROP). Reward: float32 (), the sum of
`metrics["reward/<term>"]`. `metrics` also holds the episode metrics of docs/task.md §6
as if the episode ended now
(read them where ``done`` is set).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import State

from longhot_mjx.env.base import CollidesFn, PoolEnv, make_collides
from longhot_mjx.env.config import NUM_ACTIONS, EnvConfig
from longhot_mjx.env.metrics import METRIC_NAMES, episode_metrics, goal_distances
from longhot_mjx.env.observations import odometry, oracle_map
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.env.render import make_pool_renderer
from longhot_mjx.env.rewards import REWARD_TERMS, reward_terms
from longhot_mjx.env.rules import WorldState, initial_world, step_world
from longhot_mjx.errors import LongHotError

#: (pool, world) -> (rgb uint8 (R, R, 3), depth float32 (R, R)).
RenderFn = Callable[[EpisodePool, WorldState], tuple[jnp.ndarray, jnp.ndarray]]


def step_outputs(
    terms: dict[str, jnp.ndarray],
    episode_metrics: dict[str, jnp.ndarray],
    info: dict[str, Any],
    valid: jnp.ndarray,
    done: jnp.ndarray,
) -> tuple[jnp.ndarray, dict[str, jnp.ndarray], dict[str, Any]]:
    """Reward (sum of the terms), metrics (``reward/<term>`` + episode metrics) and info of one step.

    Shared by every environment of the package, so wrappers and trainers read the same keys.
    """
    reward = sum(terms.values()).astype(jnp.float32)
    metrics = {f"reward/{k}": v for k, v in terms.items()}
    metrics.update(episode_metrics)
    info = dict(info)
    info["invalid_action"] = ~valid
    info["episode_done"] = done
    info["episode_metrics"] = episode_metrics
    return reward, metrics, info


def next_state(
    state: State,
    pipeline_state: Any,
    obs: dict[str, jnp.ndarray],
    reward: jnp.ndarray,
    done: jnp.ndarray,
    metrics: dict[str, jnp.ndarray],
    info: dict[str, Any],
) -> State:
    """The brax `State` after a step."""
    return state.replace(
        pipeline_state=pipeline_state,
        obs=obs,
        reward=reward,
        done=done.astype(jnp.float32),
        metrics=metrics,
        info=info,
    )


class TransportEnv(PoolEnv):
    """Long-HOT on one world, over an `EpisodePool` (a pytree: the pool is data, see `env.base`)."""

    def __init__(
        self,
        pool: EpisodePool,
        config: EnvConfig | None = None,
        renderer: RenderFn | None = None,
        collides: CollidesFn | None = None,
    ):
        config = EnvConfig(num_objects=pool.num_objects) if config is None else config
        if pool.num_objects != config.num_objects:
            raise LongHotError(
                f"episode pool has K={pool.num_objects} targets but the env config says num_objects="
                f"{config.num_objects}"
            )
        self.pool = pool
        self.config = config
        if renderer is None and config.render:
            renderer = make_pool_renderer(config)
        self._renderer = renderer
        self._collides = make_collides(config.collision, pool) if collides is None else collides

    @property
    def action_size(self) -> int:
        return NUM_ACTIONS

    def reset(self, rng: jax.Array) -> State:
        """Start an episode drawn uniformly from the pool."""
        ep = jax.random.randint(rng, (), 0, self.pool.size)
        return self.reset_to(ep, rng)

    def reset_to(self, episode: jax.Array | int, rng: jax.Array | None = None) -> State:
        """Start episode number `episode` of the pool."""
        ep = jnp.asarray(episode, jnp.int32)
        world = self._initial_world(ep)
        zero = jnp.zeros((), jnp.float32)
        metrics = {f"reward/{k}": zero for k in REWARD_TERMS}
        metrics.update(self._metrics(world))
        info = {
            "rng": rng if rng is not None else jax.random.PRNGKey(0),
            "initial_goal_distance": self._initial_goal_distance(world),
            "invalid_action": jnp.zeros((), bool),
            "episode_done": jnp.zeros((), bool),
            "episode_metrics": self._metrics(world),
        }
        return State(
            pipeline_state=world,
            obs=self._observe(world),
            reward=zero,
            done=jnp.zeros((), jnp.float32),
            metrics=metrics,
            info=info,
        )

    def transition(
        self, state: State, action: jax.Array
    ) -> tuple[WorldState, jnp.ndarray, dict[str, jnp.ndarray], dict[str, Any]]:
        """The rules, rewards and metrics of one step, without the observation (see `finish`)."""
        action, valid = self.checked_action(action)
        before: WorldState = state.pipeline_state
        ep = before.episode
        pool = self.pool
        world, events = step_world(
            before, action, pool.goal[ep], lambda p: self._collides(pool, ep, p), self.config
        )
        terms = reward_terms(
            before,
            world,
            events,
            pool.goal_field,
            pool.target_fields,
            pool.grid_origin[ep],
            pool.cell_size,
            self.config.reward,
        )
        ep_metrics = self._metrics(world, state.info["initial_goal_distance"])
        reward, metrics, info = step_outputs(terms, ep_metrics, state.info, valid, world.done)
        return world, reward, metrics, info

    def finish(
        self,
        state: State,
        world: WorldState,
        reward: jnp.ndarray,
        metrics: dict[str, jnp.ndarray],
        info: dict[str, Any],
        done: jnp.ndarray | None = None,
    ) -> State:
        """Observe `world` and assemble the next `State`."""
        return next_state(
            state, world, self._observe(world), reward, world.done if done is None else done, metrics, info
        )

    def fresh_episode(self, rng: jax.Array) -> tuple[WorldState, dict[str, jnp.ndarray]]:
        """A new episode drawn from the pool with `rng`, and the info entry that depends on it."""
        fresh = self._initial_world(jax.random.randint(rng, (), 0, self.pool.size))
        return fresh, {"initial_goal_distance": self._initial_goal_distance(fresh)}

    def initial_world(self, episode: jax.Array) -> WorldState:
        """The `WorldState` at the start of pool episode `episode`."""
        return self._initial_world(jnp.asarray(episode, jnp.int32))

    def initial_goal_distance(self, world: WorldState) -> jnp.ndarray:
        """Sum over targets of the geodesic distance to the goal in `world` (the energy's denominator)."""
        return self._initial_goal_distance(world)

    # -- pieces ---------------------------------------------------------------------------------

    def _initial_world(self, ep: jnp.ndarray) -> WorldState:
        p = self.pool
        return initial_world(ep, p.start_pose[ep], p.targets[ep], p.container[ep])

    def _initial_goal_distance(self, world: WorldState) -> jnp.ndarray:
        p, ep = self.pool, world.episode
        return jnp.sum(goal_distances(world, p.goal_field, p.grid_origin[ep], p.cell_size))

    def _metrics(self, world: WorldState, initial: jnp.ndarray | None = None) -> dict[str, jnp.ndarray]:
        p, ep = self.pool, world.episode
        if initial is None:
            initial = self._initial_goal_distance(self._initial_world(ep))
        m = episode_metrics(
            world, p.g_ref[ep], initial, p.goal_field, p.grid_origin[ep], p.cell_size, p.g_ref_r[ep]
        )
        m["g_pl"] = world.path_length
        m["steps"] = world.step.astype(jnp.float32)
        return m

    def _observe(self, world: WorldState) -> dict[str, jnp.ndarray]:
        p, ep, cfg = self.pool, world.episode, self.config
        obs: dict[str, Any] = {
            "odometry": odometry(world.pose, p.start_pose[ep]),
            "hand": world.hand_state,
            "goal_state": world.goal_state,
            "prev_action": world.prev_action,
        }
        if cfg.render:
            rgb, depth = self._renderer(p, world)
            obs["rgb"] = rgb
            obs["depth"] = depth[..., None]
        if cfg.oracle_map != "none":
            obs["map"] = oracle_map(
                world,
                p.navigable,
                p.grid_origin[ep],
                p.grid_shape[ep],
                p.cell_size,
                p.goal[ep],
                cfg.map_size,
                cfg.map_extent,
                with_objects=cfg.oracle_map == "occ_obj",
            )
        return obs


__all__ = ["METRIC_NAMES", "TransportEnv"]
