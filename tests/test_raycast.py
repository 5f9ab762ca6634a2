"""The in-jit ray caster against analytic answers and a per-pixel NumPy reference."""

from __future__ import annotations

import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from longhot_mjx.render import raycast
from longhot_mjx.scenes import objects
from longhot_mjx.scenes.apartments import TinyGenerator
from longhot_mjx.scenes.camera import (
    CAMERA_HEIGHT,
    CEILING_HEIGHT,
    LIGHT_AMBIENT,
    LIGHT_DIFFUSE,
    CameraConfig,
)
from longhot_mjx.scenes.splits import load_grid, load_plan

H = CAMERA_HEIGHT
N_BOX = 8
CFG = CameraConfig(64, 64)


def make_scene(boxes=(), cylinders=()) -> raycast.RenderScene:
    """`boxes`: (min3, max3, class); `cylinders`: (slot, (x, y)). N_BOX box slots, all cylinder slots."""
    box_min = np.zeros((N_BOX, 3), np.float32)
    box_max = np.zeros((N_BOX, 3), np.float32)
    box_rgb = np.zeros((N_BOX, 3), np.float32)
    box_class = np.zeros(N_BOX, np.int32)
    valid = np.zeros(N_BOX, bool)
    for i, (lo, hi, cls) in enumerate(boxes):
        box_min[i], box_max[i], box_class[i], valid[i] = lo, hi, cls, True
        box_rgb[i] = objects.WALL_RGB if cls == objects.CLASS_WALL else objects.FURNITURE_RGB
    xy = np.zeros((raycast.NUM_CYLINDERS, 2), np.float32)
    vis = np.zeros(raycast.NUM_CYLINDERS, bool)
    for slot, p in cylinders:
        xy[slot], vis[slot] = p, True
    rgb, cls = raycast.cylinder_style()
    return raycast.RenderScene(
        box_min=jnp.asarray(box_min),
        box_max=jnp.asarray(box_max),
        box_rgb=jnp.asarray(box_rgb),
        box_class=jnp.asarray(box_class),
        box_valid=jnp.asarray(valid),
        cyl_xy=jnp.asarray(xy),
        cyl_rgb=jnp.asarray(rgb),
        cyl_class=jnp.asarray(cls),
        cyl_visible=jnp.asarray(vis),
    )


def wall_x(x0: float) -> tuple:
    """A full-height wall 0.1 m thick facing -x at x = x0, 40 m long."""
    return ((x0, -20.0, 0.0), (x0 + 0.1, 20.0, CEILING_HEIGHT), objects.CLASS_WALL)


_render = jax.jit(raycast.render, static_argnames=("config", "layers"))


def run(scene, pose, config=CFG, **kw):
    rgb, depth, cls = _render(scene, jnp.asarray(pose, jnp.float32), config=config, **kw)
    return np.asarray(rgb), np.asarray(depth), np.asarray(cls)


def slopes(config):
    u, v = raycast.pixel_slopes(config)
    return u.astype(np.float64), v.astype(np.float64)


def colour(rgb, shade) -> np.ndarray:
    return np.round(np.clip(np.asarray(rgb, np.float64) * shade, 0, 1) * 255).astype(np.uint8)


# -- analytic cases ---------------------------------------------------------------------------------


def test_pixel_slopes_are_pixel_centres():
    u, v = slopes(CameraConfig(4, 4))
    np.testing.assert_allclose(u, [-0.75, -0.25, 0.25, 0.75], atol=1e-7)  # tan(45°) = 1
    np.testing.assert_allclose(v, [0.75, 0.25, -0.25, -0.75], atol=1e-7)  # row 0 is the top
    u, v = slopes(CameraConfig(height_px=2, width_px=4))  # vfov follows from the aspect ratio
    np.testing.assert_allclose(v, [0.25, -0.25], atol=1e-7)


