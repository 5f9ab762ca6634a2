"""The object-nav task (paper §3.1.4): reward r^n, one-hot targets, actions, batching, auto-reset."""

from __future__ import annotations

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envkit import tiny_episode
from longhot_mjx.config import load_config
from longhot_mjx.env.config import FORWARD, TURN_LEFT
from longhot_mjx.env.objectnav import (
    CONTAINER_SLOT,
    GOAL_SLOT,
    NUM_TARGET_SLOTS,
    REWARD_TERMS,
    ObjectNavConfig,
    ObjectNavEnv,
    load_objectnav_config,
    object_slots,
)
from longhot_mjx.env.pool import build_pool
from longhot_mjx.env.wrappers import make_batched_env
from longhot_mjx.errors import ConfigError, EpisodeError, LongHotError
from longhot_mjx.scenes.episodes import sample_episodes

# Tiny flat (tests/envkit.py): 8 m x 6 m, partition at x = 4 with a door for y in [2.5, 3.7].
# Episode 0: target 0 stands 2.4 m straight ahead of the start; colours are deliberately not 0, 1, 2.
LINE = dict(
    start_position=[1.0, 1.0],
    start_yaw=0.0,
    targets=[[3.4, 1.0], [1.0, 5.0], [2.0, 4.0]],
    target_colors=[5, 2, 7],
)
TINY = (
    LINE,
    # 1: 0.3 m from the south wall, facing it.
    dict(LINE, start_position=[1.0, 0.3], start_yaw=-np.pi / 2 + 0.3),
    # 2: target 0 is 0.9 m away in the plane but behind the partition (the way round goes through the door).
    dict(LINE, start_position=[3.6, 1.0], targets=[[4.5, 1.0], [1.0, 5.0], [2.0, 4.0]]),
    # 3: target 0 is 0.5 m from the start.
    dict(LINE, start_position=[2.9, 1.0], start_yaw=1.0),
)


class Jitted:
    """An env with its jitted reset_to(episode, target), reset and step (each compiled once per env)."""

    def __init__(self, env: ObjectNavEnv):
        self.env = env
        self.reset_to = jax.jit(lambda ep, t: env.reset_to(ep, target=t))
        self.step = jax.jit(env.step)

    def rollout(self, episode: int, target: int, actions):
        state, out = self.reset_to(episode, target), []
        for a in actions:
            state = self.step(state, jnp.int32(a))
            out.append(state)
        return out


def tiny_pool():
    return build_pool([tiny_episode(episode_id=f"tiny-nav-{i}", **e) for i, e in enumerate(TINY)])


@pytest.fixture(scope="module")
def tiny_nav():
    return Jitted(ObjectNavEnv(tiny_pool(), ObjectNavConfig(render=False)))


@pytest.fixture(scope="module")
def tiny_nav_geodesic_short():
    """Geodesic success and a 3-step limit (two settings, one compile)."""
    cfg = ObjectNavConfig(render=False, success_measure="geodesic", max_steps=3)
    return Jitted(ObjectNavEnv(tiny_pool(), cfg))


def test_walking_at_the_target_earns_d2o_then_r_obj_and_ends(tiny_nav):
    states = tiny_nav.rollout(0, 0, [FORWARD] * 7)
    assert float(states[0].pipeline_state.start_distance) == pytest.approx(2.4, abs=0.05)
    # Planar distance 2.15, 1.9, 1.65, 1.4, 1.15, 0.9: reached (d_th = 1.0) on the sixth step.
    for s in states[:5]:
        assert float(s.metrics["reward/d2o"]) == pytest.approx(0.25, abs=0.02)
        assert float(s.metrics["reward/slack"]) == pytest.approx(-0.01)
        assert float(s.metrics["reward/obj"]) == 0.0 and float(s.done) == 0.0
        total = sum(float(s.metrics[f"reward/{k}"]) for k in REWARD_TERMS)
        assert float(s.reward) == pytest.approx(total, abs=1e-6)
    last = states[5]
    assert float(last.metrics["reward/obj"]) == 3.0 and float(last.done) == 1.0
    assert float(last.reward) == pytest.approx(3.0 + 0.25 - 0.01, abs=0.02)
    assert float(last.metrics["success"]) == 1.0
    assert float(last.metrics["spl"]) == pytest.approx(1.0)  # moved 1.5 m < the 2.4 m reference
    assert float(last.metrics["distance_to_target"]) == pytest.approx(0.9, abs=0.03)
    assert float(last.metrics["path_length"]) == pytest.approx(1.5)
    # A finished world does not move or earn anything more.
    np.testing.assert_array_equal(states[6].pipeline_state.world.pose, last.pipeline_state.world.pose)
    assert float(states[6].reward) == 0.0 and float(states[6].metrics["reward/obj"]) == 0.0


