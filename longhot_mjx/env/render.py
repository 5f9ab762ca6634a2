"""The in-jit renderer of the transport environment: pool episode and world state -> RGB-D (jittable).

The adapter from the env's state to the ray caster's scene lives here, beside the state it reads, so that
`render/` knows nothing of the env (the layers point down: env -> render -> scenes).
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax.numpy as jnp

from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.env.rules import IN_SCENE, WorldState
from longhot_mjx.render import raycast
from longhot_mjx.scenes import objects
from longhot_mjx.scenes.camera import CameraConfig


def render_scene(pool: EpisodePool, world: WorldState) -> raycast.RenderScene:
    """The `RenderScene` of `world`: its episode's boxes and the objects still in the scene."""
    ep = world.episode
    k = pool.num_objects
    box_class = pool.box_class[ep]
    box_rgb = jnp.where(
        (box_class == objects.CLASS_WALL)[:, None],
        jnp.asarray(objects.WALL_RGB, jnp.float32),
        jnp.asarray(objects.FURNITURE_RGB, jnp.float32),
    )
    style_rgb, style_cls = raycast.cylinder_style()
    pad = objects.K_MAX - k
    cyl_xy = jnp.concatenate(
        [world.target_pos, jnp.zeros((pad, 2), jnp.float32), world.container_pos[None], pool.goal[ep][None]]
    )
    cyl_visible = jnp.concatenate(
        [
            world.target_status == IN_SCENE,
            jnp.zeros((pad,), bool),
            ~world.container_held[None],
            jnp.ones((1,), bool),
        ]
    )
    cyl_rgb = jnp.asarray(style_rgb).at[:k].set(pool.target_rgb[ep])
    return raycast.RenderScene(
        box_min=pool.box_min[ep],
        box_max=pool.box_max[ep],
        box_rgb=box_rgb,
        box_class=box_class,
        box_valid=pool.box_valid[ep],
        cyl_xy=cyl_xy,
        cyl_rgb=cyl_rgb,
        cyl_class=jnp.asarray(style_cls),
        cyl_visible=cyl_visible,
    )


@functools.lru_cache(maxsize=32)
def make_pool_renderer(
    config: EnvConfig,
) -> Callable[[EpisodePool, WorldState], tuple[jnp.ndarray, jnp.ndarray]]:
    """(pool, world) -> (rgb uint8 (R, R, 3), depth float32 (R, R)) at the env's resolution (one function
    per config, so envs of equal settings share their compiled programs)."""
    cam = CameraConfig(height_px=config.resolution, width_px=config.resolution, max_depth=config.max_depth)

    def render(pool: EpisodePool, world: WorldState) -> tuple[jnp.ndarray, jnp.ndarray]:
        rgb, depth, _ = raycast.render(render_scene(pool, world), world.pose, cam)
        return rgb, depth

    return render