@pytest.mark.parametrize("yaw", [0.0, math.pi / 6, -0.5])
def test_wall_planar_depth_exact(yaw):
    rgb, depth, cls = run(make_scene([wall_x(3.0)]), (0.0, 0.0, yaw), CameraConfig(64, 64, max_depth=10.0))
    u, v = slopes(CFG)
    # Column ray forward + u * right hits x = 3 at planar depth 3 / (cos yaw + u sin yaw).
    t_wall = 3.0 / (math.cos(yaw) + u * math.sin(yaw))  # (W,)
    z = H + v[:, None] * t_wall[None, :]
    sees_wall = (z >= 0) & (z <= CEILING_HEIGHT)
    assert sees_wall.sum() > 1000
    np.testing.assert_allclose(depth[sees_wall], np.broadcast_to(t_wall, depth.shape)[sees_wall], atol=1e-4)
    assert np.all(cls[sees_wall] == objects.CLASS_WALL)
    # Every other pixel sees the floor (below) or the ceiling (above), at its analytic depth.
    below = ~sees_wall & (v[:, None] < 0)
    above = ~sees_wall & (v[:, None] > 0)
    assert np.all(cls[below] == objects.CLASS_FLOOR) and np.all(cls[above] == objects.CLASS_CEILING)
    np.testing.assert_allclose(depth[below], np.broadcast_to(-H / v[:, None], depth.shape)[below], rtol=1e-5)
    ceil_t = np.broadcast_to((CEILING_HEIGHT - H) / v[:, None], depth.shape)
    np.testing.assert_allclose(depth[above], ceil_t[above], rtol=1e-5)
    # Headlight shading: the wall's normal is -x, so every wall pixel has shade ambient + diffuse cos(yaw).
    expect = colour(objects.WALL_RGB, LIGHT_AMBIENT + LIGHT_DIFFUSE * math.cos(yaw))
    assert np.all(rgb[sees_wall] == expect)


def test_yaw_convention_and_rotation_invariance():
    """yaw 90° looks along +y; rotating the world and the pose together gives the same image."""
    a = run(make_scene([wall_x(3.0)], [(0, (2.0, 0.4))]), (0.0, 0.0, 0.0))
    wall_y = ((-20.0, 3.0, 0.0), (20.0, 3.1, CEILING_HEIGHT), objects.CLASS_WALL)
    b = run(make_scene([wall_y], [(0, (-0.4, 2.0))]), (0.0, 0.0, math.pi / 2))
    np.testing.assert_allclose(a[1], b[1], atol=1e-4)
    assert np.mean(a[2] == b[2]) > 0.999
    # A full turn changes nothing.
    c = run(make_scene([wall_x(3.0)], [(0, (2.0, 0.4))]), (0.0, 0.0, 2 * math.pi))
    np.testing.assert_allclose(a[1], c[1], atol=1e-4)


def test_left_right_top_bottom():
    # A cylinder to the left (+y) appears in the left half of the image, one to the right in the right half.
    _, _, cls = run(make_scene(cylinders=[(0, (3.0, 1.0))]), (0.0, 0.0, 0.0))
    cols = np.nonzero((cls == objects.CLASS_TARGET).any(axis=0))[0]
    assert len(cols) > 0 and cols.max() < CFG.width_px // 2
    _, _, cls = run(make_scene(cylinders=[(0, (3.0, -1.0))]), (0.0, 0.0, 0.0))
    cols = np.nonzero((cls == objects.CLASS_TARGET).any(axis=0))[0]
    assert len(cols) > 0 and cols.min() >= CFG.width_px // 2
    # A low box (below the camera) appears in the bottom half only, a floating one above it in the top half.
    low = ((2.0, -1.0, 0.0), (2.5, 1.0, 0.3), objects.CLASS_FURNITURE)
    _, _, cls = run(make_scene([low]), (0.0, 0.0, 0.0))
    rows = np.nonzero((cls == objects.CLASS_FURNITURE).any(axis=1))[0]
    assert len(rows) > 0 and rows.min() >= CFG.height_px // 2
    high = ((2.0, -1.0, 1.8), (2.5, 1.0, 2.0), objects.CLASS_FURNITURE)
    _, _, cls = run(make_scene([high]), (0.0, 0.0, 0.0))
    rows = np.nonzero((cls == objects.CLASS_FURNITURE).any(axis=1))[0]
    assert len(rows) > 0 and rows.max() < CFG.height_px // 2


