"""Collision of the agent disc with the obstacle boxes of one world (jittable).

Two interchangeable back-ends answer "would the agent, centred at p, touch an obstacle?":
`analytic` (exact planar disc-box distance, the same test the occupancy grid uses) and `mjx`
(`mjx.kinematics` + `mjx.collision` of the MJCF template with this world's box slots as data). A test
checks that they agree.
"""

from __future__ import annotations

import jax.numpy as jnp

from longhot_mjx.scenes.floorplan import AGENT_RADIUS


def disc_box_distance(p: jnp.ndarray, box_min: jnp.ndarray, box_max: jnp.ndarray) -> jnp.ndarray:
    """Planar distance from point p (2,) to each box footprint; float32 (NB,), 0 inside."""
    dx = jnp.maximum(jnp.maximum(box_min[:, 0] - p[0], p[0] - box_max[:, 0]), 0.0)
    dy = jnp.maximum(jnp.maximum(box_min[:, 1] - p[1], p[1] - box_max[:, 1]), 0.0)
    return jnp.sqrt(dx * dx + dy * dy)


def analytic_collides(
    p: jnp.ndarray,
    box_min: jnp.ndarray,
    box_max: jnp.ndarray,
    box_valid: jnp.ndarray,
    radius: float = AGENT_RADIUS,
) -> jnp.ndarray:
    """bool (): the disc of `radius` at p overlaps a valid box that stands on the floor."""
    d = disc_box_distance(p, box_min, box_max)
    return jnp.any(box_valid & (box_max[:, 2] > 0.0) & (d < radius))
