"""The host-side gymnasium env: API conformance, the same rules as `TransportEnv`, renderer parity.

Two hand-made episodes on the tiny flat, K = 2 targets in palette colours 5 and 2 (so a target drawn in
its index's slot instead of its colour's would show): episode 0 starts at (1, 1) beside both targets,
episode 1 at (1, 4.5) with nothing within the pickup radius. Run with ``-s`` to see the parity figures.
"""

from __future__ import annotations

import dataclasses
import time
import warnings

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from envkit import tiny_episode
from longhot_mjx.env.config import DROP, FORWARD, PICKUP, TURN_LEFT, TURN_RIGHT, EnvConfig
from longhot_mjx.env.pool import build_pool
from longhot_mjx.env.rules import DELIVERED, HELD, IN_SCENE
from longhot_mjx.env.transport import TransportEnv
from longhot_mjx.errors import LongHotError
from longhot_mjx.host_env import RENDER_GAP, HostTransportEnv, object_slots
from longhot_mjx.scenes import mjcf, objects

F, L, R, P, D = FORWARD, TURN_LEFT, TURN_RIGHT, PICKUP, DROP
COLORS = [5, 2]
#: Episode 0: bump into the south wall, pick both targets, walk through the door to the goal, deliver.
SCRIPT = (
    [R, R, R, F, F, F, F, L, L, L, P, F, L, L, L, F, F, F, F, P, R, R, R]
    + [L] * 3
    + [F] * 7
    + [R] * 3
    + [F] * 22
    + [R] * 3
    + [F] * 2
    + [D]
)
CFG = EnvConfig(num_objects=2, max_steps=200)
DEPTH_TOL = 0.02
MIN_AGREE = 0.98


def _episodes():
    common = dict(targets=[[2.0, 1.0], [2.0, 2.0]], target_colors=COLORS, reference_order=[0, 1])
    return [
        tiny_episode(episode_id="tiny-host-0", **common),
        tiny_episode(episode_id="tiny-host-1", start_position=[1.0, 4.5], **common),
    ]


@pytest.fixture(scope="module")
def pool():
    return build_pool(_episodes())


@pytest.fixture(scope="module")
def host_env(pool):
    env = HostTransportEnv(pool, CFG, render_mode="rgb_array")
    yield env
    env.close()


def test_check_env_passes_through_gymnasium_make(pool):
    env_id = "LongHotTest/HostTransport-v0"
    gym.register(env_id, entry_point=HostTransportEnv, kwargs={"episodes": pool, "config": CFG})
    try:
        env = gym.make(env_id, render_mode="rgb_array")
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            # The spec lets the checker also test reset determinism, other render modes and close().
            check_env(env.unwrapped)
        env.close()
    finally:
        gym.registry.pop(env_id)
    messages = [str(w.message) for w in caught]
    assert not messages, messages


def test_spaces_match_the_transport_env(pool):
    for cfg in (CFG, dataclasses.replace(CFG, render=False, oracle_map="occ_obj", map_size=32)):
        env = HostTransportEnv(pool, cfg)
        sizes = TransportEnv(pool, cfg).observation_size
        assert set(env.observation_space.spaces) == set(sizes)
        for key, space in env.observation_space.spaces.items():
            assert space.shape == sizes[key], key
        assert env.action_space == gym.spaces.Discrete(5)
    assert env.observation_space["map"].shape == (32, 32, 2)


def _world_arrays(world):
    return {f.name: np.asarray(getattr(world, f.name)) for f in dataclasses.fields(world)}