def test_cylinder_centre_pixel_depth():
    d, r = 2.5, objects.OBJECT_RADIUS
    scene = make_scene(cylinders=[(objects.K_MAX + 1, (d, 0.0))])  # the goal slot
    # Odd size: pixel (32, 32) is on the optical axis; a camera lower than the cylinder top sees its side.
    low = CameraConfig(65, 65, camera_height=0.5)
    rgb, depth, cls = run(scene, (0.0, 0.0, 0.0), low)
    assert abs(depth[32, 32] - (d - r)) < 1e-5
    assert cls[32, 32] == objects.CLASS_GOAL
    assert np.all(rgb[32, 32] == colour(objects.GOAL_RGB, 1.0))  # facing the headlight
    # Even size: the centre columns' rays meet the circle where the quadratic says.
    _, depth, cls = run(scene, (0.0, 0.0, 0.0), CameraConfig(64, 64, camera_height=0.5))
    u, _ = slopes(CFG)
    for col in (31, 32):
        # (t - d)^2 + (u t)^2 = r^2, nearest root.
        a, b, c = 1 + u[col] ** 2, -2 * d, d * d - r * r
        t = (-b - math.sqrt(b * b - 4 * a * c)) / (2 * a)
        assert abs(depth[32, col] - t) < 1e-4 and cls[32, col] == objects.CLASS_GOAL


def test_cylinder_top_face():
    """Looking down on a cylinder top (0.8 m, below the 0.88 m camera) gives depth (h - 0.8) / |v|."""
    d, r = 0.6, objects.OBJECT_RADIUS
    rgb, depth, cls = run(make_scene(cylinders=[(0, (d, 0.0))]), (0.0, 0.0, 0.0))
    u, v = slopes(CFG)
    col = 32
    # The column's ray crosses the circle between planar depths t0 and t1 (roots of the quadratic).
    qa, qb, qc = 1 + u[col] ** 2, -2 * d, d * d - r * r
    t0, t1 = ((-qb + s * math.sqrt(qb * qb - 4 * qa * qc)) / (2 * qa) for s in (-1, 1))
    t_top = (H - objects.OBJECT_HEIGHT) / -np.minimum(v, -1e-9)
    rows = np.nonzero((v < 0) & (t_top > t0 + 1e-3) & (t_top < t1 - 1e-3))[0]
    assert len(rows) >= 3
    np.testing.assert_allclose(depth[rows, col], t_top[rows], rtol=1e-5)
    assert np.all(cls[rows, col] == objects.CLASS_TARGET)
    assert np.all(rgb[rows, col] == colour(objects.TARGET_RGB[0], LIGHT_AMBIENT))  # vertical normal
    # Below those rows the side is hit at the entry depth, lit by the headlight.
    side = np.nonzero(v < -(H - objects.OBJECT_HEIGHT) / t0)[0]
    side = side[H + v[side] * t0 >= 0]
    np.testing.assert_allclose(depth[side, col], t0, atol=1e-4)


def test_floor_and_ceiling_depth():
    config = CameraConfig(64, 64, max_depth=200.0)
    rgb, depth, cls = run(make_scene(), (1.0, 2.0, 0.7), config)
    _, v = slopes(config)
    expect = np.where(v < 0, -H / v, (CEILING_HEIGHT - H) / v)
    np.testing.assert_allclose(depth, np.broadcast_to(expect[:, None], depth.shape), rtol=1e-5)
    assert np.all(cls[v < 0] == objects.CLASS_FLOOR) and np.all(cls[v > 0] == objects.CLASS_CEILING)
    assert np.all(rgb[v < 0] == colour(objects.FLOOR_RGB, LIGHT_AMBIENT))
    assert np.all(rgb[v > 0] == colour(objects.CEILING_RGB, LIGHT_AMBIENT))
    # Clipped at the default max_depth.
    _, depth, _ = run(make_scene(), (1.0, 2.0, 0.7))
    np.testing.assert_allclose(
        depth, np.broadcast_to(np.minimum(expect, 5.0)[:, None], depth.shape), rtol=1e-5
    )


def test_horizontal_ray_that_hits_nothing():
    """With an odd height the middle row is horizontal: no floor, no ceiling, no wall -> a miss."""
    rgb, depth, cls = run(make_scene(), (0.0, 0.0, 0.0), CameraConfig(65, 65))
    assert np.all(cls[32] == objects.CLASS_NONE) and np.all(depth[32] == 5.0) and np.all(rgb[32] == 0)
    assert np.all(cls[31] == objects.CLASS_CEILING) and np.all(cls[33] == objects.CLASS_FLOOR)
    # ... and a wall in front is still hit by it.
    _, depth, cls = run(make_scene([wall_x(3.0)]), (0.0, 0.0, 0.0), CameraConfig(65, 65))
    assert np.all(cls[32] == objects.CLASS_WALL) and abs(depth[32, 32] - 3.0) < 1e-5


