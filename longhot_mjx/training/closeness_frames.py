"""Labelled frames for HTP's object-closeness predictor F_O (paper §3.1.2), made inside `jit`.

Frames (jittable, `sample_frames`): each frame draws an episode of an `EpisodePool`, hides each target and
the container with probability `hide_prob` (as if picked or delivered: not rendered, label 0), and an
agent pose. With probability `near_fraction` the pose is near an object still in the scene (planar offset
uniform in [near_min, near_max] m, yaw facing the object within +-`yaw_jitter_deg`), else uniform over the
episode's navigable cells with a uniform yaw; candidate positions off the navigable grid are redrawn
(`tries` per frame, falling back to a uniform pose, then to the episode's start). The frame is rendered by
the environment's in-jit ray caster (`env.render.render_scene` + `render.raycast.render`), so F_O
sees exactly what the policies see.

Labels (`closeness_label`): ``max(1 - d / 5, 0)`` for an object in the scene that the frame shows, 0 for
every other output. Choices left open by the paper ("d is the true distance to the object"):

* d is the **planar Euclidean** distance from the agent to the object's centre (``distance: euclidean``,
  default), the measure of the pickup rule (docs/task.md §4), so F_O^th = 0.7 <=> d <= 1.5 m = R means "within
  pickup range" exactly. A geodesic d (``distance: geodesic``, from the pool's distance fields) differs
  only where the straight line is blocked by something lower than the camera (furniture), a difference the
  image barely shows and the pickup rule ignores.
* "Invisible" means not shown: an object is *seen* when at least `min_visible_pixels` pixels of the frame
  show its surface within `max_depth` (the renderer's class image names targets, container and goal; a
  target pixel is assigned to the target whose cylinder contains the pixel's back-projected hit point).
  Out of view, occluded by walls or furniture, or beyond 5 m all give 0 (docs/task.md §7's "found").

Used by `training.supervised` (training and evaluation frames), `training.autoencoder` (F_A's frames and
their target-pixel masks) and `evaluation.htp_step` (the oracle closeness, `frame_at`). All functions here
are jittable.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Literal

import jax
import jax.numpy as jnp
from flax import struct

from longhot_mjx.agents.htp.closeness import NUM_OUTPUTS, closeness_label
from longhot_mjx.env.objectnav import object_distances, object_positions, object_slots
from longhot_mjx.env.pool import FAR, EpisodePool
from longhot_mjx.env.render import render_scene
from longhot_mjx.env.rules import DELIVERED, IN_SCENE, initial_world, wrap_angle
from longhot_mjx.errors import EpisodeError
from longhot_mjx.render import raycast
from longhot_mjx.scenes import objects
from longhot_mjx.scenes.camera import CameraConfig

#: Slack (m) beyond the cylinder radius within which a target pixel's hit point is assigned to a target.
HIT_TOLERANCE = 0.05
_HIT_RADIUS2 = (objects.OBJECT_RADIUS + HIT_TOLERANCE) ** 2


@dataclasses.dataclass(frozen=True)
class SamplingConfig:
    """How training and evaluation frames are drawn (see the module docstring)."""

    #: Share of frames posed near an object (the rest uniform over navigable cells).
    near_fraction: float = 0.6
    near_min: float = 0.25
    near_max: float = 5.0
    #: Yaw of a near frame: facing the object, plus a uniform offset within +- this (the FOV is 90 deg).
    yaw_jitter_deg: float = 60.0
    #: Probability that each target, and the container, is out of the scene (picked or delivered).
    hide_prob: float = 0.2
    #: Pixels of an object that make it "seen".
    min_visible_pixels: int = 1
    distance: Literal["euclidean", "geodesic"] = "euclidean"
    #: Candidate positions per frame before falling back.
    tries: int = 16

    def __post_init__(self) -> None:
        if not 0 <= self.near_fraction <= 1 or not 0 <= self.hide_prob <= 1:
            raise ValueError("near_fraction and hide_prob must be in [0, 1]")
        if not 0 <= self.near_min < self.near_max:
            raise ValueError(f"need 0 <= near_min < near_max, got {self.near_min}, {self.near_max}")
        if self.yaw_jitter_deg < 0 or self.min_visible_pixels < 1 or self.tries < 1:
            raise ValueError("yaw_jitter_deg must be >= 0, min_visible_pixels and tries >= 1")
        if self.distance not in ("euclidean", "geodesic"):
            raise ValueError(f"distance must be euclidean or geodesic, got {self.distance!r}")


@struct.dataclass
class ClosenessBatch:
    """B labelled frames (leading axis B; the 10 outputs ordered as `closeness.OUTPUT_NAMES`).

    Attributes:
      rgb: uint8 (B, R, R, 3). depth: float32 (B, R, R, 1) planar depth (m), clipped to max_depth.
      classes: int8 (B, R, R) the renderer's class image (`objects.CLASS_*`: target, container, goal pixels,
        ...), e.g. the target-pixel mask of the auto-encoder's weighted loss.
      labels: float32 (B, 10) closeness labels.
      distance: float32 (B, 10) the distance the label uses (m); `FAR` for objects not in the scene.
      seen: bool (B, 10) the object is in the scene and shown by the frame.
      present: bool (B, 10) the object is in the scene (in the episode, not hidden).
      pose: float32 (B, 3) agent x, y, yaw. episode: int32 (B,) pool index.
    """

    rgb: jax.Array
    depth: jax.Array
    classes: jax.Array
    labels: jax.Array
    distance: jax.Array
    seen: jax.Array
    present: jax.Array
    pose: jax.Array
    episode: jax.Array


def navigable_boxes(pool: EpisodePool) -> jax.Array:
    """int32 (P, 4): each episode's navigable cells lie in rows lo_y..hi_y and columns lo_x..hi_x.

    Returned as (lo_x, lo_y, hi_x, hi_y); uniform candidates are drawn inside it, not over the padded grid.
    """
    nav = jnp.asarray(pool.navigable)
    if not bool(jnp.all(jnp.any(nav, axis=(1, 2)))):
        raise EpisodeError("an episode of the pool has no navigable cell")

    def span(any_: jax.Array) -> tuple[jax.Array, jax.Array]:
        n = any_.shape[-1]
        return jnp.argmax(any_, axis=-1), n - 1 - jnp.argmax(any_[..., ::-1], axis=-1)

    x0, x1 = span(jnp.any(nav, axis=1))
    y0, y1 = span(jnp.any(nav, axis=2))
    return jnp.stack([x0, y0, x1, y1], axis=-1).astype(jnp.int32)


def is_navigable(pool: EpisodePool, ep: jax.Array, xy: jax.Array) -> jax.Array:
    """bool (...): the cell under each point (..., 2) is on episode `ep`'s grid and navigable."""
    h, w = pool.navigable.shape[-2:]
    ij = jnp.floor((xy - pool.grid_origin[ep]) / pool.cell_size).astype(jnp.int32)
    inside = (ij[..., 0] >= 0) & (ij[..., 0] < w) & (ij[..., 1] >= 0) & (ij[..., 1] < h)
    ix, iy = jnp.clip(ij[..., 0], 0, w - 1), jnp.clip(ij[..., 1], 0, h - 1)
    return inside & pool.navigable[ep, iy, ix]


