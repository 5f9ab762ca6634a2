"""A pure-JAX RGB-D and semantic renderer for box-and-cylinder apartments (jittable, vmappable).

The world is axis-aligned boxes (walls and furniture), upright cylinders standing on the floor (targets,
container, goal; radius `OBJECT_RADIUS`, height `OBJECT_HEIGHT`), the floor plane z = 0 and the ceiling
plane z = `CEILING_HEIGHT`. Walls are vertical and the camera looks horizontally, so every image column is
one vertical plane: one planar ray per column is intersected with all box footprints (2D slab test) and
cylinder footprints (2D circle test), giving each object an entry and exit distance along the column.
Rows then only need a vertical test against each object's height range. Two reductions keep the per-pixel
work small:

* boxes spanning floor to ceiling (walls) hide everything behind them, so a column keeps only its nearest
  one (``t_wall``), which together with the floor and ceiling planes is the column's background;
* of the other objects, only the `layers` nearest by entry distance in front of ``t_wall`` are tested per
  row. The result is exact wherever a column meets at most `layers` of them (`column_candidates` counts
  them); with the default 8 it was exact in every one of 15,000 random views of standard apartments with
  ten cylinders each (the most any column met was 6).

Camera model (identical to MuJoCo's camera with ``fovy`` set for the same horizontal field of view): the
camera sits at ``(x, y, camera_height)`` and looks horizontally along ``yaw`` (x forward at yaw 0, y to
the left). Pixel ``(row, col)`` has its centre at normalised image coordinates
``((2 (col + 0.5) / W - 1) tan(hfov / 2), (1 - 2 (row + 0.5) / H) tan(vfov / 2))`` with row 0 at the top,
col 0 at the left and ``tan(vfov / 2) = tan(hfov / 2) H / W``. Depth is planar (distance along the optical
axis, as MuJoCo's depth buffer), clipped to ``max_depth``; a ray that hits nothing gets ``max_depth``,
class `CLASS_NONE` and black. Classes and colours are those of the nearest surface even beyond
``max_depth`` (only depth is clipped). There is no near clip plane (MuJoCo's template clips at 1 cm).

Shading is the headlight model of `longhot_mjx.scenes.camera`: ``rgb * (LIGHT_AMBIENT + LIGHT_DIFFUSE *
max(0, -n . f))`` with ``f`` the camera's forward axis, clipped to [0, 1] and rounded to uint8. Floor,
ceiling and the tops of objects have vertical normals, so they receive the ambient term only.

`scene_from_plan` (building a `RenderScene` from a `FloorPlan`) is host-only; everything else is JAX.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx.errors import LongHotError
from longhot_mjx.scenes import objects
from longhot_mjx.scenes.camera import CEILING_HEIGHT, LIGHT_AMBIENT, LIGHT_DIFFUSE, CameraConfig
from longhot_mjx.scenes.floorplan import FloorPlan

#: Cylinder slots of a scene, in order: the K_MAX targets, then the container, then the goal.
NUM_CYLINDERS = objects.K_MAX + 2
CONTAINER_SLOT = objects.K_MAX
GOAL_SLOT = objects.K_MAX + 1
#: Default and largest number of non-wall objects tested per column.
DEFAULT_LAYERS = 8
MAX_LAYERS = 15

_BACKGROUND = 15  # layer id of the wall / floor / ceiling in a packed word (see `_pack`)
_TINY = 1e-30  # smallest |x| `_safe_inv` divides by (keeps 1/0 finite, so no inf * 0 = NaN)
if len(objects.CLASS_NAMES) > 8:
    raise ImportError("the ray caster packs classes into 3 bits; objects.CLASS_NAMES has more than 8")


class SceneCapacityError(LongHotError):
    """A floor plan has more boxes than the scene's fixed number of box slots."""


