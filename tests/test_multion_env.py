"""m-ON rules, rewards and metrics on hand-made tiny-flat episodes (docs/task.md §9.3-9.4), invariants
under random play on sampled episodes, the targets in the images and on the oracle map."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from longhot_mjx.env.collision import disc_box_distance
from longhot_mjx.env.config import FORWARD, TURN_LEFT, TURN_RIGHT
from longhot_mjx.env.multion import (
    FOUND,
    MULTION_ACTION_NAMES,
    MultiONConfig,
    MultiONEnv,
    MultiONRewardConfig,
    load_multion_config,
    multion_render_scene,
)
from longhot_mjx.env.multion_pool import build_multion_pool
from longhot_mjx.env.wrappers import make_batched_env
from longhot_mjx.errors import ConfigError, EpisodeError, LongHotError
from longhot_mjx.scenes.floorplan import AGENT_RADIUS
from longhot_mjx.scenes.multion_episodes import sample_multion_episodes
from multion_kit import reset, run, tiny_multion_env, tiny_multion_episode

F, L, R = FORWARD, TURN_LEFT, TURN_RIGHT
#: From the start (1, 1) facing +x: 3 FORWARDs bring target 0 (3, 1) to 1.25 m; then face +y and walk
#: 6 steps to (1.75, 2.5), 1.25 m from target 1 (1, 3.5).
TO_FIRST = [F, F, F]
TO_SECOND = [L, L, L, F, F, F, F, F, F]
#: One config for the rule tests, so that envs of equal pool shapes share their compiled step.
RULES = dict(reward=MultiONRewardConfig(false_found=-2.5), max_steps=len(TO_FIRST) + len(TO_SECOND) + 6)


def rules_env(**episode):
    return tiny_multion_env(episodes=[tiny_multion_episode(**episode)], **RULES)


@pytest.fixture(scope="module")
def env():
    return rules_env()


def test_config_yaml_matches_defaults_and_bad_values_raise():
    assert load_multion_config() == MultiONConfig()
    assert MULTION_ACTION_NAMES[:3] == ("FORWARD", "TURN_LEFT", "TURN_RIGHT") and (F, L, R, FOUND) == (
        0,
        1,
        2,
        3,
    )
    with pytest.raises(ConfigError, match="success_measure"):
        load_multion_config(overrides=["success_measure=manhattan"])
    with pytest.raises(ConfigError, match="num_objects"):
        load_multion_config(overrides=["num_objects=9"])
    with pytest.raises(ConfigError, match="reward.slak"):
        load_multion_config(overrides=["reward.slak=1"])


def test_found_at_the_current_target_advances_to_the_next(env):
    states = run(env, [*TO_FIRST, FOUND])
    s = states[-1]
    assert int(s.pipeline_state.current) == 1 and not bool(s.done)
    assert float(s.metrics["reward/found"]) == 3.0 and float(s.metrics["reward/success"]) == 0.0
    # The observation names the next target by colour (target 1 is colour 3).
    assert np.argmax(np.asarray(s.obs["target"])) == 3 and float(s.obs["target"].sum()) == 1.0
    assert float(s.metrics["progress"]) == pytest.approx(1 / 3)
    # Each FORWARD earns its 0.25 m of geodesic decrease plus the slack; a FOUND does not move.
    for st in states[:3]:
        assert float(st.reward) == pytest.approx(0.24, abs=2e-3)
    assert float(s.metrics["reward/distance"]) == 0.0


def test_found_elsewhere_ends_the_episode(env):
    s = run(env, [FOUND])[-1]
    assert bool(s.done) and bool(s.pipeline_state.false_found) and int(s.pipeline_state.current) == 0
    assert float(s.metrics["reward/false_found"]) == -2.5 and float(s.metrics["progress"]) == 0.0
    # The world is frozen after the end: nothing moves, nothing is earned.
    after = run(env, [F, FOUND], state=s)
    for t in after:
        assert float(t.reward) == 0.0
        np.testing.assert_array_equal(t.pipeline_state.world.pose, s.pipeline_state.world.pose)
        assert int(t.pipeline_state.world.step) == 1


def test_order_is_enforced():
    # Target 1 stands 1 m ahead of the start, target 0 in the other room: a FOUND beside target 1 is a
    # false FOUND while target 0 is current; the same spot finds it when it comes first.
    later = rules_env(targets=[[6.5, 2.0], [2.0, 1.0]], target_colors=[0, 1])
    s = run(later, [FOUND])[-1]
    assert bool(s.done) and bool(s.pipeline_state.false_found) and float(s.metrics["progress"]) == 0.0
    first = rules_env(targets=[[2.0, 1.0], [6.5, 2.0]], target_colors=[0, 1])
    s = run(first, [FOUND])[-1]
    assert not bool(s.done) and int(s.pipeline_state.current) == 1


def test_last_find_succeeds_and_metrics_by_hand():
    # m = 1, target 2 m ahead: 3 FORWARDs (0.75 m) and FOUND. With the true leg (2.0 m) the path is shorter
    # than the reference (the success distance lets the agent stop short): SPL = PPL = 1.
    one = rules_env(targets=[[3.0, 1.0]])
    s = run(one, [*TO_FIRST, FOUND])[-1]
    assert bool(s.done) and not bool(s.pipeline_state.false_found)
    assert {k: float(s.metrics[k]) for k in ("success", "progress", "spl", "ppl")} == {
        "success": 1.0,
        "progress": 1.0,
        "spl": 1.0,
        "ppl": 1.0,
    }
    assert float(s.metrics["reward/success"]) == 3.0 and float(s.metrics["reward/found"]) == 0.0
    # A reference of 0.5 m against a path of 0.75 m: SPL = PPL = 0.5 / 0.75.
    short = rules_env(targets=[[3.0, 1.0]], legs=[0.5])
    s = run(short, [*TO_FIRST, FOUND])[-1]
    assert float(s.metrics["g_pl"]) == pytest.approx(0.75)
    assert float(s.metrics["spl"]) == pytest.approx(0.5 / 0.75, abs=1e-6)
    assert float(s.metrics["ppl"]) == pytest.approx(0.5 / 0.75, abs=1e-6)


def test_progress_and_ppl_of_two_finds_of_three():
    # Legs set by hand: the reference to the second target is 1.0 + 0.5 m; the agent has walked 0.75 + 1.5 m
    # when it finds it, then walks on until the time limit: PPL keeps the path at the second find.
    env = rules_env(legs=[1.0, 0.5, 4.0])
    states = run(env, [*TO_FIRST, FOUND, *TO_SECOND, FOUND, R, F, F, F])
    at_second = states[len(TO_FIRST) + len(TO_SECOND) + 1]
    assert int(at_second.pipeline_state.current) == 2 and float(at_second.metrics["g_pl"]) == pytest.approx(
        2.25
    )
    end = states[-1]
    assert bool(end.done) and not bool(end.pipeline_state.false_found)  # the time limit ended it
    assert float(end.metrics["g_pl"]) > 2.25
    assert float(end.metrics["progress"]) == pytest.approx(2 / 3)
    assert float(end.metrics["ppl"]) == pytest.approx(2 / 3 * 1.5 / 2.25, abs=1e-6)
    assert float(end.metrics["spl"]) == 0.0 and float(end.metrics["success"]) == 0.0


def test_planar_measure_and_bad_input():
    # The planar measure finds target 0 from 1.5 m exactly (2 FORWARDs); the geodesic one reads the field
    # there a hair above 1.5 m by interpolation, so it refuses, and the episode ends.
    planar = tiny_multion_env(success_measure="planar", **RULES)
    assert int(run(planar, [F, F, FOUND])[-1].pipeline_state.current) == 1
    env = rules_env()
    assert bool(run(env, [F, F, FOUND])[-1].pipeline_state.false_found)
    with pytest.raises(LongHotError, match="outside the m-ON action set"):
        env.step(reset(env), jnp.int32(4))
    pool = build_multion_pool([tiny_multion_episode()])
    with pytest.raises(EpisodeError, match="num_objects=2"):
        MultiONEnv(pool, MultiONConfig(num_objects=2))
    with pytest.raises(EpisodeError, match="one number of targets"):
        build_multion_pool([tiny_multion_episode(), tiny_multion_episode(targets=[[3.0, 1.0]])])


def test_targets_are_drawn_and_on_the_oracle_map():
    env = tiny_multion_env(render=True, resolution=16, oracle_map="occ_obj", map_size=32, map_extent=16.0)
    s = env.reset_to(0)
    scene = multion_render_scene(env.pool, s.pipeline_state.world)
    assert np.asarray(scene.cyl_visible).tolist() == [True] * 3 + [False] * 7  # no container, no goal
    np.testing.assert_allclose(scene.cyl_rgb[:3], env.pool.target_rgb[0])
    # Target 0 (red) stands 2 m ahead: the centre column of the image shows it.
    rgb = np.asarray(s.obs["rgb"], float)
    centre = rgb[8:10, 7:9]
    assert np.all(centre[..., 0] > 2 * centre[..., 1]), centre
    # Object classes 1 + palette colour (0, 3, 5), nothing else.
    assert set(np.unique(np.asarray(s.obs["map"][..., 1])).tolist()) == {0, 1, 4, 6}
    assert s.obs["map"].dtype == jnp.uint8 and s.obs["depth"].shape == (16, 16, 1)


@pytest.fixture(scope="module")
def sampled_pool():
    return build_multion_pool(sample_multion_episodes("val", 4, 3, seed=1))


def test_invariants_under_random_play(sampled_pool):
    worlds, steps = 32, 250
    env = make_batched_env(MultiONEnv(sampled_pool, MultiONConfig(render=False, max_steps=200)), worlds)
    pool = sampled_pool

    def body(state, key):
        a = jax.random.choice(key, 4, (worlds,), p=jnp.array([0.55, 0.2, 0.2, 0.05]))
        nxt = env.step(state, a)
        s, w = nxt.pipeline_state, nxt.pipeline_state.world
        ep = w.episode
        clear = jax.vmap(
            lambda p, e: jnp.min(
                disc_box_distance(p, pool.box_min[e], pool.box_max[e])
                + jnp.where(pool.box_valid[e], 0.0, 1e9)
            )
        )(w.pose[:, :2], ep)
        m = nxt.info["episode_metrics"]
        ok = (
            (m["progress"] * 3 == m["found"])
            & (m["spl"] <= m["ppl"] + 1e-6)
            & (m["ppl"] <= 1.0 + 1e-6)
            & (m["spl"] >= 0.0)
            & ((m["success"] == 1.0) == (m["found"] == 3.0))
            & jnp.isfinite(nxt.reward)
            & (
                jnp.abs(
                    nxt.reward
                    - sum(
                        nxt.metrics[f"reward/{t}"]
                        for t in ("success", "found", "distance", "false_found", "slack")
                    )
                )
                < 1e-5
            )
        )
        ended = nxt.info["episode_done"]
        return nxt, (clear, ok, ended, m["found"] * ended, m["false_found"] * ended, s.current)

    run_scan = jax.jit(lambda s, keys: jax.lax.scan(body, s, keys))
    state = env.reset(jax.random.PRNGKey(0))
    _, (clear, ok, ended, found, false_found, current) = run_scan(
        state, jax.random.split(jax.random.PRNGKey(1), steps)
    )
    assert float(jnp.min(clear)) >= AGENT_RADIUS - 1e-4, "the agent overlapped an obstacle"
    assert bool(jnp.all(ok))
    assert int(jnp.min(current)) >= 0 and int(jnp.max(current)) <= 3
    assert int(jnp.sum(ended)) >= worlds  # episodes ended (false FOUNDs, the time limit) and were reset
    assert int(jnp.sum(false_found)) >= 1  # random FOUNDs end episodes early
