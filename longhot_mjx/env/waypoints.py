"""OracleMap-Waypoints' decision environment: one action is a waypoint bin x {Pickup, Drop} (jittable).

`WaypointsEnv` wraps the transport env of one world so that PPO needs no second loop: one env step takes a
*decision* d in 0 .. 2M - 1 (M = `NUM_BINS` = 100 bins, the paper's), plans the way to the bin's point on
the local map and runs up to t_k = ``decision_steps`` transport steps of the follower inside the jitted
step (`env.waypoint_plan`: decoding, planner, follower). The decision ends once the bin's high-level action
(PICKUP or DROP) has been taken on arrival, or after t_k steps whether or not the agent arrived, or when
the episode ends. Its reward is the sum of the transport rewards of the steps it ran (docs/task.md §5: the
OracleMap agents' rewards), and its metrics those of the transport env after its last step (the reward
terms summed over the decision).

Observations: the transport env's (`env.transport`), with ``prev_action`` the previous *decision* (-1 at
the start of an episode). The OracleMap-Waypoints agent reads the oracle map (``oracle_map: occ_obj``),
O_h, O_g and that previous decision. ``info["primitive_steps"]`` counts the transport steps of the decision
(int32), ``info["decision"]`` holds it.

Rendering is not needed by the agent (``render: false`` in its training config): observations are only made
at decisions, and the transport steps in between never render.
"""

from __future__ import annotations

import dataclasses
import importlib.resources
import math
import os
from collections.abc import Iterable
from typing import Any

import jax
import jax.numpy as jnp
from brax.envs.base import State

from longhot_mjx.env.base import CollidesFn, PoolEnv
from longhot_mjx.env.config import CONFIG_FILE, EnvConfig, _check_number
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.env.rules import WorldState
from longhot_mjx.env.transport import RenderFn, TransportEnv
from longhot_mjx.env.waypoint_plan import bins_per_side, make_plan, plan_action
from longhot_mjx.errors import LongHotError

#: M, the waypoint bins of the paper (an n x n grid, n = 10).
NUM_BINS = 100
#: The decision set: M bins x {Pickup, Drop}.
NUM_DECISIONS = 2 * NUM_BINS


@dataclasses.dataclass(frozen=True)
class WaypointsConfig(EnvConfig):
    """The transport task (`EnvConfig`, docs/task.md §3-5) plus OracleMap-Waypoints' decision settings.

    The decision settings are set in the agent's training config (``env_overrides``), the transport ones
    come from ``configs/env/transport.yaml`` as for every transport agent.
    """

    #: t_k: transport steps per decision at most (docs/task.md §7 says why 8).
    decision_steps: int = 8
    #: Side (m) of the square of bins centred on the agent (the paper's 5 m).
    bin_range: float = 5.0
    #: The high-level action is taken within this distance (m) of the subgoal cell's centre.
    arrive_distance: float = 0.4
    #: Side of the local map crop, in cells of the episode's grid (0.1 m: 8 m around the agent).
    field_cells: int = 80
    #: Most relaxation sweeps of the distance field (one sweep lets distances travel one cell).
    field_iterations: int = 160

    def __post_init__(self) -> None:
        super().__post_init__()
        _check_number("decision_steps", self.decision_steps, int, 1, 10_000)
        _check_number("bin_range", self.bin_range, float, 0.0, None, open_low=True)
        _check_number("arrive_distance", self.arrive_distance, float, 0.0, None, open_low=True)
        _check_number("field_cells", self.field_cells, int, 3, 1024)
        _check_number("field_iterations", self.field_iterations, int, 1, 100_000)
        # The paper keeps the prediction range above what t_k steps can traverse, so that a subgoal near
        # the edge of the bins is not reached (and no PICKUP / DROP taken) within one decision.
        if self.decision_steps * self.forward_step >= self.bin_range / 2:
            raise ValueError(
                f"decision_steps x forward_step ({self.decision_steps} x {self.forward_step:g} m) must be "
                f"less than half the bin range ({self.bin_range:g} m / 2): the bins must reach farther than "
                "the agent can walk in one decision"
            )


def load_waypoints_config(
    path: str | os.PathLike | None = None, overrides: Iterable[str] = ()
) -> WaypointsConfig:
    """`WaypointsConfig` from `path` (default: the packaged ``configs/env/transport.yaml``, the decision
    settings at their defaults) and dotted overrides."""
    from longhot_mjx.config import load_config

    if path is not None:
        return load_config(WaypointsConfig, path, overrides)
    res = importlib.resources.files("longhot_mjx.configs").joinpath(CONFIG_FILE)
    with importlib.resources.as_file(res) as p:
        return load_config(WaypointsConfig, p, overrides)