def _first_valid(points: jax.Array, ok: jax.Array) -> tuple[jax.Array, jax.Array]:
    """The first point (2,) of points (T, 2) with ok (T,) set, and whether there was one."""
    i = jnp.argmax(ok)
    return points[i], ok[i]


def sample_pose(
    pool: EpisodePool,
    ep: jax.Array,
    present: jax.Array,
    key: jax.Array,
    sampling: SamplingConfig,
    nav_box: jax.Array,
) -> jax.Array:
    """float32 (3,) a pose on episode `ep`'s navigable grid (see the module docstring; jittable).

    `present` bool (K + 2,) marks the objects (targets, container, goal) a near pose may be drawn around;
    `nav_box` is `navigable_boxes(pool)`.
    """
    k_u, k_uj, k_obj, k_r, k_a, k_yaw, k_mode, k_uyaw = jax.random.split(key, 8)
    t = sampling.tries
    lo, hi = nav_box[ep, :2], nav_box[ep, 2:]
    cells = jax.random.randint(k_u, (t, 2), lo, hi + 1)
    uni = pool.grid_origin[ep] + (cells + jax.random.uniform(k_uj, (t, 2))) * pool.cell_size
    uni_xy, uni_ok = _first_valid(uni, is_navigable(pool, ep, uni))
    uni_xy = jnp.where(uni_ok, uni_xy, pool.start_pose[ep, :2])

    obj_xy = object_positions(pool, ep)
    target = obj_xy[jax.random.categorical(k_obj, jnp.where(present, 0.0, -jnp.inf))]
    r = jax.random.uniform(k_r, (t,), minval=sampling.near_min, maxval=sampling.near_max)
    a = jax.random.uniform(k_a, (t,), minval=-jnp.pi, maxval=jnp.pi)
    near = target + r[:, None] * jnp.stack([jnp.cos(a), jnp.sin(a)], axis=-1)
    near_xy, near_ok = _first_valid(near, is_navigable(pool, ep, near))

    use_near = near_ok & (jax.random.uniform(k_mode) < sampling.near_fraction)
    jitter = math.radians(sampling.yaw_jitter_deg)
    bearing = jnp.arctan2(target[1] - near_xy[1], target[0] - near_xy[0])
    near_yaw = bearing + jax.random.uniform(k_yaw, minval=-jitter, maxval=jitter)
    uni_yaw = jax.random.uniform(k_uyaw, minval=-jnp.pi, maxval=jnp.pi)
    xy = jnp.where(use_near, near_xy, uni_xy)
    yaw = wrap_angle(jnp.where(use_near, near_yaw, uni_yaw))
    return jnp.concatenate([xy, yaw[None]]).astype(jnp.float32)


