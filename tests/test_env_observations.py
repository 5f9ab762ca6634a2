"""Observation contents: the OracleMap crops (heading-up, agent-centred), odometry, and bad-input errors."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envkit import run_actions, tiny_env, tiny_episode
from longhot_mjx.env.config import PICKUP, TURN_LEFT, EnvConfig
from longhot_mjx.env.observations import MAP_CONTAINER, MAP_FREE, MAP_GOAL, MAP_OBSTACLE, MAP_OUTSIDE
from longhot_mjx.env.pool import build_pool
from longhot_mjx.env.transport import TransportEnv
from longhot_mjx.env.wrappers import VmapWrapper
from longhot_mjx.errors import EpisodeError, LongHotError

S, EXTENT = 20, 10.0  # 0.5 m map cells


def cell(forward: float, left: float) -> tuple[int, int]:
    """Map (row, col) of the cell whose centre is `forward` m ahead and `left` m to the left of the agent.

    Cell centres sit at odd multiples of 0.25 m (0.5 m cells, the agent at a cell corner).
    """
    cs = EXTENT / S
    return int(S / 2 - forward / cs), int(S / 2 - left / cs)


def test_oracle_map_is_agent_centred_and_heading_up():
    # Agent at (1.75, 3.25) facing east (+x) in the west room; the partition is at x = 4 (wall x in
    # [3.95, 4.05]) with a door for y in [2.5, 3.7].
    env = tiny_env(
        oracle_map="occ_obj",
        map_size=S,
        map_extent=EXTENT,
        episode=dict(start_position=[1.75, 3.25], start_yaw=0.0, container=[2.5, 4.0], goal=[6.5, 1.5]),
    )
    m = np.asarray(env.reset_to(0).obs["map"])
    assert m.shape == (S, S, 2) and m.dtype == np.uint8
    assert m[cell(0.25, 0.25)][0] == MAP_FREE  # (2.0, 3.5), next to the agent
    assert m[cell(2.25, -1.25)][0] == MAP_OBSTACLE  # (4.0, 2.0): inside the partition, south of the door
    assert m[cell(2.25, -0.25)][0] == MAP_FREE  # (4.0, 3.0): in the doorway
    assert m[cell(-4.75, 0.25)][0] == MAP_OUTSIDE  # (-3.0, 3.5): outside the flat
    # The container is 0.75 m ahead and 0.75 m to the left; the goal 4.75 m ahead and 1.75 m to the right.
    assert m[cell(0.75, 0.75)][1] == MAP_CONTAINER
    assert m[cell(4.75, -1.75)][1] == MAP_GOAL
    assert (m[..., 1] == MAP_CONTAINER).sum() == 1
    # Turn left 90 degrees (north): the container is now 0.75 m ahead and 0.75 m to the right.
    s = run_actions(env, [TURN_LEFT] * 3)[-1]
    m2 = np.asarray(s.obs["map"])
    assert m2[cell(0.75, -0.75)][1] == MAP_CONTAINER
    assert m2[cell(-1.25, -2.25)][0] == MAP_OBSTACLE  # the partition at (4.0, 2.0): behind, to the right


def test_occ_map_has_one_channel_and_picked_objects_leave_the_object_map():
    env = tiny_env(oracle_map="occ", map_size=S, map_extent=EXTENT)
    assert env.reset_to(0).obs["map"].shape == (S, S, 1)
    env2 = tiny_env(
        oracle_map="occ_obj",
        map_size=S,
        map_extent=EXTENT,
        episode=dict(start_position=[2.0, 1.2], targets=[[2.5, 1.2], [2.0, 2.5], [1.0, 5.0]]),
    )
    before = np.asarray(env2.reset_to(0).obs["map"])[..., 1]
    after = np.asarray(run_actions(env2, [PICKUP])[0].obs["map"])[..., 1]
    assert (before == 1).any() and not (after == 1).any()  # target 0 (class 1) was picked


def test_odometry_is_in_the_start_frame():
    env = tiny_env(episode=dict(start_position=[2.0, 3.0], start_yaw=np.pi / 2))
    s = run_actions(env, [0, 0, TURN_LEFT])[-1]  # 0.5 m north = 0.5 m forward in the start frame
    np.testing.assert_allclose(s.obs["odometry"], [0.5, 0.0, np.deg2rad(30)], atol=1e-5)


def test_bad_batches_and_pools_are_rejected():
    env = tiny_env()
    venv = VmapWrapper(env, batch_size=4)
    state = venv.reset(jax.random.PRNGKey(0))
    with pytest.raises(LongHotError, match=r"shape \(4,\)"):
        venv.step(state, jnp.zeros(3, jnp.int32))
    with pytest.raises(LongHotError, match="action set"):
        venv.step(state, jnp.array([0, 1, 9, 2], jnp.int32))
    with pytest.raises(LongHotError, match="keys"):
        VmapWrapper(env).reset(jax.random.PRNGKey(0))
    with pytest.raises(EpisodeError, match="one number of targets"):
        build_pool(
            [tiny_episode(), tiny_episode(targets=[[2.0, 1.0]], target_colors=[0], reference_order=[0])]
        )
    with pytest.raises(LongHotError, match="num_objects"):
        TransportEnv(env.pool, EnvConfig(num_objects=2, render=False))


def test_oracle_map_does_not_depend_on_the_pools_other_episodes():
    # The tiny flat (8 m x 6 m) alone, and pooled with a standard apartment whose larger grid pads the
    # tiny one: beyond the tiny flat's own grid the map must read "outside" in both.
    from longhot_mjx.scenes.episodes import sample_episodes

    big = sample_episodes("test", "default", 1, 3, 0)[0]
    cfg = EnvConfig(num_objects=3, oracle_map="occ", map_size=S, map_extent=EXTENT)
    ep = tiny_episode(start_position=[7.2, 3.0], start_yaw=0.0)
    alone = TransportEnv(build_pool([ep]), cfg)
    pooled = TransportEnv(build_pool([ep, big]), cfg)
    h, w = pooled.pool.navigable.shape[-2:]
    assert h > 60 and w > 80, (h, w)
    a = np.asarray(jax.jit(alone.reset_to)(0).obs["map"][..., 0])
    b = np.asarray(jax.jit(pooled.reset_to)(0).obs["map"][..., 0])
    np.testing.assert_array_equal(a, b)
    # Facing +x from (7.2, 3): beyond x = 8 (0.8 m ahead) lies the pool's padding, outside the flat's grid.
    assert (a[: S // 2 - 2] == MAP_OUTSIDE).all() and (a == MAP_FREE).any()
