"""Invariants of the transport state, checked by the tests and the long random-play benchmark (jittable)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import State

from longhot_mjx.env.collision import disc_box_distance
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.env.rules import DELIVERED, HELD, IN_SCENE


def invariants(pool: EpisodePool, state: State, hand_capacity: int = 2) -> dict[str, jnp.ndarray]:
    """Batched checks of one step's state (B worlds); each value is a scalar over the batch.

    Returns:
      ``clearance`` float32: the smallest distance from an agent centre to an obstacle (>= the agent radius);
      ``one_place``: every target is in the scene, in hand or delivered; ``observed``: O_h and O_g match
      the target states; ``capacity``: at most `hand_capacity` targets held without the container;
      ``finite``: rewards and metrics are finite.
    """
    w = state.pipeline_state
    k = w.target_status.shape[-1]
    d = jax.vmap(
        lambda p, e: jnp.min(
            jnp.where(pool.box_valid[e], disc_box_distance(p, pool.box_min[e], pool.box_max[e]), 1e9)
        )
    )(w.pose[:, :2], w.episode)
    status = w.target_status
    return {
        "clearance": jnp.min(d),
        "one_place": jnp.all((status == IN_SCENE) | (status == HELD) | (status == DELIVERED)),
        "observed": jnp.all(state.obs["hand"][:, :k] == (status == HELD))
        & jnp.all(state.obs["hand"][:, k] == w.container_held)
        & jnp.all(state.obs["goal_state"] == (status == DELIVERED)),
        "capacity": jnp.all(w.container_held | (jnp.sum(status == HELD, axis=1) <= hand_capacity)),
        "finite": jnp.all(jnp.isfinite(state.reward))
        & jnp.all(jnp.stack([jnp.all(jnp.isfinite(v)) for v in state.metrics.values()])),
    }