def seen_pixels(
    cls: jax.Array,
    depth: jax.Array,
    pose: jax.Array,
    target_xy: jax.Array,
    target_present: jax.Array,
    camera: CameraConfig,
) -> jax.Array:
    """int32 (K + 2,): pixels of a frame showing each target, the container and the goal (jittable).

    Args:
      cls: int (R, R) the renderer's class image. depth: float32 (R, R) planar depth (m).
      pose: float32 (3,) the camera's x, y, yaw. target_xy: float32 (K, 2); target_present: bool (K,).
      camera: the frame's camera (static).
    Only pixels nearer than ``camera.max_depth`` count. A target pixel goes to the present target whose
    cylinder (radius + `HIT_TOLERANCE`) holds the pixel's hit point, back-projected from its depth.
    """
    u = jnp.asarray(raycast.pixel_slopes(camera)[0])  # (W,)
    fx, fy = jnp.cos(pose[2]), jnp.sin(pose[2])
    # The renderer's column ray: forward + u * right, right = (sin, -cos); depth is its parameter.
    px = pose[0] + depth * (fx + u * fy)[None, :]
    py = pose[1] + depth * (fy - u * fx)[None, :]
    near = depth < camera.max_depth
    d2 = (px[..., None] - target_xy[:, 0]) ** 2 + (py[..., None] - target_xy[:, 1]) ** 2  # (H, W, K)
    d2 = jnp.where(target_present, d2, jnp.inf)
    owner = jnp.argmin(d2, axis=-1)
    on_target = (cls == objects.CLASS_TARGET) & near & (jnp.min(d2, axis=-1) <= _HIT_RADIUS2)
    k = target_xy.shape[0]
    per_target = jnp.sum(jax.nn.one_hot(owner, k, dtype=jnp.int32) * on_target[..., None], axis=(0, 1))
    container = jnp.sum((cls == objects.CLASS_CONTAINER) & near)
    goal = jnp.sum((cls == objects.CLASS_GOAL) & near)
    return jnp.concatenate([per_target, container[None], goal[None]]).astype(jnp.int32)


