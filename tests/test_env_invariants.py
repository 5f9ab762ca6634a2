"""Invariants under random actions (>= 1e5 steps), no retracing, MJX/analytic collision parity."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from longhot_mjx.env.collision import analytic_collides
from longhot_mjx.env.config import EnvConfig
from longhot_mjx.env.invariants import invariants
from longhot_mjx.env.pool import build_pool
from longhot_mjx.env.rules import DELIVERED
from longhot_mjx.env.transport import TransportEnv
from longhot_mjx.env.wrappers import make_batched_env
from longhot_mjx.scenes.episodes import sample_episodes
from longhot_mjx.scenes.floorplan import AGENT_RADIUS


@pytest.fixture(scope="module")
def pool():
    eps = sample_episodes("test", "default", 6, num_objects=4, seed=3)
    return build_pool(eps)


def test_invariants_under_random_actions(pool):
    worlds, steps = 256, 400  # 102,400 env steps
    cfg = EnvConfig(num_objects=4, render=False, max_steps=300, oracle_map="occ_obj", map_size=16)
    env = make_batched_env(TransportEnv(pool, cfg), worlds, auto_reset=True)

    def body(state, key):
        # Bias towards PICKUP/DROP so that the hand and delivery rules are exercised often.
        a = jax.random.choice(key, 5, (worlds,), p=jnp.array([0.4, 0.15, 0.15, 0.15, 0.15]))
        nxt = env.step(state, a)
        inv = invariants(pool, nxt)
        delivered = jnp.sum(nxt.pipeline_state.target_status == DELIVERED)
        return nxt, (
            inv["clearance"],
            inv["one_place"],
            inv["observed"],
            inv["capacity"],
            inv["finite"],
            jnp.sum(nxt.done),
            delivered,
        )

    run = jax.jit(lambda s, keys: jax.lax.scan(body, s, keys))
    state = env.reset(jax.random.PRNGKey(0))
    _, (clear, one_place, hand_ok, cap_ok, finite, dones, delivered) = run(
        state, jax.random.split(jax.random.PRNGKey(1), steps)
    )
    assert float(jnp.min(clear)) >= AGENT_RADIUS - 1e-4, "the agent overlapped an obstacle"
    assert (
        bool(jnp.all(one_place))
        and bool(jnp.all(hand_ok))
        and bool(jnp.all(cap_ok))
        and bool(jnp.all(finite))
    )
    assert int(jnp.sum(dones)) >= worlds  # every world hit the time limit once and was auto-reset
    assert int(jnp.max(delivered)) >= 1  # random play delivers now and then near the goal


def test_one_compiled_step_serves_every_scene(pool):
    cfg = EnvConfig(num_objects=4, render=True, resolution=16)
    env = TransportEnv(pool, cfg)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(state, a):
        return env.step(state, a)

    reset = jax.jit(env.reset_to)
    for ep in range(pool.size):  # different apartments, one trace
        s = step(reset(ep), jnp.int32(0))
    assert s.obs["rgb"].shape == (16, 16, 3)


def test_mjx_collision_matches_analytic(pool):
    from longhot_mjx.env.mjx_collision import make_mjx_collides

    mjx_collides = make_mjx_collides(pool.slots)
    rng = np.random.default_rng(0)
    ep = 1
    lo = np.asarray(pool.box_min[ep][pool.box_valid[ep]]).min(0)[:2]
    hi = np.asarray(pool.box_max[ep][pool.box_valid[ep]]).max(0)[:2]
    pts = jnp.asarray(rng.uniform(lo, hi, (3000, 2)), jnp.float32)
    a = jax.jit(
        jax.vmap(lambda p: analytic_collides(p, pool.box_min[ep], pool.box_max[ep], pool.box_valid[ep]))
    )(pts)
    b = jax.jit(jax.vmap(lambda p: mjx_collides(pool, jnp.int32(ep), p)))(pts)
    assert 0.05 < float(jnp.mean(a)) < 0.95
    assert int(jnp.sum(a != b)) == 0


def test_same_key_same_rollout(pool):
    cfg = EnvConfig(num_objects=4, render=True, resolution=16)
    env = make_batched_env(TransportEnv(pool, cfg), 8)

    reset, step = jax.jit(env.reset), jax.jit(env.step)

    def roll(seed):
        s = reset(jax.random.PRNGKey(seed))
        for i in range(5):
            s = step(s, jax.random.randint(jax.random.PRNGKey(i), (8,), 0, 5))
        return s

    a, b = roll(4), roll(4)
    chex.assert_trees_all_equal(a.obs, b.obs)
    chex.assert_trees_all_equal(a.pipeline_state, b.pipeline_state)
