"""Rewards of the flat PPO agents (docs/task.md §5), each term reported on its own (jittable).

r = 1_success r_success + 1_pick r_pick + r_d2o + r_d2g + sum_o 1_goal^o r_goal + r_collision + r_fpd
    + r_slack.

r_fpd is paid for a PICKUP or DROP that changes nothing (`StepEvents.futile_pick_drop`).

Shaping approximation (allowed by docs/task.md §5, shaping only):
the distance to a target still in the scene is
the exact geodesic field of its *initial* position; a target dropped elsewhere (away from the goal) uses
the straight-line distance from then on. Metrics never use this approximation.
"""

from __future__ import annotations

import jax.numpy as jnp

from longhot_mjx.env.config import RewardConfig
from longhot_mjx.env.fields import pooled_field_interp
from longhot_mjx.env.rules import DELIVERED, HELD, IN_SCENE, StepEvents, WorldState

REWARD_TERMS = ("success", "pick", "d2o", "d2g", "goal", "collision", "fpd", "slack")


def target_distances(
    xy: jnp.ndarray,
    world: WorldState,
    target_fields: jnp.ndarray,
    origin: jnp.ndarray,
    cell_size: float,
) -> jnp.ndarray:
    """float32 (K,) shaping distance from point xy to each target (see the module note).

    `target_fields` is the pool's (P, K, H, W) array; the world's episode selects its fields.
    """
    geo = pooled_field_interp(target_fields, world.episode, origin, cell_size, xy)  # (K,)
    euclid = jnp.linalg.norm(world.target_pos - xy, axis=-1)
    return jnp.where(world.target_moved, euclid, geo)


def reward_terms(
    before: WorldState,
    after: WorldState,
    events: StepEvents,
    goal_field: jnp.ndarray,
    target_fields: jnp.ndarray,
    origin: jnp.ndarray,
    cell_size: float,
    config: RewardConfig,
) -> dict[str, jnp.ndarray]:
    """Each reward term of one step, float32 scalars keyed by `REWARD_TERMS`.

    `goal_field` (P, H, W) and `target_fields` (P, K, H, W) are the pool's arrays (indexed by episode).
    """
    p0, p1 = before.pose[:2], after.pose[:2]
    # r_d2o: decrease of the distance to the closest target still to be picked (the set after the step).
    remaining = after.target_status == IN_SCENE
    d0 = jnp.where(remaining, target_distances(p0, after, target_fields, origin, cell_size), jnp.inf)
    d1 = jnp.where(remaining, target_distances(p1, after, target_fields, origin, cell_size), jnp.inf)
    d2o = jnp.where(jnp.any(remaining), jnp.min(d0) - jnp.min(d1), 0.0)
    # r_d2g: held targets travel with the agent, so their largest decrease is the agent's own decrease.
    carried = jnp.any((before.target_status == HELD) & (after.target_status != IN_SCENE))
    g0 = pooled_field_interp(goal_field, before.episode, origin, cell_size, p0)
    g1 = pooled_field_interp(goal_field, before.episode, origin, cell_size, p1)
    d2g = jnp.where(carried, g0 - g1, 0.0)
    success = jnp.all(after.target_status == DELIVERED) & ~jnp.all(before.target_status == DELIVERED)
    active = ~before.done
    terms = {
        "success": success * config.success,
        "pick": jnp.any(events.first_pick) * config.pick,
        "d2o": d2o * config.d2o,
        "d2g": d2g * config.d2g,
        "goal": jnp.sum(events.delivered) * config.goal,
        "collision": events.collided * config.collision,
        "fpd": events.futile_pick_drop * config.fpd,
        "slack": jnp.asarray(config.slack),
    }
    return {k: jnp.where(active, v, 0.0).astype(jnp.float32) for k, v in terms.items()}