def frame_at(
    pool: EpisodePool,
    ep: jax.Array,
    pose: jax.Array,
    hidden: jax.Array,
    camera: CameraConfig,
    sampling: SamplingConfig = SamplingConfig(),
    label_range: float = 5.0,
    layers: int = raycast.DEFAULT_LAYERS,
) -> ClosenessBatch:
    """One labelled frame (fields without the batch axis) of episode `ep` seen from `pose` (jittable).

    `hidden` bool (K + 1,): targets, then the container, that are out of the scene. The goal is always in.
    """
    k = pool.num_objects
    if jnp.shape(hidden) != (k + 1,):
        raise ValueError(f"hidden must have shape ({k + 1},) (targets, container), got {jnp.shape(hidden)}")
    ep = jnp.asarray(ep, jnp.int32)
    pose = jnp.asarray(pose, jnp.float32)
    world = initial_world(ep, pose, pool.targets[ep], pool.container[ep])
    world = world.replace(
        target_status=jnp.where(hidden[:k], DELIVERED, IN_SCENE).astype(jnp.int32),
        container_held=hidden[k],
    )
    rgb, depth, cls = raycast.render(render_scene(pool, world), world.pose, camera, layers=layers)
    present = jnp.concatenate([~hidden, jnp.ones((1,), bool)])  # (K + 2,)
    pixels = seen_pixels(cls, depth, world.pose, pool.targets[ep], present[:k], camera)
    seen = present & (pixels >= sampling.min_visible_pixels)
    if sampling.distance == "geodesic":
        dist = object_distances(pool, ep, world.pose[:2])
    else:
        dist = jnp.linalg.norm(object_positions(pool, ep) - world.pose[:2], axis=-1)
    labels = closeness_label(dist, seen, label_range)
    slots = object_slots(pool, ep)
    return ClosenessBatch(
        rgb=rgb,
        depth=depth[..., None],
        classes=cls.astype(jnp.int8),
        labels=jnp.zeros(NUM_OUTPUTS, jnp.float32).at[slots].set(labels),
        distance=jnp.full(NUM_OUTPUTS, FAR, jnp.float32).at[slots].set(jnp.where(present, dist, FAR)),
        seen=jnp.zeros(NUM_OUTPUTS, bool).at[slots].set(seen),
        present=jnp.zeros(NUM_OUTPUTS, bool).at[slots].set(present),
        pose=world.pose,
        episode=ep,
    )


def sample_frames(
    pool: EpisodePool,
    key: jax.Array,
    batch_size: int,
    camera: CameraConfig,
    sampling: SamplingConfig,
    nav_box: jax.Array,
    label_range: float = 5.0,
    layers: int = raycast.DEFAULT_LAYERS,
) -> ClosenessBatch:
    """`batch_size` random labelled frames of `pool` (jittable; same key, same batch).

    `nav_box` is `navigable_boxes(pool)` (computed once on the host).
    """
    k = pool.num_objects

    def one(key: jax.Array) -> ClosenessBatch:
        k_ep, k_hide, k_pose = jax.random.split(key, 3)
        ep = jax.random.randint(k_ep, (), 0, pool.size)
        hidden = jax.random.uniform(k_hide, (k + 1,)) < sampling.hide_prob
        present = jnp.concatenate([~hidden, jnp.ones((1,), bool)])
        pose = sample_pose(pool, ep, present, k_pose, sampling, nav_box)
        return frame_at(pool, ep, pose, hidden, camera, sampling, label_range, layers)

    return jax.vmap(one)(jax.random.split(key, batch_size))
