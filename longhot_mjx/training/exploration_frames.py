"""Labelled frames for HTP's exploration-score predictor F_E, CNN variant (paper §3.2), made inside `jit`.

Frames: drawn as F_O's (`training.closeness_frames.sample_pose` and `frame_at`: an episode of the pool,
each target and the container hidden with probability `hide_prob` as if picked or delivered, a pose on the
navigable grid - near an object with probability `near_fraction`, else uniform - rendered by the in-jit ray
caster the policies see).

Frontiers of a frame (`view_frontiers`): the paper computes the labels on frontiers "available within a
range of angles" of the current view, which it does not define further; here they are the frontiers of the
frame's own explored area, so that a label depends on the frame alone. The frame's explored area is the
floor seen between the rays: each image column is a planar ray (walls and furniture are vertical boxes,
objects upright cylinders), free out to its nearest obstacle (a pixel whose hit point lies 0.1-2.2 m above
the floor and nearer than the depth clip, as the explored map of `agents.htp.mapping` reads depth), or out
to the clip when it shows none. That area borders unknown space, so a column's far end is a *frontier
point*, where

* the column shows no obstacle (the space beyond the clip is unknown);
* a neighbouring column's obstacle lies more than `occlusion_jump` nearer (an occlusion edge: the space
  behind the nearer obstacle is unknown, next to this column's ray);
* it is the first or last column (the field of view's edge; the space beside it is unknown).

A frontier point at an obstacle is placed `clearance` in front of it along the ray; a point off the
scene's navigable grid (where no agent can stand) is no frontier.

Labels (`exploration_targets`): in each angle range the frontier point farthest from the agent
(Euclidean) is *the farthest frontier*; its label is ``max(max_o (d_ao - d_fo) / label_scale, 0)`` over the
objects o in the scene (the targets not hidden, the container if not hidden, the goal), d the geodesic
distances of the pool's fields (bilinear, as the rewards read them); a range without a frontier point
scores 0. All functions here are jittable.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct

from longhot_mjx.agents.htp.exploration import NUM_RANGES, ExplorationConfig
from longhot_mjx.env.objectnav import object_distances
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.render import raycast
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.training.closeness_frames import SamplingConfig, frame_at, is_navigable, sample_pose

#: Heights (m) above the floor of a pixel's hit point that make it an obstacle (the explored map's).
OBSTACLE_HEIGHTS = (0.1, 2.2)


@struct.dataclass
class ExplorationBatch:
    """B labelled frames (leading axis B; the 3 ranges ordered right, middle, left).

    Attributes:
      rgb: uint8 (B, R, R, 3). depth: float32 (B, R, R, 1) planar depth (m), clipped to max_depth.
      labels: float32 (B, 3) exploration labels.
      has_frontier: bool (B, 3) the range shows a frontier point.
      frontier: float32 (B, 3, 2) the farthest frontier point of each range (world frame; the agent's
        position where there is none).
      gain: float32 (B, 3) max_o (d_ao - d_fo) in metres at that point (0 where there is none).
      pose: float32 (B, 3) agent x, y, yaw. episode: int32 (B,) pool index.
    """

    rgb: jax.Array
    depth: jax.Array
    labels: jax.Array
    has_frontier: jax.Array
    frontier: jax.Array
    gain: jax.Array
    pose: jax.Array
    episode: jax.Array


def view_frontiers(
    depth: jax.Array, camera: CameraConfig, config: ExplorationConfig
) -> tuple[jax.Array, jax.Array]:
    """The frontier points of one frame (see the module docstring; jittable).

    Args:
      depth: float32 (H, W) planar depth (m). camera: the frame's camera (static).
    Returns:
      t: float32 (W,) planar forward distance (m) of each column's frontier point.
      frontier: bool (W,) the column's far end is a frontier point.
    """
    u, v = (jnp.asarray(a) for a in raycast.pixel_slopes(camera))
    lo, hi = OBSTACLE_HEIGHTS
    height = camera.camera_height + depth * v[:, None]
    clip = camera.max_depth - 1e-3
    obstacle = (depth < clip) & (height >= lo) & (height <= hi)
    near = jnp.min(jnp.where(obstacle, depth, camera.max_depth), axis=0)  # (W,)
    open_ = ~jnp.any(obstacle, axis=0)
    pad = jnp.full((1,), -jnp.inf)
    left, right = jnp.concatenate([pad, near[:-1]]), jnp.concatenate([near[1:], pad])
    occluded = near - jnp.maximum(jnp.minimum(left, right), 0.0) > config.occlusion_jump
    w = depth.shape[1]
    edge = (jnp.arange(w) == 0) | (jnp.arange(w) == w - 1)
    # The clearance is along the ray; the ray's planar forward distance shrinks by its cosine.
    back = config.clearance / jnp.sqrt(1.0 + u * u)
    t = jnp.where(open_, camera.max_depth, near - back)
    frontier = (open_ | occluded | edge) & (t > 0)
    return t.astype(jnp.float32), frontier


def range_index(camera: CameraConfig, config: ExplorationConfig) -> jax.Array:
    """int32 (W,): the range (0 right, 1 middle, 2 left; -1 outside them) of each image column's ray."""
    u = jnp.asarray(raycast.pixel_slopes(camera)[0])
    bearing = -jnp.degrees(jnp.arctan(u))  # counter-clockwise from the heading; u > 0 is rightward
    edges = jnp.asarray(config.range_edges_deg, jnp.float32)
    idx = jnp.searchsorted(edges, bearing, side="right") - 1
    inside = (bearing >= edges[0]) & (bearing <= edges[-1])
    return jnp.where(inside, jnp.clip(idx, 0, NUM_RANGES - 1), -1).astype(jnp.int32)