def test_hidden_cylinder_is_not_rendered():
    boxes = [wall_x(4.0)]
    shown = make_scene(boxes, [(3, (2.0, 0.0))])
    hidden = shown.with_cylinders(shown.cyl_xy, jnp.zeros(raycast.NUM_CYLINDERS, bool))
    _, _, c_shown = run(shown, (0.0, 0.0, 0.0))
    rgb_h, d_hidden, c_hidden = run(hidden, (0.0, 0.0, 0.0))
    assert (c_shown == objects.CLASS_TARGET).sum() > 50
    assert not np.any(c_hidden == objects.CLASS_TARGET)
    rgb_e, d_empty, c_empty = run(make_scene(boxes), (0.0, 0.0, 0.0))
    assert np.array_equal(d_hidden, d_empty) and np.array_equal(c_hidden, c_empty)
    assert np.array_equal(rgb_h, rgb_e)


def test_padding_boxes_are_ignored():
    scene = make_scene([wall_x(3.0)])
    ghost = scene.replace(
        box_min=scene.box_min.at[1].set(jnp.asarray([1.0, -1.0, 0.0])),
        box_max=scene.box_max.at[1].set(jnp.asarray([1.5, 1.0, 2.5])),
    )  # slot 1 stays invalid
    assert all(
        np.array_equal(a, b) for a, b in zip(run(scene, (0, 0, 0)), run(ghost, (0, 0, 0)), strict=True)
    )


def test_layers_truncation_and_candidate_count():
    # Six cylinders in a line along the view axis: the centre columns meet all six, and the farther ones
    # show above the nearer ones (their tops are below the camera), so two layers are not enough.
    cyl = [(i, (1.0 + i, 0.0)) for i in range(6)]
    scene = make_scene([wall_x(10.0)], cyl)
    count = np.asarray(jax.jit(lambda s, p: raycast.column_candidates(s, p, CFG))(scene, jnp.zeros(3)))
    assert count[31] == 6 and count[32] == 6 and count.max() == 6
    full = run(scene, (0.0, 0.0, 0.0), layers=6)
    assert all(np.array_equal(a, b) for a, b in zip(full, run(scene, (0.0, 0.0, 0.0)), strict=True))
    # Row 32 looks down at slope -1/64 and meets the top of the fifth cylinder (~5.1 m away).
    assert (
        full[2][32, 32] == objects.CLASS_TARGET
        and full[0][32, 32].tolist() == colour(objects.TARGET_RGB[4], LIGHT_AMBIENT).tolist()
    )
    _, _, c2 = run(scene, (0.0, 0.0, 0.0), layers=2)
    assert c2[32, 32] != objects.CLASS_TARGET
    only = count <= 2
    assert np.array_equal(c2[:, only], full[2][:, only])


# -- a per-pixel reference ------------------------------------------------------------------------


