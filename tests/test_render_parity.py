"""Parity of the in-jit ray caster with the host `mujoco.Renderer` on generated apartments.

For random poses in a few standard apartments, with visible cylinders on navigable cells in front of
the camera, the two renderers must agree on planar depth (within 2 cm) and on the semantic class on at
least 98% of the pixels, at 64x64 and 128x128. The mean absolute RGB difference is checked loosely.
Run with ``-s`` to see the measured figures.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from longhot_mjx.render import raycast
from longhot_mjx.render.host import HostRenderer
from longhot_mjx.scenes import mjcf, objects
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.scenes.splits import SPLITS, load_grid, load_plan

SEEDS = (SPLITS["train"][1][0], SPLITS["train"][1][7], SPLITS["val"][1][5], SPLITS["test"][1][3])
POSES_PER_SCENE = 15
DEPTH_TOL = 0.02
MIN_AGREE = 0.98


def place_objects(rng, cells, xy, yaw):
    """Up to six of the cylinder slots on navigable cells 0.6-4 m in front (within 40°) of the camera."""
    fwd = np.array([math.cos(yaw), math.sin(yaw)])
    left = np.array([-fwd[1], fwd[0]])
    rel = cells - xy
    dist = np.linalg.norm(rel, axis=1)
    bearing = np.abs(np.arctan2(rel @ left, rel @ fwd))
    near = np.nonzero((dist > 0.6) & (dist < 4.0) & (bearing < math.radians(40)))[0]
    pos = np.zeros((mjcf.N_OBJECTS, 2))
    vis = np.zeros(mjcf.N_OBJECTS, bool)
    n = min(6, len(near))
    slots = rng.choice(mjcf.N_OBJECTS, size=n, replace=False)
    pos[slots] = cells[rng.choice(near, size=n, replace=False)]
    vis[slots] = True
    return pos, vis


@pytest.mark.parametrize("res", [64, 128])
def test_raycaster_matches_host_renderer(res):
    assert mjcf.N_OBJECTS == raycast.NUM_CYLINDERS and mjcf.GOAL_SLOT == raycast.GOAL_SLOT
    slots = mjcf.slots_for("standard")
    config = CameraConfig(res, res)
    render = jax.jit(lambda s, p: raycast.render(s, p, config))
    rng = np.random.default_rng(res)
    depth_ok = class_ok = n_pix = 0
    rgb_abs = 0.0
    frames = []
    for seed in SEEDS:
        plan, grid = load_plan("standard", seed), load_grid("standard", seed)
        model = mjcf.build_model(slots)
        mjcf.apply_layout(model, plan, slots)
        cells = grid.to_world(grid.navigable_cells())
        with HostRenderer(model, config) as host:
            for _ in range(POSES_PER_SCENE):
                xy = cells[rng.integers(len(cells))]
                yaw = float(rng.uniform(-math.pi, math.pi))
                pos, vis = place_objects(rng, cells, xy, yaw)
                mjcf.set_objects(host.data, pos, vis)
                h_rgb, h_depth, h_cls = host.render_pose(float(xy[0]), float(xy[1]), yaw)
                scene = raycast.scene_from_plan(plan, slots.boxes, pos, vis)
                r_rgb, r_depth, r_cls = (
                    np.asarray(a) for a in render(scene, jnp.asarray([xy[0], xy[1], yaw], jnp.float32))
                )
                d_ok = np.abs(r_depth - h_depth) <= DEPTH_TOL
                c_ok = r_cls == h_cls
                depth_ok += int(d_ok.sum())
                class_ok += int(c_ok.sum())
                rgb_abs += float(np.abs(r_rgb.astype(np.float64) - h_rgb).sum() / 3)
                n_pix += d_ok.size
                shows_object = bool(np.any(h_cls >= objects.CLASS_TARGET))
                pose = tuple(np.round([*xy, yaw], 3).tolist())
                frames.append((float(d_ok.mean()), float(c_ok.mean()), seed, pose, shows_object))
    depth_frac, class_frac, rgb_mae = depth_ok / n_pix, class_ok / n_pix, rgb_abs / n_pix
    worst_depth = min(frames)
    worst_class = min(frames, key=lambda f: f[1])
    print(
        f"\n{res}x{res}: {len(frames)} frames; depth within {DEPTH_TOL} m: {100 * depth_frac:.3f}%, "
        f"same class: {100 * class_frac:.3f}%, mean |RGB| difference {rgb_mae:.3f}/255; worst frame: "
        f"depth {100 * worst_depth[0]:.2f}%, class {100 * worst_class[1]:.2f}%"
    )
    # The frames are not trivial: most show at least one of the placed objects.
    assert sum(f[4] for f in frames) >= len(frames) // 2
    assert depth_frac >= MIN_AGREE, (depth_frac, worst_depth)
    assert class_frac >= MIN_AGREE, (class_frac, worst_class)
    # No single frame far off (a convention error would show in every frame, a bug in some).
    assert worst_depth[0] >= 0.95 and worst_class[1] >= 0.95, (worst_depth, worst_class)
    assert rgb_mae < 2.0