def test_blocked_forward_costs_the_collision_penalty(tiny_nav):
    s = tiny_nav.rollout(1, 1, [FORWARD])[0]
    np.testing.assert_allclose(s.pipeline_state.world.pose[:2], [1.0, 0.3], atol=1e-6)
    assert float(s.metrics["reward/collision"]) == pytest.approx(-0.01)
    assert float(s.metrics["reward/d2o"]) == 0.0
    assert float(s.reward) == pytest.approx(-0.02)


def test_time_limit_ends_without_success(tiny_nav_geodesic_short):
    states = tiny_nav_geodesic_short.rollout(0, 2, [TURN_LEFT] * 3)
    assert [float(s.done) for s in states] == [0.0, 0.0, 1.0]
    assert float(states[-1].metrics["success"]) == 0.0 and float(states[-1].metrics["spl"]) == 0.0


def test_success_measure_through_a_wall(tiny_nav, tiny_nav_geodesic_short):
    for env, reached in ((tiny_nav, True), (tiny_nav_geodesic_short, False)):
        s = env.rollout(2, 0, [TURN_LEFT])[0]
        assert float(s.metrics["distance_to_target"]) > 3.0
        assert float(s.metrics["success"]) == float(reached) and float(s.done) == float(reached)


def test_one_hot_names_the_colour_then_container_then_goal(tiny_nav):
    expected = [5, 2, 7, CONTAINER_SLOT, GOAL_SLOT]
    for obj, slot in enumerate(expected):
        onehot = np.asarray(tiny_nav.reset_to(0, obj).obs["target"])
        assert onehot.shape == (NUM_TARGET_SLOTS,) and onehot.dtype == np.float32
        assert onehot.sum() == 1.0 and int(onehot.argmax()) == slot
    with pytest.raises(LongHotError, match="outside 0..4"):
        tiny_nav.env.reset_to(0, target=5)


def test_drawn_targets_cover_the_objects_and_skip_those_already_reached(tiny_nav):
    env = tiny_nav.env
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 400))
    ep = np.asarray(states.pipeline_state.world.episode)
    obj = np.asarray(states.pipeline_state.target)
    assert set(ep.tolist()) == {0, 1, 2, 3}
    # Episodes 2 and 3 start within d_th (planar) of their target 0: it is never drawn there.
    for e, choices in ((0, {0, 1, 2, 3, 4}), (1, {0, 1, 2, 3, 4}), (2, {1, 2, 3, 4}), (3, {1, 2, 3, 4})):
        assert set(obj[ep == e].tolist()) == choices
    slots = np.asarray(jax.vmap(lambda e: object_slots(env.pool, e))(jnp.asarray(ep)))
    np.testing.assert_array_equal(np.asarray(states.obs["target"]).argmax(-1), slots[np.arange(400), obj])
    np.testing.assert_array_equal(np.asarray(states.done), 0.0)


def test_invalid_actions_are_rejected(tiny_nav):
    env, state = tiny_nav.env, tiny_nav.reset_to(0, 0)
    for bad in (3, 4, -1, 7):  # PICKUP and DROP are not object-nav actions
        with pytest.raises(LongHotError, match="outside the object-nav action set"):
            env.step(state, jnp.int32(bad))
    with pytest.raises(LongHotError, match="shape"):
        env.step(state, jnp.zeros(2, jnp.int32))
    pair = jax.tree.map(lambda a: jnp.stack([a, a]), state)
    with pytest.raises(LongHotError, match="batch indices \\[1\\]"):
        make_batched_env(env, 2).step(pair, jnp.array([0, 3]))
    # Inside jit an invalid action cannot raise: it is a flagged no-op.
    s = tiny_nav.step(state, jnp.int32(3))
    assert bool(s.info["invalid_action"])
    np.testing.assert_array_equal(s.pipeline_state.world.pose, state.pipeline_state.world.pose)


def test_pool_with_repeated_colours_is_refused():
    pool = build_pool([tiny_episode(target_colors=[1, 1, 2])])
    with pytest.raises(EpisodeError, match="repeat"):
        ObjectNavEnv(pool)


def test_yaml_twin_and_overrides():
    assert load_objectnav_config() == ObjectNavConfig()
    cfg = load_objectnav_config(overrides=["reward.obj=2.5", "max_steps=100"])
    assert cfg.reward.obj == 2.5 and cfg.max_steps == 100
    with pytest.raises(ConfigError, match="success_distance"):
        load_objectnav_config(overrides=["success_distance=0"])
    with pytest.raises(ConfigError, match="success_measure"):
        load_config(ObjectNavConfig, None, ["success_measure=euclid"])
    # The transport config's ranges: an int32 step counter, image sizes, finite lengths and rewards.
    for override, name in (
        ("max_steps=0", "max_steps"),
        ("max_steps=100000000000", "max_steps"),
        ("resolution=4096", "resolution"),
        ("max_depth=inf", "max_depth"),
        ("success_distance=nan", "success_distance"),
        ("render=1", "render"),
        ("reward.slack=nan", "reward.slack"),
        ("reward.obj=inf", "reward.obj"),
    ):
        with pytest.raises(ConfigError, match=name):
            load_objectnav_config(overrides=[override])