def reference_render(scene: raycast.RenderScene, pose, config: CameraConfig):
    """Per-pixel 3D ray casting in float64 NumPy: depth (H, W), classes (H, W), rgb float (H, W, 3)."""
    x, y, yaw = map(float, pose)
    u, v = slopes(config)
    f = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    d = f[None, None] + u[None, :, None] * right[None, None] + v[:, None, None] * np.array([0, 0, 1.0])
    o = np.array([x, y, config.camera_height])
    best = np.full(d.shape[:2], np.inf)
    cls = np.zeros(d.shape[:2], np.int64)
    rgb = np.zeros(d.shape[:2] + (3,))

    def keep(t, take, c, colour, shade):
        nonlocal best, cls, rgb
        best = np.where(take, t, best)
        cls = np.where(take, c, cls)
        rgb = np.where(take[..., None], np.asarray(colour) * np.asarray(shade)[..., None], rgb)

    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(d[..., 2] < 0, -o[2] / d[..., 2], np.inf)
        t_ceil = np.where(d[..., 2] > 0, (CEILING_HEIGHT - o[2]) / d[..., 2], np.inf)
        keep(
            t_floor,
            t_floor < best,
            objects.CLASS_FLOOR,
            objects.FLOOR_RGB,
            np.full(best.shape, LIGHT_AMBIENT),
        )
        keep(
            t_ceil,
            t_ceil < best,
            objects.CLASS_CEILING,
            objects.CEILING_RGB,
            np.full(best.shape, LIGHT_AMBIENT),
        )
        boxes = zip(
            np.asarray(scene.box_min), np.asarray(scene.box_max), np.asarray(scene.box_class),
            np.asarray(scene.box_rgb), np.asarray(scene.box_valid), strict=True,
        )  # fmt: skip
        for lo, hi, c, colour, ok in boxes:
            if not ok:
                continue
            t1, t2 = (lo - o) / d, (hi - o) / d
            tn, tf = np.minimum(t1, t2), np.maximum(t1, t2)
            t_in, axis = tn.max(-1), tn.argmax(-1)
            take = (t_in <= tf.min(-1)) & (t_in > 0) & (t_in < best)
            # Entered through face `axis`, normal -sign(d_axis) e_axis: -n.f = sign(d_axis) f_axis.
            cos = np.take_along_axis(np.sign(d) * f, axis[..., None], -1)[..., 0]
            keep(t_in, take, c, colour, LIGHT_AMBIENT + LIGHT_DIFFUSE * np.clip(cos, 0, 1))
        cyls = zip(
            np.asarray(scene.cyl_xy), np.asarray(scene.cyl_class), np.asarray(scene.cyl_rgb),
            np.asarray(scene.cyl_visible), strict=True,
        )  # fmt: skip
        for q, c, colour, ok in cyls:
            if not ok:
                continue
            m = o[:2] - q
            a2 = (d[..., :2] ** 2).sum(-1)
            b = (d[..., :2] * m).sum(-1)
            disc = b * b - a2 * ((m * m).sum() - objects.OBJECT_RADIUS**2)
            root = np.sqrt(np.maximum(disc, 0))
            ta, tb = (-b - root) / a2, (-b + root) / a2
            z1, z2 = (0 - o[2]) / d[..., 2], (objects.OBJECT_HEIGHT - o[2]) / d[..., 2]
            zlo, zhi = np.minimum(z1, z2), np.maximum(z1, z2)
            t_in = np.maximum(ta, zlo)
            take = (disc > 0) & (t_in <= np.minimum(tb, zhi)) & (t_in > 0) & (t_in < best)
            n = (m + ta[..., None] * d[..., :2]) / objects.OBJECT_RADIUS
            cos = -(n * f[:2]).sum(-1)
            shade = np.where(ta >= zlo, LIGHT_AMBIENT + LIGHT_DIFFUSE * np.clip(cos, 0, 1), LIGHT_AMBIENT)
            keep(t_in, take, c, colour, shade)
    cls = np.where(np.isfinite(best), cls, objects.CLASS_NONE)
    return np.minimum(best, config.max_depth), cls, np.round(np.clip(rgb, 0, 1) * 255)


def random_scene(rng: np.random.Generator) -> raycast.RenderScene:
    """Walls around a 10 m room, random (possibly overlapping or floating) boxes, random cylinders."""
    boxes = [
        ((-0.1, -0.1, 0.0), (10.1, 0.0, CEILING_HEIGHT), objects.CLASS_WALL),
        ((-0.1, 10.0, 0.0), (10.1, 10.1, CEILING_HEIGHT), objects.CLASS_WALL),
        ((-0.1, -0.1, 0.0), (0.0, 10.1, CEILING_HEIGHT), objects.CLASS_WALL),
        ((10.0, -0.1, 0.0), (10.1, 10.1, CEILING_HEIGHT), objects.CLASS_WALL),
    ]
    for _ in range(N_BOX - len(boxes)):
        lo = np.append(rng.uniform(1, 8, 2), rng.choice([0.0, rng.uniform(0.2, 1.5)]))
        hi = lo + np.append(rng.uniform(0.2, 1.5, 2), rng.uniform(0.3, 1.6))
        boxes.append((tuple(lo), tuple(hi), objects.CLASS_FURNITURE))
    cyl = [(i, tuple(rng.uniform(1, 9, 2))) for i in range(raycast.NUM_CYLINDERS) if rng.random() < 0.7]
    return make_scene(boxes, cyl)


