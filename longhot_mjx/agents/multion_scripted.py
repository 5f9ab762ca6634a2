"""A scripted ground-truth agent for m-ON: walks to each target in turn on its field and calls FOUND.

Privileged (it reads the world state and the pool's target fields; docs/task.md §9.5), it exists to show
that the sampled episodes are solvable within the episode length and that the rules work. Navigation is
the transport scripted agent's greedy descent: of the 12 headings reachable by 30-degree turns, the one
whose next FORWARD position is lowest on the current target's field and free of obstacles, turned to the
short way round; where no heading leads lower than the current position (a local minimum of the 0.25 m /
30-degree motion lattice), a random FORWARD or turn. It calls FOUND once the distance the rule measures
(`env.multion.found_distance`) is `FOUND_MARGIN` inside the success distance, so floating-point
differences between its look-up and the environment's cannot turn a find into a false FOUND.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from longhot_mjx.env.collision import analytic_collides
from longhot_mjx.env.config import FORWARD, TURN_LEFT, TURN_RIGHT
from longhot_mjx.env.multion import FOUND, MultiONConfig, MultiONState, found_distance, target_distance
from longhot_mjx.env.multion_pool import MultiONPool

#: How far (m) inside the success distance the agent calls FOUND.
FOUND_MARGIN = 0.05


def multion_scripted_action(
    pool: MultiONPool, s: MultiONState, config: MultiONConfig, key: jax.Array | None = None
) -> jnp.ndarray:
    """int32 (): the scripted agent's next action in `s` (`key` drives the escape from local minima)."""
    w = s.world
    ep, slot = w.episode, s.current
    xy, yaw = w.pose[:2], w.pose[2]

    def value(p: jnp.ndarray) -> jnp.ndarray:
        return target_distance(pool, ep, slot, p)

    here = value(xy)
    near = found_distance(pool, config, ep, slot, xy, here) <= config.success_distance - FOUND_MARGIN

    n = int(round(360.0 / config.turn_degrees))
    turns = jnp.arange(n) - n // 2 + 1  # e.g. -5..6 turn steps
    headings = yaw + turns * jnp.deg2rad(config.turn_degrees)
    nxt = xy[None, :] + config.forward_step * jnp.stack([jnp.cos(headings), jnp.sin(headings)], axis=-1)
    blocked = jax.vmap(
        lambda p: analytic_collides(p, pool.box_min[ep], pool.box_max[ep], pool.box_valid[ep])
    )(nxt)
    values = jnp.where(blocked, jnp.inf, jax.vmap(value)(nxt)) + 1e-3 * jnp.abs(turns)  # small turns on ties
    best = turns[jnp.argmin(values)]
    move = jnp.where(best == 0, FORWARD, jnp.where(best > 0, TURN_LEFT, TURN_RIGHT))
    if key is not None:
        stuck = jnp.min(values) >= here - 1e-3
        move = jnp.where(stuck, jax.random.randint(key, (), FORWARD, TURN_RIGHT + 1), move)
    return jnp.where(near, FOUND, move).astype(jnp.int32)


__all__ = ["FOUND_MARGIN", "multion_scripted_action"]
