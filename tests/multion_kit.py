"""Hand-made m-ON episodes on the tiny two-room flat (8 m x 6 m, a partition at x = 4 with a door for
y in [2.5, 3.7], a table at [5.5, 6.7] x [4.2, 5.2]), for the MultiON tests."""

from __future__ import annotations

import types

import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx.env.multion import MultiONConfig, MultiONEnv
from longhot_mjx.env.multion_pool import build_multion_pool
from longhot_mjx.scenes.field_cache import GeodesicCache
from longhot_mjx.scenes.multion_episodes import MULTION_FIELDS, reference_legs
from longhot_mjx.scenes.splits import load_grid

#: Start at (1, 1) facing +x; target 0 two metres ahead, target 1 up the left room, target 2 in the
#: right room (through the door).
TARGETS = [[3.0, 1.0], [1.0, 3.5], [6.5, 2.0]]


def true_legs(start, targets) -> list[float]:
    """The reference legs of a tiny-flat episode, measured as the sampler measures them."""
    cache = GeodesicCache(load_grid("tiny", 0), kind=MULTION_FIELDS)
    return [float(x) for x in reference_legs(cache, np.asarray(start, float), np.asarray(targets, float))]


def tiny_multion_episode(**over):
    """An m-ON episode on the tiny flat (override any field; legs default to the true geodesics)."""
    ep = dict(
        episode_id="multion-tiny-0",
        scene_id="tiny-00000",
        scene_family="tiny",
        scene_seed=0,
        start_position=[1.0, 1.0],
        start_yaw=0.0,
        targets=TARGETS,
        target_colors=[0, 3, 5],
    )
    ep.update(over)
    ep["num_objects"] = len(ep["targets"])
    ep["target_colors"] = list(ep["target_colors"])[: ep["num_objects"]]
    if "legs" not in ep:
        ep["legs"] = true_legs(ep["start_position"], ep["targets"])
    return types.SimpleNamespace(**ep)


def tiny_multion_env(render: bool = False, episodes=None, **config) -> MultiONEnv:
    """A MultiONEnv over tiny episodes (default: one `tiny_multion_episode()`)."""
    eps = [tiny_multion_episode()] if episodes is None else episodes
    pool = build_multion_pool(eps)
    return MultiONEnv(pool, MultiONConfig(num_objects=pool.num_objects, render=render, **config))


# The env is an argument (its pool is data): envs of equal shapes and config share one compiled program.
_step = jax.jit(lambda env, state, action: env.step(state, action))
_reset = jax.jit(lambda env, episode: env.reset_to(episode))


def reset(env: MultiONEnv, episode: int = 0):
    """The state at the start of pool episode `episode` (jitted)."""
    return _reset(env, jnp.int32(episode))


def run(env: MultiONEnv, actions, state=None, episode: int = 0):
    """Step `actions` one by one; the states after each."""
    state = _reset(env, jnp.int32(episode)) if state is None else state
    out = []
    for a in actions:
        state = _step(env, state, jnp.int32(a))
        out.append(state)
    return out