@pytest.mark.parametrize("layers", [raycast.MAX_LAYERS, raycast.DEFAULT_LAYERS])
def test_matches_per_pixel_reference(layers):
    """Random rooms with overlapping and floating boxes and cylinders, against `reference_render`."""
    rng = np.random.default_rng(7)
    config = CameraConfig(48, 48)
    fn = jax.jit(lambda s, p: raycast.render(s, p, config, layers=layers))
    count = jax.jit(lambda s, p: raycast.column_candidates(s, p, config))
    depth_ok = cls_ok = rgb_ok = n = 0
    for _ in range(12):
        scene = random_scene(rng)
        pose = jnp.asarray([*rng.uniform(0.5, 9.5, 2), rng.uniform(-math.pi, math.pi)], jnp.float32)
        if int(count(scene, pose).max()) > layers:
            continue
        ref_d, ref_c, ref_rgb = reference_render(scene, np.asarray(pose), config)
        rgb, depth, cls = (np.asarray(a) for a in fn(scene, pose))
        depth_ok += np.sum(np.abs(depth - ref_d) < 1e-3)
        cls_ok += np.sum(cls == ref_c)
        rgb_ok += np.sum(np.abs(rgb.astype(float) - ref_rgb).max(-1) <= 1)
        n += depth.size
    assert n >= 8 * 48 * 48
    # Only pixels whose rays graze an edge may differ (float32 here, float64 there).
    assert depth_ok / n > 0.998 and cls_ok / n > 0.998 and rgb_ok / n > 0.998


def test_default_layers_exact_on_generated_apartments():
    """On real apartments no column needs more than the default layers, so the default is exact."""
    rng = np.random.default_rng(0)
    fn_all = jax.jit(jax.vmap(lambda s, p: raycast.render(s, p, CFG, layers=raycast.MAX_LAYERS)))
    fn_def = raycast.batch_renderer(CFG)
    count = jax.jit(jax.vmap(lambda s, p: raycast.column_candidates(s, p, CFG)))
    scenes, poses = [], []
    for seed in (0, 1, 2, 3):
        plan, grid = load_plan("standard", seed), load_grid("standard", seed)
        cells = grid.navigable_cells()
        for _ in range(8):
            xy = grid.to_world(cells[rng.integers(len(cells), size=raycast.NUM_CYLINDERS)])
            scenes.append(raycast.scene_from_plan(plan, 64, xy, np.ones(raycast.NUM_CYLINDERS, bool)))
            p = grid.to_world(cells[rng.integers(len(cells))])
            poses.append([p[0], p[1], rng.uniform(-math.pi, math.pi)])
    batch = jax.tree.map(lambda *x: jnp.stack(x), *scenes)
    poses = jnp.asarray(poses, jnp.float32)
    assert int(count(batch, poses).max()) <= raycast.DEFAULT_LAYERS
    for a, b in zip(fn_all(batch, poses), fn_def(batch, poses), strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b))


# -- batching, shapes, tracing --------------------------------------------------------------------


def three_worlds():
    tiny = TinyGenerator()(0)
    plans = [tiny, load_plan("standard", 0), load_plan("standard", 1)]
    scenes = []
    for i, plan in enumerate(plans):
        xy = np.tile(np.array([[2.0 + i, 1.5]]), (raycast.NUM_CYLINDERS, 1))
        xy[:, 1] += np.arange(raycast.NUM_CYLINDERS) * 0.5
        vis = np.arange(raycast.NUM_CYLINDERS) % (i + 2) == 0
        scenes.append(raycast.scene_from_plan(plan, 64, xy, vis))
    poses = np.array([[1.0, 1.0, 0.3], [3.0, 2.5, 2.0], [2.5, 3.0, -1.2]], np.float32)
    return scenes, poses


def test_vmap_batch_equals_single_renders():
    scenes, poses = three_worlds()
    batch = jax.tree.map(lambda *x: jnp.stack(x), *scenes)
    out = raycast.batch_renderer(CFG)(batch, jnp.asarray(poses))
    single = jax.jit(lambda s, p: raycast.render(s, p, CFG))
    for i, (scene, pose) in enumerate(zip(scenes, poses, strict=True)):
        one = single(scene, jnp.asarray(pose))
        for a, b in zip(out, one, strict=True):
            assert np.array_equal(np.asarray(a[i]), np.asarray(b))
    # The three worlds differ, and a second call gives the same bits (determinism).
    assert not np.array_equal(np.asarray(out[1][0]), np.asarray(out[1][1]))
    again = raycast.batch_renderer(CFG)(batch, jnp.asarray(poses))
    assert all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in zip(out, again, strict=True))