def exploration_targets(
    pool: EpisodePool,
    ep: jax.Array,
    pose: jax.Array,
    present: jax.Array,
    depth: jax.Array,
    camera: CameraConfig,
    config: ExplorationConfig,
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """(labels (3,), has_frontier (3,), frontier points (3, 2), gain (3,)) of one frame (jittable).

    Args:
      pool, ep: the frame's episode. pose: float32 (3,) the camera's x, y, yaw.
      present: bool (K + 2,) the targets, container and goal in the scene.
      depth: float32 (H, W) the frame's planar depth.
    """
    t, frontier = view_frontiers(depth, camera, config)
    u = jnp.asarray(raycast.pixel_slopes(camera)[0])
    fx, fy = jnp.cos(pose[2]), jnp.sin(pose[2])
    # The renderer's column ray: forward + u * right, right = (sin, -cos).
    points = pose[:2] + t[:, None] * jnp.stack([fx + u * fy, fy - u * fx], axis=-1)  # (W, 2)
    candidate = frontier & is_navigable(pool, ep, points)
    reach = t * jnp.sqrt(1.0 + u * u)  # Euclidean distance from the agent
    rng = range_index(camera, config)
    in_range = rng[None, :] == jnp.arange(NUM_RANGES)[:, None]  # (3, W)
    score = jnp.where(candidate[None, :] & in_range, reach[None, :], -jnp.inf)
    col = jnp.argmax(score, axis=-1)  # (3,)
    has = jnp.isfinite(jnp.max(score, axis=-1))
    chosen = jnp.where(has[:, None], points[col], pose[None, :2])
    d_a = object_distances(pool, ep, pose[:2])  # (K + 2,)
    d_f = jax.vmap(lambda p: object_distances(pool, ep, p))(chosen)  # (3, K + 2)
    gain = jnp.max(jnp.where(present[None, :], d_a[None, :] - d_f, -jnp.inf), axis=-1)
    gain = jnp.where(has, gain, 0.0)
    labels = jnp.where(has, jnp.maximum(gain, 0.0) / config.label_scale, 0.0)
    return labels.astype(jnp.float32), has, chosen.astype(jnp.float32), gain.astype(jnp.float32)


def exploration_frame_at(
    pool: EpisodePool,
    ep: jax.Array,
    pose: jax.Array,
    hidden: jax.Array,
    camera: CameraConfig,
    config: ExplorationConfig,
    layers: int = raycast.DEFAULT_LAYERS,
) -> ExplorationBatch:
    """One labelled frame (fields without the batch axis) of episode `ep` seen from `pose` (jittable).

    `hidden` bool (K + 1,): targets, then the container, that are out of the scene. The goal is always in.
    """
    frame = frame_at(pool, ep, pose, hidden, camera, SamplingConfig(), layers=layers)
    present = jnp.concatenate([~hidden, jnp.ones((1,), bool)])
    labels, has, point, gain = exploration_targets(
        pool, frame.episode, frame.pose, present, frame.depth[..., 0], camera, config
    )
    return ExplorationBatch(
        rgb=frame.rgb,
        depth=frame.depth,
        labels=labels,
        has_frontier=has,
        frontier=point,
        gain=gain,
        pose=frame.pose,
        episode=frame.episode,
    )


def sample_exploration_frames(
    pool: EpisodePool,
    key: jax.Array,
    batch_size: int,
    camera: CameraConfig,
    sampling: SamplingConfig,
    nav_box: jax.Array,
    config: ExplorationConfig,
    layers: int = raycast.DEFAULT_LAYERS,
) -> ExplorationBatch:
    """`batch_size` random labelled frames of `pool` (jittable; same key, same batch).

    `nav_box` is `closeness_frames.navigable_boxes(pool)` (computed once on the host).
    """
    k = pool.num_objects

    def one(key: jax.Array) -> ExplorationBatch:
        k_ep, k_hide, k_pose = jax.random.split(key, 3)
        ep = jax.random.randint(k_ep, (), 0, pool.size)
        hidden = jax.random.uniform(k_hide, (k + 1,)) < sampling.hide_prob
        present = jnp.concatenate([~hidden, jnp.ones((1,), bool)])
        pose = sample_pose(pool, ep, present, k_pose, sampling, nav_box)
        return exploration_frame_at(pool, ep, pose, hidden, camera, config, layers)

    return jax.vmap(one)(jax.random.split(key, batch_size))


def max_reach(camera: CameraConfig) -> float:
    """Metres from the agent to the farthest possible frontier point (the clip along an edge ray)."""
    return camera.max_depth * math.hypot(1.0, math.tan(math.radians(camera.hfov_deg) / 2))


__all__ = [
    "OBSTACLE_HEIGHTS",
    "ExplorationBatch",
    "exploration_frame_at",
    "exploration_targets",
    "max_reach",
    "range_index",
    "sample_exploration_frames",
    "view_frontiers",
]
