"""Non-visual observations and the OracleMap top-down crops (jittable).

Oracle map (docs/task.md §7): a ``map_extent`` x ``map_extent`` metre crop of the ground truth
around the agent,
rotated so that the agent's heading points to the top of the map (row 0) and its left to column 0, the
agent at the centre. Channel 0 holds occupancy classes, channel 1 (Occ+Obj only) object classes.
"""

from __future__ import annotations

import jax.numpy as jnp

from longhot_mjx.env.fields import cell_of
from longhot_mjx.env.rules import IN_SCENE, WorldState, wrap_angle
from longhot_mjx.scenes.objects import K_MAX, OBJECT_RADIUS

#: Occupancy classes of the oracle map.
MAP_OUTSIDE, MAP_FREE, MAP_OBSTACLE = 0, 1, 2
#: Object classes of the oracle map: 0 none, 1 + k target k, then the container and the goal.
MAP_NO_OBJECT = 0
MAP_CONTAINER = K_MAX + 1
MAP_GOAL = K_MAX + 2
MAP_OBJECT_CLASSES = K_MAX + 3


def odometry(pose: jnp.ndarray, start_pose: jnp.ndarray) -> jnp.ndarray:
    """float32 (3,): x, y (m) and yaw (rad) of `pose` in the frame of the start pose."""
    d = pose[:2] - start_pose[:2]
    c, s = jnp.cos(start_pose[2]), jnp.sin(start_pose[2])
    local = jnp.stack([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    return jnp.concatenate([local, wrap_angle(pose[2] - start_pose[2])[None]]).astype(jnp.float32)


def map_points(pose: jnp.ndarray, size: int, extent: float) -> jnp.ndarray:
    """float32 (size, size, 2) world positions of the oracle map's cell centres."""
    cs = extent / size
    idx = jnp.arange(size, dtype=jnp.float32)
    fwd = (size / 2 - idx - 0.5) * cs  # by row: top of the map is ahead
    left = (size / 2 - idx - 0.5) * cs  # by column: column 0 is on the left
    c, s = jnp.cos(pose[2]), jnp.sin(pose[2])
    f = fwd[:, None]
    lft = left[None, :]
    x = pose[0] + f * c - lft * s
    y = pose[1] + f * s + lft * c
    return jnp.stack([x, y], axis=-1)


def oracle_map(
    world: WorldState,
    navigable: jnp.ndarray,
    origin: jnp.ndarray,
    grid_shape: jnp.ndarray,
    cell_size: float,
    goal: jnp.ndarray,
    size: int,
    extent: float,
    with_objects: bool,
) -> jnp.ndarray:
    """uint8 (size, size, 1 or 2) agent-centred map: occupancy classes (+ object classes).

    uint8 keeps a PPO rollout's maps at a quarter of int32's size (K_MAX + 3 classes fit easily).

    `navigable` is the pool's (P, H, W) array (indexed by the world's episode), `grid_shape` int (2,) the
    (rows, columns) of the episode's own grid: cells beyond it (the pool's padding, or beyond the pool's
    grids) are outside, so the map does not depend on which other episodes share the pool.
    """
    pts = map_points(world.pose, size, extent)
    h, w = navigable.shape[-2:]
    raw = jnp.floor((pts - origin) / cell_size)
    inside = (
        (raw[..., 0] >= 0)
        & (raw[..., 0] < grid_shape[1])
        & (raw[..., 1] >= 0)
        & (raw[..., 1] < grid_shape[0])
    )
    c = cell_of(pts, origin, cell_size, (h, w))
    free = navigable[world.episode, c[..., 0], c[..., 1]]
    occ = jnp.where(inside, jnp.where(free, MAP_FREE, MAP_OBSTACLE), MAP_OUTSIDE).astype(jnp.uint8)
    if not with_objects:
        return occ[..., None]
    k = world.target_pos.shape[0]
    centres = jnp.concatenate([world.target_pos, world.container_pos[None], goal[None]], axis=0)
    present = jnp.concatenate(
        [world.target_status == IN_SCENE, ~world.container_held[None], jnp.ones((1,), bool)]
    )
    labels = jnp.concatenate([1 + jnp.arange(k), jnp.array([MAP_CONTAINER, MAP_GOAL])]).astype(jnp.uint8)
    # A cell shows an object when its centre lies within the object's radius (at least half a map cell).
    radius = jnp.maximum(OBJECT_RADIUS, 0.5 * extent / size * jnp.sqrt(2.0))
    d = jnp.linalg.norm(pts[:, :, None, :] - centres[None, None], axis=-1)  # (S, S, K + 2)
    hit = present[None, None] & (d <= radius)
    # Nearest present object wins; the goal is last so targets on top of it stay visible.
    d = jnp.where(hit, d, jnp.inf)
    nearest = jnp.argmin(d, axis=-1)
    obj = jnp.where(jnp.any(hit, axis=-1), labels[nearest], jnp.uint8(MAP_NO_OBJECT))
    return jnp.stack([occ, obj], axis=-1)
