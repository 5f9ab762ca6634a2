"""Agent-obstacle collision through MJX: the MJCF template with one world's box slots as data (jittable).

The compiled template is shared by every world; a world's walls and furniture are written into the
model's slot fields (``geom_pos``, ``geom_size`` and the bounds ``geom_rbound`` / ``geom_aabb``, which
MJX's culling reads) before ``mjx.kinematics`` and ``mjx.collision`` run for the candidate agent pose.
A candidate collides when any contact of the agent sphere has a negative distance.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
from mujoco import mjx

from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.scenes.mjcf import AGENT_QPOS, GeomLayout, SlotCounts, build_model


@functools.lru_cache(maxsize=8)
def make_mjx_collides(slots: SlotCounts) -> Callable[[EpisodePool, jnp.ndarray, jnp.ndarray], jnp.ndarray]:
    """A ``(pool, episode, xy (2,)) -> bool ()`` collision test on the MJCF template of box `slots` (one
    function per slot counts, so envs of equal settings share their compiled programs)."""
    model = build_model(slots)
    layout = GeomLayout.for_slots(slots)
    # This process's own first device: MJX's default, `jax.devices()[0]`, belongs to process 0 alone when
    # training runs over several processes (`jax.distributed`).
    device = jax.local_devices()[0]
    mx = mjx.put_model(model, device=device)
    d0 = mjx.make_data(mx, device=device)
    rows = jnp.arange(*layout.scene)
    agent = layout.agent

    def collides(pool: EpisodePool, ep: jnp.ndarray, xy: jnp.ndarray) -> jnp.ndarray:
        lo, hi = pool.box_min[ep], pool.box_max[ep]
        size = (hi - lo) / 2
        m = mx.replace(
            geom_pos=mx.geom_pos.at[rows].set((hi + lo) / 2),
            geom_size=mx.geom_size.at[rows].set(size),
            geom_rbound=mx.geom_rbound.at[rows].set(jnp.linalg.norm(size, axis=-1)),
            geom_aabb=mx.geom_aabb.at[rows].set(jnp.concatenate([jnp.zeros_like(size), size], axis=-1)),
        )
        qpos = d0.qpos.at[AGENT_QPOS].set(jnp.stack([xy[0], xy[1], 0.0]).astype(d0.qpos.dtype))
        d = mjx.collision(m, mjx.kinematics(m, d0.replace(qpos=qpos)))
        contact = d._impl.contact
        mine = (contact.geom[:, 0] == agent) | (contact.geom[:, 1] == agent)
        return jnp.any(mine & (contact.dist < 0.0))

    return collides
