"""Hand-made episodes on the tiny two-room flat, for the environment tests."""

from __future__ import annotations

import os
import types

import jax.numpy as jnp

from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.pool import build_pool
from longhot_mjx.env.transport import TransportEnv


def training_subprocess_env(devices: int | None = None) -> dict[str, str]:
    """Environment for a subprocess that trains a tiny config on CPU JAX (`devices` forced host devices if
    given). Such runs spend most of their time compiling, so LLVM's optimisations are off in them
    (``--xla_backend_optimization_level=0``: the same checks pass, sooner); the caller's XLA_FLAGS come
    first."""
    flags = [os.environ.get("XLA_FLAGS", "")]
    if devices is not None:
        flags.append(f"--xla_force_host_platform_device_count={devices}")
    flags.append("--xla_backend_optimization_level=0")
    return dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS=" ".join(f for f in flags if f))


# The tiny flat: 8 m x 6 m, a partition at x = 4 with a door for y in [2.5, 3.7], a table at
# [5.5, 6.7] x [4.2, 5.2].


def tiny_episode(**over):
    """An episode on the tiny flat (override any field)."""
    ep = dict(
        episode_id="tiny-test-0",
        scene_id="tiny-00000",
        scene_family="tiny",
        scene_seed=0,
        num_objects=3,
        start_position=[1.0, 1.0],
        start_yaw=0.0,
        goal=[6.5, 1.5],
        targets=[[2.0, 1.0], [2.0, 2.0], [1.0, 5.0]],
        target_colors=[0, 1, 2],
        container=[3.0, 5.0],
        g_ref=20.0,
        reference_order=[0, 1, 2],
        g_ref_r=15.0,
    )
    ep.update(over)
    ep["num_objects"] = len(ep["targets"])
    return types.SimpleNamespace(**ep)


def tiny_env(render: bool = False, **config) -> TransportEnv:
    """A TransportEnv over one tiny episode (episode fields via `episode=dict(...)`)."""
    ep = tiny_episode(**config.pop("episode", {}))
    pool = build_pool([ep])
    cfg = EnvConfig(num_objects=ep.num_objects, render=render, **config)
    return TransportEnv(pool, cfg)


def run_actions(env: TransportEnv, actions, state=None):
    """Step `actions` one by one (one jitted step per env); return the list of states after each."""
    import jax

    if not hasattr(env, "_test_step"):
        env._test_step = jax.jit(env.step)
        env._test_reset = jax.jit(env.reset_to)
    state = env._test_reset(0) if state is None else state
    out = []
    for a in actions:
        state = env._test_step(state, jnp.int32(a))
        out.append(state)
    return out