def test_scripted_episode_matches_driving_transport_env_directly(pool, host_env):
    core = TransportEnv(pool, dataclasses.replace(CFG, render=False))
    step = jax.jit(core.step)
    state = jax.jit(core.reset_to)(0)
    obs, info = host_env.reset(options={"episode": 0})
    assert info["episode_id"] == "tiny-host-0" and info["step"] == 0
    for key in ("odometry", "hand", "goal_state", "prev_action"):
        np.testing.assert_array_equal(obs[key], np.asarray(state.obs[key]))
    collisions = 0
    for i, a in enumerate(SCRIPT):
        state = step(state, jnp.int32(a))
        obs, reward, terminated, truncated, info = host_env.step(a)
        want, got = _world_arrays(state.pipeline_state), _world_arrays(host_env.world)
        for name in want:
            np.testing.assert_array_equal(got[name], want[name], err_msg=f"step {i}: {name}")
        assert reward == float(state.reward), i
        assert terminated == bool(state.done) and not truncated, i
        for key, value in state.metrics.items():
            assert info[key] == float(value), (i, key)
        for key in ("odometry", "hand", "goal_state", "prev_action"):
            np.testing.assert_array_equal(obs[key], np.asarray(state.obs[key]), err_msg=f"step {i}: {key}")
        assert obs["rgb"].shape == (64, 64, 3) and obs["depth"].shape == (64, 64, 1)
        collisions += info["collided"]
        if i == 21:  # both targets in hand: hidden from the picture and the obs
            assert np.all(host_env.world.target_status == HELD) and obs["hand"].tolist() == [1, 1, 0]
    assert collisions >= 1
    assert terminated and info["success"] == 1.0 and info["progress"] == 1.0
    assert info["reward/success"] == 3.0 and info["reward/goal"] == 6.0
    assert np.all(host_env.world.target_status == DELIVERED)
    assert host_env.path.shape == (len(SCRIPT) + 1, 2)
    with pytest.raises(LongHotError, match="has ended"):
        host_env.step(F)


def test_time_limit_truncates_and_early_termination_terminates(pool):
    env = HostTransportEnv(pool, dataclasses.replace(CFG, max_steps=3, early_termination=True, render=False))
    env.reset(options={"episode": 0})
    flags = [env.step(a)[2:4] for a in (L, L, L)]
    assert flags == [(False, False), (False, False), (False, True)]
    # Episode 1 starts with nothing within the pickup radius: PICKUP ends it (terminated, not truncated).
    env.reset(options={"episode": "tiny-host-1"})
    _, reward, terminated, truncated, info = env.step(P)
    assert terminated and not truncated and info["success"] == 0.0 and info["step"] == 1
    # ... while a PICKUP in range does not.
    env.reset(options={"episode": 0})
    assert env.step(P)[2:4] == (False, False)


def test_seeded_resets_are_deterministic_and_cover_the_pool(host_env):
    a = [host_env.reset(seed=s)[1]["episode"] for s in range(12)]
    b = [host_env.reset(seed=s)[1]["episode"] for s in range(12)]
    assert a == b and set(a) == {0, 1}


@pytest.mark.parametrize("action", [5, -1, 1.0, True, np.array([1]), "1", None])
def test_invalid_actions_raise(host_env, action):
    host_env.reset(seed=0)
    with pytest.raises(LongHotError, match="action"):
        host_env.step(action)


def test_bad_arguments_raise(pool, host_env):
    for options, match in (
        ({"episode": 2}, "outside"),
        ({"episode": "nope"}, "no episode"),
        ({"ep": 0}, "unknown"),
    ):
        with pytest.raises(LongHotError, match=match):
            host_env.reset(options=options)
    with pytest.raises(LongHotError, match="renderer"):
        HostTransportEnv(pool, CFG, renderer="opengl")
    with pytest.raises(LongHotError, match="render_mode"):
        HostTransportEnv(pool, CFG, render_mode="human")
    with pytest.raises(LongHotError, match="num_objects"):
        HostTransportEnv(pool, dataclasses.replace(CFG, num_objects=3))
    with pytest.raises(LongHotError, match="reset"):
        HostTransportEnv(pool, CFG).step(F)
    with pytest.raises(LongHotError, match="render_mode"):
        env = HostTransportEnv(pool, CFG)
        env.reset(seed=0)
        env.render()


def test_object_slots_follow_the_palette():
    status = np.array([IN_SCENE, HELD, DELIVERED])
    pos, vis = object_slots(
        np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]),
        status,
        np.array([6, 0, 3]),
        np.array([7.0, 8.0]),
        True,
        np.array([9.0, 1.0]),
    )
    assert pos.shape == (mjcf.N_OBJECTS, 2) and vis.shape == (mjcf.N_OBJECTS,)
    np.testing.assert_array_equal(pos[6], [1.0, 2.0])
    np.testing.assert_array_equal(pos[0], [3.0, 4.0])
    assert vis.tolist() == [False] * 6 + [True] + [False] * 2 + [True]  # container held, goal shown
    np.testing.assert_array_equal(pos[mjcf.GOAL_SLOT], [9.0, 1.0])
    with pytest.raises(LongHotError, match="distinct"):
        object_slots(np.zeros((2, 2)), np.zeros(2), np.array([1, 1]), np.zeros(2), False, np.zeros(2))