@flax.struct.dataclass
class RenderScene:
    """One world's geometry as fixed-shape arrays (a pytree; batch it with a leading axis for vmap).

    Attributes:
      box_min: float32 ``(N, 3)`` lower corners ``(x, y, z)`` of the boxes.
      box_max: float32 ``(N, 3)`` upper corners.
      box_rgb: float32 ``(N, 3)`` colours in [0, 1].
      box_class: int32 ``(N,)`` semantic classes (`objects.CLASS_WALL`, `objects.CLASS_FURNITURE`).
      box_valid: bool ``(N,)``; False marks a padding slot, never rendered.
      cyl_xy: float32 ``(M, 2)`` cylinder axis positions.
      cyl_rgb: float32 ``(M, 3)`` colours.
      cyl_class: int32 ``(M,)`` semantic classes.
      cyl_visible: bool ``(M,)``; False for a cylinder not in the scene (picked, delivered, unused slot).
    """

    box_min: jax.Array
    box_max: jax.Array
    box_rgb: jax.Array
    box_class: jax.Array
    box_valid: jax.Array
    cyl_xy: jax.Array
    cyl_rgb: jax.Array
    cyl_class: jax.Array
    cyl_visible: jax.Array

    def with_cylinders(self, cyl_xy: jax.Array, cyl_visible: jax.Array) -> RenderScene:
        """The scene with cylinders moved, shown or hidden (jittable): ``(M, 2)`` float, ``(M,)`` bool."""
        return self.replace(
            cyl_xy=jnp.asarray(cyl_xy, jnp.float32), cyl_visible=jnp.asarray(cyl_visible, bool)
        )


def cylinder_style() -> tuple[np.ndarray, np.ndarray]:
    """Colours float32 ``(NUM_CYLINDERS, 3)`` and classes int32 ``(NUM_CYLINDERS,)`` of the cylinder slots."""
    rgb = np.concatenate(
        [objects.TARGET_RGB, np.asarray([objects.CONTAINER_RGB, objects.GOAL_RGB], np.float32)], axis=0
    )
    cls = np.asarray(
        [objects.CLASS_TARGET] * objects.K_MAX + [objects.CLASS_CONTAINER, objects.CLASS_GOAL], np.int32
    )
    return rgb.astype(np.float32), cls


def scene_from_plan(
    plan: FloorPlan,
    max_boxes: int,
    cyl_xy: np.ndarray | None = None,
    cyl_visible: np.ndarray | None = None,
) -> RenderScene:
    """Build the `RenderScene` of `plan` with `max_boxes` box slots (host-only).

    Box slots hold ``plan.boxes3d`` (walls, then furniture) followed by padding. Cylinder slots follow
    `cylinder_style` (targets, container, goal); by default all hidden at the origin.

    Args:
      plan: the floor plan.
      max_boxes: number of box slots (>= walls + furniture of the plan).
      cyl_xy: float ``(NUM_CYLINDERS, 2)`` cylinder positions, or None.
      cyl_visible: bool ``(NUM_CYLINDERS,)``, or None (all hidden).
    Raises:
      SceneCapacityError: the plan has more boxes than `max_boxes`.
      ValueError: a cylinder array has the wrong shape.
    """
    boxes = np.asarray(plan.boxes3d, np.float64)
    n_walls, n = len(plan.walls), len(boxes)
    if n > max_boxes:
        raise SceneCapacityError(
            f"scene {plan.scene_id} has {n} boxes ({n_walls} walls + {n - n_walls} furniture) "
            f"but the renderer scene has only max_boxes={max_boxes} slots"
        )
    box_min = np.zeros((max_boxes, 3), np.float32)
    box_max = np.zeros((max_boxes, 3), np.float32)
    box_min[:n] = boxes[:, :3] - boxes[:, 3:]
    box_max[:n] = boxes[:, :3] + boxes[:, 3:]
    box_rgb = np.zeros((max_boxes, 3), np.float32)
    box_rgb[:n_walls] = objects.WALL_RGB
    box_rgb[n_walls:n] = objects.FURNITURE_RGB
    box_class = np.zeros(max_boxes, np.int32)
    box_class[:n_walls] = objects.CLASS_WALL
    box_class[n_walls:n] = objects.CLASS_FURNITURE
    box_valid = np.arange(max_boxes) < n

    rgb, cls = cylinder_style()
    xy = np.zeros((NUM_CYLINDERS, 2), np.float32) if cyl_xy is None else np.asarray(cyl_xy, np.float32)
    vis = np.zeros(NUM_CYLINDERS, bool) if cyl_visible is None else np.asarray(cyl_visible, bool)
    if xy.shape != (NUM_CYLINDERS, 2):
        raise ValueError(f"cyl_xy must have shape ({NUM_CYLINDERS}, 2), got {xy.shape}")
    if vis.shape != (NUM_CYLINDERS,):
        raise ValueError(f"cyl_visible must have shape ({NUM_CYLINDERS},), got {vis.shape}")
    return RenderScene(
        box_min=jnp.asarray(box_min),
        box_max=jnp.asarray(box_max),
        box_rgb=jnp.asarray(box_rgb),
        box_class=jnp.asarray(box_class),
        box_valid=jnp.asarray(box_valid),
        cyl_xy=jnp.asarray(xy),
        cyl_rgb=jnp.asarray(rgb),
        cyl_class=jnp.asarray(cls),
        cyl_visible=jnp.asarray(vis),
    )


