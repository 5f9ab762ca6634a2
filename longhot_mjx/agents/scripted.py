"""A scripted ground-truth agent: plans on the geodesic fields and follows G_ref's order (jittable).

It is privileged (reads the world state and the pool's fields) and exists to show that the task is
solvable and the rules work: container first, then the targets in G_ref's order, then the goal.
Navigation is greedy on the geodesic field of the current sub-goal: of the 12 headings reachable by
30-degree turns, it takes the one whose next forward position is lowest on the field and free of
obstacles, turning towards it the short way round, and walks when it faces it. Where no heading leads
lower than where it stands (a local minimum of the 0.25 m / 30-degree motion lattice, e.g. at a doorway
approached at an awkward angle), it takes a random FORWARD/TURN action to get out. It acts (PICKUP / DROP)
once it stands within `ACT_DISTANCE` of the object, close enough that nothing else is nearer.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from longhot_mjx.env.collision import analytic_collides
from longhot_mjx.env.config import DROP, FORWARD, PICKUP, TURN_LEFT, TURN_RIGHT, EnvConfig
from longhot_mjx.env.fields import pooled_field_interp
from longhot_mjx.env.observations import map_points
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.env.rules import HELD, IN_SCENE, WorldState

#: Distance (m) at which the agent picks an object up; the goal is dropped at within `DROP_DISTANCE`.
ACT_DISTANCE = 0.45
DROP_DISTANCE = 1.0


def _subgoal(pool: EpisodePool, world: WorldState):
    """(value, act_here, act): the sub-goal's geodesic field at points (2,) -> (), whether to act where the
    agent stands, and the action to take there (PICKUP, DROP, or FORWARD when at the goal holding
    nothing)."""
    ep = world.episode
    xy = world.pose[:2]
    order = pool.reference_order[ep]
    in_scene = world.target_status[order] == IN_SCENE
    any_left = jnp.any(in_scene)
    next_t = order[jnp.argmax(in_scene)]
    want_container = ~world.container_held
    # Sub-goal: 0 container, 1 next target, 2 goal.
    phase = jnp.where(want_container, 0, jnp.where(any_left, 1, 2))
    o, cs = pool.grid_origin[ep], pool.cell_size

    def value(p: jnp.ndarray) -> jnp.ndarray:
        v = jnp.stack(
            [
                pooled_field_interp(pool.container_field, ep, o, cs, p),
                pooled_field_interp(pool.target_fields, ep, o, cs, p)[next_t],
                pooled_field_interp(pool.goal_field, ep, o, cs, p),
            ]
        )
        return v[phase]

    spot = jnp.stack([world.container_pos, world.target_pos[next_t], pool.goal[ep]])[phase]
    dist = jnp.linalg.norm(spot - xy)
    carrying = jnp.any(world.target_status == HELD)
    act_here = jnp.where(phase == 2, dist <= DROP_DISTANCE, dist <= ACT_DISTANCE)
    act = jnp.where(phase == 2, jnp.where(carrying, DROP, FORWARD), PICKUP)
    return value, act_here, act


def scripted_action(
    pool: EpisodePool, world: WorldState, config: EnvConfig, key: jax.Array | None = None
) -> jnp.ndarray:
    """int32 (): the scripted agent's next action in `world` (`key` drives the escape from local minima)."""
    ep = world.episode
    xy, yaw = world.pose[:2], world.pose[2]
    value, act_here, act = _subgoal(pool, world)

    # Greedy heading on the field among the 12 turn-reachable headings.
    n = int(round(360.0 / config.turn_degrees))
    turns = jnp.arange(n) - n // 2 + 1  # e.g. -5..6 turn steps
    headings = yaw + turns * jnp.deg2rad(config.turn_degrees)
    nxt = xy[None, :] + config.forward_step * jnp.stack([jnp.cos(headings), jnp.sin(headings)], axis=-1)
    blocked = jnp.stack(
        [analytic_collides(p, pool.box_min[ep], pool.box_max[ep], pool.box_valid[ep]) for p in nxt]
    )
    values = jnp.stack([value(p) for p in nxt])
    values = jnp.where(blocked, jnp.inf, values)
    # Prefer small turns on near-ties so the agent does not dither.
    values = values + 1e-3 * jnp.abs(turns)
    best = turns[jnp.argmin(values)]
    move = jnp.where(best == 0, FORWARD, jnp.where(best > 0, TURN_LEFT, TURN_RIGHT))
    stuck = jnp.min(values) >= value(xy) - 1e-3
    if key is not None:
        move = jnp.where(stuck, jax.random.randint(key, (), FORWARD, TURN_RIGHT + 1), move)
    return jnp.where(act_here, act, move).astype(jnp.int32)


def scripted_decision(pool: EpisodePool, world: WorldState, num_bins: int, bin_range: float) -> jnp.ndarray:
    """int32 (): a privileged OracleMap-Waypoints decision (bin x {Pickup, Drop}, `env.waypoint_plan`).

    Where `scripted_action` would act where the agent stands, the bin nearest the agent (within the arrival
    distance of a 0.5 m bin grid, so the action is taken at once) with that action; otherwise the bin lowest
    on the sub-goal's geodesic field, with PICKUP (taken on arrival: it picks the object up where the bin
    lies within reach of it, and costs r_fpd elsewhere; never a DROP away from the goal). It shows what the
    decision interface allows: a policy that only picks bins can transport everything.
    """
    n = math.isqrt(num_bins)
    points = map_points(world.pose, n, bin_range).reshape(num_bins, 2)
    value, act_here, act = _subgoal(pool, world)
    nearest = jnp.argmin(jnp.linalg.norm(points - world.pose[:2], axis=-1))
    lowest = jnp.argmin(jax.vmap(value)(points))
    here = jnp.where(act == DROP, nearest + num_bins, nearest)
    return jnp.where(act_here & (act != FORWARD), here, lowest).astype(jnp.int32)