def _purple_pixels(rgb: np.ndarray) -> int:
    """Pixels whose chromaticity is that of palette colour 5 (target 0), whatever the shading."""
    want = objects.TARGET_RGB[COLORS[0]] / objects.TARGET_RGB[COLORS[0]].sum()
    x = rgb.astype(np.float64)
    chroma = x / np.maximum(x.sum(-1, keepdims=True), 1.0)
    return int(np.sum((np.abs(chroma - want).max(-1) < 0.03) & (x.sum(-1) > 60)))


def test_host_and_jax_rgbd_agree_on_the_same_states(pool, host_env):
    jax_env = HostTransportEnv(pool, CFG, renderer="jax")
    rng = np.random.default_rng(0)
    runs = [(0, SCRIPT[:24]), (1, rng.integers(0, 3, 25).tolist()), (0, rng.integers(0, 5, 25).tolist())]
    depth_ok = n_pix = 0
    rgb_abs = 0.0
    worst = 1.0
    purple_frames = 0
    times = []  # (host, jax) seconds per step
    for ep, actions in runs:
        frames = [(host_env.reset(options={"episode": ep})[0], jax_env.reset(options={"episode": ep})[0])]
        for a in actions:
            t0 = time.perf_counter()
            h = host_env.step(a)
            t1 = time.perf_counter()
            j = jax_env.step(a)
            times.append((t1 - t0, time.perf_counter() - t1))
            np.testing.assert_array_equal(host_env.world.pose, jax_env.world.pose)
            frames.append((h[0], j[0]))
            if h[2] or h[3]:
                break
        for ho, jo in frames:
            ok = np.abs(ho["depth"] - jo["depth"]) <= DEPTH_TOL
            depth_ok, n_pix = depth_ok + int(ok.sum()), n_pix + ok.size
            worst = min(worst, float(ok.mean()))
            rgb_abs += float(np.abs(ho["rgb"].astype(np.float64) - jo["rgb"]).mean()) * ok.size
            hp, jp = _purple_pixels(ho["rgb"]), _purple_pixels(jo["rgb"])
            purple_frames += hp > 20
            assert abs(hp - jp) <= max(4, 0.1 * hp), (hp, jp)
    frac, rgb_mae = depth_ok / n_pix, rgb_abs / n_pix
    t_host, t_jax = np.median(times[1:], axis=0)  # the first step compiles
    print(
        f"\nhost vs jax RGB-D over {n_pix // 64**2} frames: depth within {DEPTH_TOL} m {100 * frac:.3f}%, "
        f"worst frame {100 * worst:.2f}%, mean |RGB| {rgb_mae:.3f}/255, {purple_frames} frames show "
        f"target 0; median step {1e3 * t_host:.1f} ms (host) / {1e3 * t_jax:.1f} ms (jax)"
    )
    assert frac >= MIN_AGREE and worst >= 0.95
    assert rgb_mae < 2.0
    assert purple_frames >= 5


def test_render_is_the_view_beside_the_map(host_env):
    obs, _ = host_env.reset(options={"episode": 0})
    for a in (F, L, F, F):
        obs, *_ = host_env.step(a)
    pic = host_env.render()
    top = host_env.topdown()
    h, w = top.shape[:2]
    s = max(1, h // 64)
    assert pic.dtype == np.uint8 and pic.shape == (max(h, 64 * s), 64 * s + RENDER_GAP + w, 3)
    np.testing.assert_array_equal(pic[: 64 * s : s, : 64 * s : s], obs["rgb"])
    np.testing.assert_array_equal(pic[:h, 64 * s + RENDER_GAP :], top)
    # The agent's path is drawn: the map differs from the one at the reset.
    host_env.reset(options={"episode": 0})
    assert np.any(host_env.topdown() != top)
    # close() releases the renderer (twice is fine); the next step makes a new one.
    host_env.close()
    host_env.close()
    obs2, *_ = host_env.step(F)
    assert obs2["rgb"].shape == (64, 64, 3)