def pixel_slopes(config: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """Normalised image coordinates of pixel centres.

    Returns:
      u float32 ``(W,)``: rightward slope of each column (negative on the left);
      v float32 ``(H,)``: upward slope of each row (positive at the top).
    """
    tan_h = math.tan(math.radians(config.hfov_deg) / 2)
    tan_v = tan_h * config.height_px / config.width_px
    u = (2 * (np.arange(config.width_px) + 0.5) / config.width_px - 1) * tan_h
    v = (1 - 2 * (np.arange(config.height_px) + 0.5) / config.height_px) * tan_v
    return u.astype(np.float32), v.astype(np.float32)


def _safe_inv(x: jax.Array) -> jax.Array:
    return 1.0 / jnp.where(jnp.abs(x) < _TINY, jnp.where(x < 0, -_TINY, _TINY), x)


def _pack(rgb: jax.Array, cls: jax.Array | int, layer: jax.Array | int, side: jax.Array | bool) -> jax.Array:
    """The uint32 word of a surface: what a pixel shows and which layer and face it came from.

    Bits 0-23 hold the shaded colour (``r | g << 8 | b << 16``, from float ``(..., 3)`` in [0, 1]), bits
    24-26 the class, bit 27 whether a side face was hit and bits 28-31 the layer (`_BACKGROUND` for the
    wall, floor or ceiling), so the per-pixel selection moves one value instead of six.
    """
    q = jnp.round(jnp.clip(rgb, 0.0, 1.0) * 255.0).astype(jnp.uint32)
    c = jnp.asarray(cls).astype(jnp.uint32) & 7
    tag = (jnp.asarray(side).astype(jnp.uint32) << 27) | (jnp.asarray(layer).astype(jnp.uint32) << 28)
    return q[..., 0] | (q[..., 1] << 8) | (q[..., 2] << 16) | (c << 24) | tag


def _unpack(word: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Inverse of `_pack`: rgb uint8 ``(..., 3)``, class int8, layer int32 and side bool ``(...)``.

    The channels come from one broadcast of `word`, which keeps XLA from re-evaluating `word`'s producer
    once per channel (see `_keep`).
    """
    shifts = jnp.asarray([0, 8, 16], jnp.uint32)
    rgb = ((word[..., None] >> shifts) & 255).astype(jnp.uint8)
    cls = ((word >> 24) & 7).astype(jnp.int8)
    return rgb, cls, (word >> 28).astype(jnp.int32), ((word >> 27) & 1) == 1


def _opaque_one(pose: jax.Array) -> jax.Array:
    """int32 1, computed from `pose` so that the compiler cannot fold it away."""
    return jnp.where(jnp.isnan(pose[0]), 2, 1).astype(jnp.int32)


def _keep(x: jax.Array, one: jax.Array) -> jax.Array:
    """`x` unchanged, as a value the compiler materialises once.

    XLA copies cheap element-wise producers into every consumer, so without this the per-layer pixel
    loop would run once per output channel. A division is "expensive" to XLA's fusion heuristics, which
    then neither duplicate it into several consumers nor into one that reads an element several times (a
    broadcast); dividing by an opaque one keeps the value exact.
    """
    if jnp.issubdtype(x.dtype, jnp.floating):
        return x / one.astype(x.dtype)
    return x // one.astype(x.dtype)


def _column_hits(
    scene: RenderScene, pose: jax.Array, u: jax.Array, cyl_radius: float, cyl_height: float
) -> dict[str, jax.Array]:
    """Entry/exit of every object along every column ray. All outputs ``(W, N + M)`` unless noted."""
    cx, cy, yaw = pose[0], pose[1], pose[2]
    fx, fy = jnp.cos(yaw), jnp.sin(yaw)
    # Column ray direction: forward + u * right (right = (sin, -cos)); its forward component is 1, so the
    # ray parameter t is the planar depth.
    dx = fx + u * fy  # (W,)
    dy = fy - u * fx

    # Boxes: 2D slab test on the footprint.
    inv_dx, inv_dy = _safe_inv(dx)[:, None], _safe_inv(dy)[:, None]
    tx1 = (scene.box_min[None, :, 0] - cx) * inv_dx
    tx2 = (scene.box_max[None, :, 0] - cx) * inv_dx
    ty1 = (scene.box_min[None, :, 1] - cy) * inv_dy
    ty2 = (scene.box_max[None, :, 1] - cy) * inv_dy
    txn, txf = jnp.minimum(tx1, tx2), jnp.maximum(tx1, tx2)
    tyn, tyf = jnp.minimum(ty1, ty2), jnp.maximum(ty1, ty2)
    box_a = jnp.maximum(txn, tyn)
    box_b = jnp.minimum(txf, tyf)
    # Entered through an x face: normal (-sign dx, 0), so -n.f = sign(dx) fx; likewise for y faces.
    box_cos = jnp.where(txn > tyn, jnp.sign(dx)[:, None] * fx, jnp.sign(dy)[:, None] * fy)
    box_hit = (box_a < box_b) & scene.box_valid[None, :]

    # Cylinders: 2D circle test. disc = A r^2 - (m x d)^2 avoids the cancellation of B^2 - A C.
    mx = cx - scene.cyl_xy[None, :, 0]
    my = cy - scene.cyl_xy[None, :, 1]
    a2 = (dx * dx + dy * dy)[:, None]
    half_b = mx * dx[:, None] + my * dy[:, None]
    cross = mx * dy[:, None] - my * dx[:, None]
    disc = a2 * cyl_radius**2 - cross * cross
    root = jnp.sqrt(jnp.maximum(disc, 0.0))
    cyl_a = (-half_b - root) / a2
    cyl_b = (-half_b + root) / a2
    # Outward normal at the entry point, relative to the axis: (m + a d) / r.
    nx = (mx + cyl_a * dx[:, None]) / cyl_radius
    ny = (my + cyl_a * dy[:, None]) / cyl_radius
    cyl_cos = -(nx * fx + ny * fy)
    cyl_hit = (disc > 0) & scene.cyl_visible[None, :]

    n_cyl = scene.cyl_xy.shape[0]
    zmin = jnp.concatenate([scene.box_min[:, 2], jnp.zeros(n_cyl, jnp.float32)])
    zmax = jnp.concatenate([scene.box_max[:, 2], jnp.full(n_cyl, cyl_height, jnp.float32)])
    return {
        "a": jnp.concatenate([box_a, cyl_a], axis=1),
        "b": jnp.concatenate([box_b, cyl_b], axis=1),
        "hit": jnp.concatenate([box_hit, cyl_hit], axis=1),
        "shade": LIGHT_AMBIENT + LIGHT_DIFFUSE * jnp.clip(jnp.concatenate([box_cos, cyl_cos], axis=1), 0, 1),
        "zmin": zmin,  # (N + M,)
        "zmax": zmax,  # (N + M,)
        "rgb": jnp.concatenate([scene.box_rgb, scene.cyl_rgb], axis=0),  # (N + M, 3)
        "cls": jnp.concatenate([scene.box_class, scene.cyl_class]).astype(jnp.int32),  # (N + M,)
    }


def _split_walls(
    col: dict[str, jax.Array], ceiling: float
) -> tuple[jax.Array, jax.Array, jax.Array, jax.Array]:
    """Nearest floor-to-ceiling box per column, and the key ranking the other objects.

    Returns:
      t_wall float32 ``(W,)`` (inf when none), wall index int32 ``(W,)``, candidate mask bool ``(W, N+M)``
      and sort key float32 ``(W, N+M)`` (entry distance, inf for non-candidates).
    """
    occluder = (col["zmin"] <= 0.0) & (col["zmax"] >= ceiling)  # (N + M,)
    wall_key = jnp.where(col["hit"] & occluder[None, :] & (col["a"] > 0), col["a"], jnp.inf)
    wall_idx = jnp.argmin(wall_key, axis=1)
    t_wall = jnp.min(wall_key, axis=1)
    cand = col["hit"] & ~occluder[None, :] & (col["b"] > 0) & (col["a"] < t_wall[:, None])
    key = jnp.where(cand, col["a"], jnp.inf)
    return t_wall, wall_idx, cand, key


def column_candidates(
    scene: RenderScene,
    pose: jax.Array,
    config: CameraConfig,
    *,
    cyl_radius: float = objects.OBJECT_RADIUS,
    cyl_height: float = objects.OBJECT_HEIGHT,
    ceiling_height: float = CEILING_HEIGHT,
) -> jax.Array:
    """int32 ``(W,)``: how many non-wall objects each column ray meets in front of its nearest wall.

    `render` is exact wherever this is <= its `layers` argument.
    """
    u, _ = pixel_slopes(config)
    col = _column_hits(scene, jnp.asarray(pose, jnp.float32), jnp.asarray(u), cyl_radius, cyl_height)
    _, _, cand, _ = _split_walls(col, ceiling_height)
    return jnp.sum(cand, axis=1).astype(jnp.int32)


class _Layers(NamedTuple):
    """Per-column inputs of the pixel stage (k = number of layers)."""

    a: jax.Array  # float32 (k, W) entry distance of each layer's object (inf: no object)
    b: jax.Array  # float32 (k, W) exit distance
    zlo: jax.Array  # float32 (k, W) object bottom relative to the camera
    zhi: jax.Array  # float32 (k, W) object top relative to the camera
    side: jax.Array  # uint32 (k, W) word of the object's side, as seen in this column
    flat: jax.Array  # uint32 (k, W) word of its top / bottom face
    back_t: jax.Array  # float32 (H, W) depth of the background (nearest wall, floor or ceiling)
    back_word: jax.Array  # uint32 (H, W) word of the background
    inv_v: jax.Array  # float32 (H,) 1 / upward slope of each row
    one: jax.Array  # int32 () an opaque 1 (see `_keep`)
    n_up: int  # rows 0 .. n_up - 1 have v >= 0 (1 / v > 0), the others v < 0 (static)


def _prepare(
    scene: RenderScene,
    pose: jax.Array,
    config: CameraConfig,
    layers: int,
    cyl_radius: float,
    cyl_height: float,
    ceiling_height: float,
) -> _Layers:
    """Column stage: object intervals per column, nearest wall, the `layers` nearest other objects."""
    if not 1 <= int(layers) <= MAX_LAYERS:
        raise ValueError(f"layers must be in [1, {MAX_LAYERS}], got {layers}")
    h_cam = float(config.camera_height)
    u_np, v_np = pixel_slopes(config)
    u, v = jnp.asarray(u_np), jnp.asarray(v_np)
    pose = jnp.asarray(pose, jnp.float32)
    one = _opaque_one(pose)

    col = _column_hits(scene, pose, u, cyl_radius, cyl_height)
    t_wall, wall_idx, _, key = _split_walls(col, ceiling_height)
    k = min(int(layers), key.shape[1])
    neg_key, idx = jax.lax.top_k(-key, k)  # (W, k), nearest first
    cand_rgb = col["rgb"][idx]  # (W, k, 3)
    cand_cls = col["cls"][idx]  # (W, k)
    cand_shade = jnp.take_along_axis(col["shade"], idx, axis=1)
    layer = jnp.arange(k, dtype=jnp.int32)[None, :]

    # Background per pixel: nearest of the column's wall, the floor and the ceiling.
    inv_v = _safe_inv(v)  # (H,)
    t_floor = jnp.where(v < 0, -h_cam * inv_v, jnp.inf)
    t_ceil = jnp.where(v > 0, (ceiling_height - h_cam) * inv_v, jnp.inf)
    t_plane = jnp.minimum(t_floor, t_ceil)  # (H,)
    floor_rgb = jnp.asarray(objects.FLOOR_RGB, jnp.float32) * LIGHT_AMBIENT
    ceil_rgb = jnp.asarray(objects.CEILING_RGB, jnp.float32) * LIGHT_AMBIENT
    plane_rgb = jnp.where((v < 0)[:, None], floor_rgb, ceil_rgb)
    plane_cls = jnp.where(v < 0, objects.CLASS_FLOOR, objects.CLASS_CEILING)
    hits_plane = jnp.isfinite(t_plane)
    plane_word = _pack(
        jnp.where(hits_plane[:, None], plane_rgb, 0.0),
        jnp.where(hits_plane, plane_cls, objects.CLASS_NONE),
        _BACKGROUND,
        False,
    )  # (H,)
    wall_shade = jnp.take_along_axis(col["shade"], wall_idx[:, None], axis=1)
    wall_word = _pack(col["rgb"][wall_idx] * wall_shade, col["cls"][wall_idx], _BACKGROUND, True)  # (W,)
    wall_first = t_wall[None, :] < t_plane[:, None]  # (H, W)

    # Layers are laid out (k, W) so the pixel loop reads contiguous rows, and computed once (`_keep`).
    return _Layers(
        a=_keep(-neg_key.T, one),
        b=_keep(jnp.take_along_axis(col["b"], idx, axis=1).T, one),
        zlo=_keep(col["zmin"][idx].T - h_cam, one),
        zhi=_keep(col["zmax"][idx].T - h_cam, one),
        side=_keep(_pack(cand_rgb * cand_shade[..., None], cand_cls, layer, True).T, one),
        flat=_keep(_pack(cand_rgb * LIGHT_AMBIENT, cand_cls, layer, False).T, one),
        back_t=jnp.where(wall_first, t_wall[None, :], t_plane[:, None]),
        back_word=jnp.where(wall_first, wall_word[None, :], plane_word[:, None]),
        inv_v=inv_v,
        one=one,
        n_up=int(np.sum(v_np >= 0)),
    )


def _pixels(lay: _Layers) -> jax.Array:
    """Pixel stage: the word uint32 (H, W) of the nearest surface at every pixel.

    Rows looking up (v >= 0) and down (v < 0) are done apart: the sign of 1/v says which of an object's
    bottom and top bounds the ray's height interval first, which spares a min and a max per test.
    """
    blocks = []
    n_up = lay.n_up
    for rows, up in ((slice(0, n_up), True), (slice(n_up, lay.inv_v.shape[0]), False)):
        iv = lay.inv_v[rows][:, None]
        if iv.shape[0] == 0:
            continue
        best_t, best_word = lay.back_t[rows], lay.back_word[rows]
        for j in range(lay.a.shape[0]):
            # Heights relative to the camera -> ray parameters where the ray crosses them.
            lo = (lay.zlo[j] if up else lay.zhi[j])[None, :] * iv
            hi = (lay.zhi[j] if up else lay.zlo[j])[None, :] * iv
            a = lay.a[j][None, :]
            t_in = jnp.maximum(a, lo)
            better = (t_in <= jnp.minimum(lay.b[j][None, :], hi)) & (t_in > 0) & (t_in < best_t)
            # Entered through the side (lit by the headlight), else through the top or bottom (ambient only).
            word = jnp.where(a >= lo, lay.side[j][None, :], lay.flat[j][None, :])
            best_t = jnp.where(better, t_in, best_t)
            best_word = jnp.where(better, word, best_word)
        blocks.append(best_word)
    # Only the word leaves the loop: depth is recomputed from it (`_depth`), cheaper than a second output,
    # which XLA would compute in a second copy of the loop.
    return _keep(jnp.concatenate(blocks, axis=0), lay.one)


def _depth(lay: _Layers, layer: jax.Array, side: jax.Array) -> jax.Array:
    """Depth float32 (H, W) of the surfaces named by `layer` and `side` (as `_pixels` found them).

    A side hit is at the layer's entry distance, a top or bottom hit where the row's ray crosses that
    face's height: the same float operations as in `_pixels`, so the values are identical.
    """
    a, zlo, zhi = lay.back_t, jnp.zeros_like(lay.back_t), jnp.zeros_like(lay.back_t)
    for j in range(lay.a.shape[0]):
        this = layer == j
        a = jnp.where(this, lay.a[j][None, :], a)
        zlo = jnp.where(this, lay.zlo[j][None, :], zlo)
        zhi = jnp.where(this, lay.zhi[j][None, :], zhi)
    iv = lay.inv_v[:, None]
    return jnp.where((layer == _BACKGROUND) | side, a, jnp.minimum(zlo * iv, zhi * iv))


def render(
    scene: RenderScene,
    pose: jax.Array,
    config: CameraConfig,
    *,
    layers: int = DEFAULT_LAYERS,
    cyl_radius: float = objects.OBJECT_RADIUS,
    cyl_height: float = objects.OBJECT_HEIGHT,
    ceiling_height: float = CEILING_HEIGHT,
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """Render one world from the agent's camera (jittable; vmap over scene and pose for a batch).

    Args:
      scene: the world (`RenderScene`, unbatched).
      pose: float ``(3,)`` agent ``(x, y, yaw)``; the camera is at ``(x, y, config.camera_height)``.
      config: camera resolution and optics (static).
      layers: non-wall objects tested per column, nearest first, 1 to `MAX_LAYERS` (static; see
        `column_candidates`).
      cyl_radius, cyl_height, ceiling_height: scene constants (static).
    Returns:
      rgb uint8 ``(H, W, 3)``, planar depth float32 ``(H, W)`` in ``[0, max_depth]``, classes int8 ``(H, W)``.
    """
    lay = _prepare(scene, pose, config, layers, cyl_radius, cyl_height, ceiling_height)
    rgb, cls, layer, side = _unpack(_pixels(lay))
    depth = jnp.minimum(_depth(lay, layer, side), config.max_depth).astype(jnp.float32)
    return rgb, depth, cls


def batch_renderer(
    config: CameraConfig, *, layers: int = DEFAULT_LAYERS
) -> Callable[[RenderScene, jax.Array], tuple[jax.Array, jax.Array, jax.Array]]:
    """A jitted ``(scenes, poses (B, 3)) -> (rgb (B, H, W, 3), depth (B, H, W), classes (B, H, W))``."""

    def one(scene: RenderScene, pose: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array]:
        return render(scene, pose, config, layers=layers)

    return jax.jit(jax.vmap(one))