WORLDS = 16
MAX_STEPS = 4


@pytest.fixture(scope="module")
def apartments():
    """Four default test episodes in different apartments, batched (16 worlds, 16x16 RGB-D)."""
    pool = build_pool(sample_episodes("test", "default", 4, num_objects=4, seed=5))
    env = make_batched_env(ObjectNavEnv(pool, ObjectNavConfig(resolution=16, max_steps=MAX_STEPS)), WORLDS)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def step(state, a):
        return env.step(state, a)

    return pool, jax.jit(env.reset), step


def test_batch_of_apartments_one_trace_and_auto_reset(apartments):
    pool, reset, step = apartments
    s0 = reset(jax.random.PRNGKey(3))
    assert len(set(np.asarray(s0.pipeline_state.world.episode).tolist())) > 1
    assert s0.obs["rgb"].shape == (WORLDS, 16, 16, 3) and s0.obs["rgb"].dtype == jnp.uint8
    assert s0.obs["depth"].shape == (WORLDS, 16, 16, 1)
    assert s0.obs["target"].shape == (WORLDS, NUM_TARGET_SLOTS)
    s = s0
    for i in range(MAX_STEPS):
        s = step(s, jax.random.randint(jax.random.PRNGKey(i), (WORLDS,), 0, 3))
    # Every world ended on its fourth step (no start is within d_th) and was restarted with a fresh draw.
    nav = s.pipeline_state
    np.testing.assert_array_equal(np.asarray(s.done), 1.0)
    np.testing.assert_array_equal(np.asarray(s.info["episode_metrics"]["steps"]), MAX_STEPS)
    np.testing.assert_array_equal(np.asarray(nav.world.step), 0)
    old = s0.pipeline_state
    new_draw = (nav.world.episode != old.world.episode) | (nav.target != old.target)
    assert int(jnp.sum(new_draw)) >= WORLDS // 2
    slots = jax.vmap(lambda e: object_slots(pool, e))(nav.world.episode)
    np.testing.assert_array_equal(
        np.asarray(s.obs["target"]).argmax(-1), np.asarray(slots[jnp.arange(WORLDS), nav.target])
    )
    s = step(s, jnp.zeros(WORLDS, jnp.int32))  # still the one trace
    assert float(jnp.max(s.done)) == 0.0


def test_same_key_same_rollout(apartments):
    _, reset, step = apartments

    def roll(seed):
        s = reset(jax.random.PRNGKey(seed))
        for i in range(6):
            s = step(s, jax.random.randint(jax.random.PRNGKey(100 + i), (WORLDS,), 0, 3))
        return s

    a, b, c = roll(4), roll(4), roll(5)
    chex.assert_trees_all_equal(a.obs, b.obs)
    chex.assert_trees_all_equal(a.pipeline_state, b.pipeline_state)
    chex.assert_trees_all_equal(a.metrics, b.metrics)
    assert not np.array_equal(np.asarray(a.pipeline_state.target), np.asarray(c.pipeline_state.target))


def test_random_steps_stay_finite_and_consistent(apartments):
    _, reset, step = apartments
    steps = 200  # 3,200 rendered world-steps
    s = reset(jax.random.PRNGKey(7))
    actions = np.asarray(jax.random.randint(jax.random.PRNGKey(8), (steps, WORLDS), 0, 3), np.int32)
    dones = reached = 0
    for a in actions:
        s = step(s, jnp.asarray(a))
        m = {k: np.asarray(v) for k, v in s.metrics.items()}
        reward, done = np.asarray(s.reward), np.asarray(s.done)
        assert np.isfinite(reward).all() and np.isfinite(np.asarray(s.obs["depth"])).all()
        assert all(np.isfinite(v).all() for v in m.values())
        np.testing.assert_allclose(reward, sum(m[f"reward/{k}"] for k in REWARD_TERMS), atol=1e-5)
        # The geodesic distance changes by at most about one forward step: next to an inflated obstacle the
        # bilinear stencil reaches cells of the pool's extended field, measured up to 0.304 for 0.25 m.
        assert np.abs(m["reward/d2o"]).max() <= 0.33
        assert (m["spl"] <= m["success"] + 1e-6).all() and (m["spl"] >= 0).all()
        assert (done[m["reward/obj"] > 0] == 1.0).all()  # reaching ends the episode
        dones += int(done.sum())
        reached += int((m["reward/obj"] > 0).sum())
    assert dones >= steps // MAX_STEPS * WORLDS - reached  # every world ended and was reset each time