class WaypointsEnv(PoolEnv):
    """OracleMap-Waypoints' decision env on one world (a pytree: the pool is data, see `env.base`)."""

    def __init__(
        self,
        pool: EpisodePool,
        config: WaypointsConfig | None = None,
        renderer: RenderFn | None = None,
        collides: CollidesFn | None = None,
    ):
        if config is None:
            config = WaypointsConfig(num_objects=pool.num_objects, oracle_map="occ_obj", render=False)
        if not isinstance(config, WaypointsConfig):
            raise LongHotError(f"WaypointsEnv needs a WaypointsConfig, got a {type(config).__name__}")
        half = config.field_cells * pool.cell_size / 2
        reach = config.bin_range / math.sqrt(2) + config.arrive_distance
        if half < reach:
            raise LongHotError(
                f"field_cells={config.field_cells} ({2 * half:g} m of {pool.cell_size:g} m cells) does not "
                f"hold the bins of bin_range={config.bin_range:g} m around the agent; use at least "
                f"{math.ceil(2 * reach / pool.cell_size)}"
            )
        inner = TransportEnv(pool, config, renderer, collides)
        self.pool = pool
        self.config = config
        self._renderer = inner._renderer
        self._collides = inner._collides

    @property
    def transport(self) -> TransportEnv:
        """The transport env of the same pool and config (rebuilt from this env's parts; cheap)."""
        return TransportEnv(self.pool, self.config, self._renderer, self._collides)

    @property
    def action_size(self) -> int:
        return NUM_DECISIONS

    def reset(self, rng: jax.Array) -> State:
        """Start an episode drawn uniformly from the pool."""
        ep = jax.random.randint(rng, (), 0, self.pool.size)
        return self.reset_to(ep, rng)

    def reset_to(self, episode: jax.Array | int, rng: jax.Array | None = None) -> State:
        """Start episode number `episode` of the pool (no decision yet)."""
        state = self.transport.reset_to(episode, rng)
        info = dict(state.info, decision=jnp.int32(-1), primitive_steps=jnp.int32(0))
        return state.replace(obs=dict(state.obs, prev_action=jnp.int32(-1)), info=info)

    def transition(
        self, state: State, action: jax.Array
    ) -> tuple[WorldState, jnp.ndarray, dict[str, jnp.ndarray], dict[str, Any]]:
        """One decision: its plan, then up to t_k transport steps (see the module docstring)."""
        decision, valid = self.checked_action(action, "the decision set")
        cfg, pool, transport = self.config, self.pool, self.transport
        plan = make_plan(
            pool,
            state.pipeline_state,
            jnp.maximum(decision, 0),
            NUM_BINS,
            cfg.bin_range,
            cfg.field_cells,
            cfg.field_iterations,
        )
        rewards = [k for k in state.metrics if k.startswith("reward/")]
        zero = jnp.zeros((), jnp.float32)
        metrics0 = dict(state.metrics, **{k: zero for k in rewards})

        def body(carry, _):
            world, info, metrics, total, active, steps = carry
            action, arrived = plan_action(pool, world, plan, cfg, cfg.arrive_distance)
            sub = state.replace(pipeline_state=world, info=info, metrics=metrics)
            new_world, reward, new_metrics, new_info = transport.transition(sub, action)
            take = active & ~world.done
            pick = lambda a, b: jax.tree.map(lambda x, y: jnp.where(take, x, y), a, b)  # noqa: E731
            summed = {k: metrics[k] + jnp.where(take, new_metrics[k], 0.0) for k in rewards}
            metrics = dict(pick(new_metrics, metrics), **summed)
            carry = (
                pick(new_world, world),
                pick(new_info, info),
                metrics,
                total + jnp.where(take, reward, 0.0),
                take & ~arrived & ~new_world.done,
                steps + take.astype(jnp.int32),
            )
            return carry, None

        init = (state.pipeline_state, dict(state.info), metrics0, zero, valid, jnp.zeros((), jnp.int32))
        (world, info, metrics, total, _, steps), _ = jax.lax.scan(body, init, None, cfg.decision_steps)
        info = dict(info)
        info["invalid_action"] = ~valid
        info["episode_done"] = world.done
        info["decision"] = decision
        info["primitive_steps"] = steps
        return world, total.astype(jnp.float32), metrics, info

    def finish(
        self,
        state: State,
        world: WorldState,
        reward: jnp.ndarray,
        metrics: dict[str, jnp.ndarray],
        info: dict[str, Any],
        done: jnp.ndarray | None = None,
    ) -> State:
        """Observe `world` (the previous decision as ``prev_action``) and assemble the next `State`."""
        out = self.transport.finish(state, world, reward, metrics, info, done)
        return out.replace(obs=dict(out.obs, prev_action=info["decision"].astype(jnp.int32)))

    def fresh_episode(self, rng: jax.Array) -> tuple[WorldState, dict[str, jnp.ndarray]]:
        """A new episode drawn from the pool with `rng`, and the info entries that depend on it."""
        world, info = self.transport.fresh_episode(rng)
        return world, dict(info, decision=jnp.int32(-1))


__all__ = [
    "NUM_BINS",
    "NUM_DECISIONS",
    "WaypointsConfig",
    "WaypointsEnv",
    "bins_per_side",
    "load_waypoints_config",
]