@pytest.mark.parametrize("res", [64, 128, 256])
def test_shapes_dtypes_and_finite(res):
    scenes, poses = three_worlds()
    batch = jax.tree.map(lambda *x: jnp.stack(x), *scenes)
    config = CameraConfig(res, res)
    rgb, depth, cls = raycast.batch_renderer(config)(batch, jnp.asarray(poses))
    assert rgb.shape == (3, res, res, 3) and rgb.dtype == jnp.uint8
    assert depth.shape == (3, res, res) and depth.dtype == jnp.float32
    assert cls.shape == (3, res, res) and cls.dtype == jnp.int8
    depth = np.asarray(depth)
    assert np.all(np.isfinite(depth)) and depth.min() > 0 and depth.max() <= config.max_depth
    assert set(np.unique(np.asarray(cls))) <= set(range(len(objects.CLASS_NAMES)))
    # Inside a closed apartment every pixel sees something.
    assert not np.any(np.asarray(cls) == objects.CLASS_NONE)


def test_no_retrace_across_scenes():
    scenes, poses = three_worlds()

    @jax.jit
    @chex.assert_max_traces(n=1)
    def fn(scene, pose):
        return raycast.render(scene, pose, CFG)

    chex.clear_trace_counter()
    for scene, pose in zip(scenes, poses, strict=True):
        jax.block_until_ready(fn(scene, jnp.asarray(pose)))
    # A different padded shape is a new program: the check fires (so it is not vacuous).
    bigger = raycast.scene_from_plan(load_plan("standard", 0), 72)
    with pytest.raises(AssertionError):
        fn(bigger, jnp.asarray(poses[0]))


# -- the host helper ------------------------------------------------------------------------------


def test_scene_from_plan_layout_and_errors():
    plan = TinyGenerator()(0)
    xy = np.arange(2 * raycast.NUM_CYLINDERS, dtype=np.float32).reshape(-1, 2)
    vis = np.arange(raycast.NUM_CYLINDERS) < 3
    s = raycast.scene_from_plan(plan, 12, xy, vis)
    n_w, n_f = len(plan.walls), len(plan.furniture)
    assert np.array_equal(np.asarray(s.box_valid), np.arange(12) < n_w + n_f)
    assert np.all(np.asarray(s.box_class)[:n_w] == objects.CLASS_WALL)
    assert np.all(np.asarray(s.box_class)[n_w : n_w + n_f] == objects.CLASS_FURNITURE)
    b = plan.boxes3d
    np.testing.assert_allclose(np.asarray(s.box_min)[: n_w + n_f], b[:, :3] - b[:, 3:], atol=1e-6)
    np.testing.assert_allclose(np.asarray(s.box_max)[: n_w + n_f], b[:, :3] + b[:, 3:], atol=1e-6)
    np.testing.assert_allclose(np.asarray(s.box_max)[n_w - 1, 2], CEILING_HEIGHT)
    np.testing.assert_array_equal(np.asarray(s.cyl_xy), xy)
    np.testing.assert_array_equal(np.asarray(s.cyl_visible), vis)
    rgb, cls = raycast.cylinder_style()
    assert (
        cls[raycast.CONTAINER_SLOT] == objects.CLASS_CONTAINER
        and cls[raycast.GOAL_SLOT] == objects.CLASS_GOAL
    )
    np.testing.assert_allclose(rgb[: objects.K_MAX], objects.TARGET_RGB)
    with pytest.raises(raycast.SceneCapacityError, match="max_boxes=5"):
        raycast.scene_from_plan(plan, 5)
    with pytest.raises(ValueError, match="cyl_xy"):
        raycast.scene_from_plan(plan, 12, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="cyl_visible"):
        raycast.scene_from_plan(plan, 12, xy, np.ones(4, bool))


def test_layers_out_of_range_is_an_error():
    with pytest.raises(ValueError, match="layers must be in"):
        raycast.render(make_scene(), jnp.zeros(3), CFG, layers=raycast.MAX_LAYERS + 1)
    with pytest.raises(ValueError, match="layers must be in"):
        raycast.render(make_scene(), jnp.zeros(3), CFG, layers=0)
