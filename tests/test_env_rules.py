"""Scripted scenarios for every transport rule (docs/task.md §3-4)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from envkit import run_actions, tiny_env
from longhot_mjx.env.config import DROP, FORWARD, PICKUP, TURN_LEFT, TURN_RIGHT
from longhot_mjx.env.rules import DELIVERED, HELD, IN_SCENE
from longhot_mjx.errors import LongHotError


def world(state):
    return state.pipeline_state


def test_forward_and_turns_move_exactly():
    env = tiny_env()
    s = run_actions(env, [FORWARD, TURN_LEFT, FORWARD, TURN_RIGHT, TURN_RIGHT, TURN_RIGHT])
    np.testing.assert_allclose(world(s[0]).pose, [1.25, 1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(world(s[1]).pose[2], np.deg2rad(30), atol=1e-6)
    np.testing.assert_allclose(
        world(s[2]).pose[:2], [1.25 + 0.25 * np.cos(np.pi / 6), 1.0 + 0.25 * np.sin(np.pi / 6)], atol=1e-6
    )
    np.testing.assert_allclose(world(s[-1]).pose[2], np.deg2rad(-60), atol=1e-6)
    assert float(world(s[-1]).path_length) == pytest.approx(0.5)


def test_blocked_forward_does_not_move_or_slide():
    # Facing the south wall (y = 0, inner face at 0.05) from 0.3 m: the agent disc (r = 0.2) cannot advance.
    env = tiny_env(episode=dict(start_position=[1.0, 0.3], start_yaw=-np.pi / 2 + 0.3))
    s = run_actions(env, [FORWARD])[0]
    np.testing.assert_allclose(world(s).pose[:2], [1.0, 0.3], atol=1e-6)
    assert bool(world(s).collided)
    assert float(s.metrics["reward/collision"]) == pytest.approx(-0.01)
    assert float(world(s).path_length) == 0.0


def test_pickup_closest_within_radius_and_two_target_limit():
    # Targets at (2, 1), (2, 2) are within R = 1.5 of (1.5, 1.5); the third at (1, 5) is not.
    env = tiny_env(episode=dict(start_position=[1.5, 1.2], targets=[[2.0, 1.0], [2.0, 2.0], [2.3, 1.5]]))
    s = run_actions(env, [PICKUP, PICKUP, PICKUP])
    assert world(s[0]).target_status.tolist() == [HELD, IN_SCENE, IN_SCENE]  # closest first
    assert world(s[1]).target_status.tolist() == [HELD, IN_SCENE, HELD]
    # Third pickup refused without the container: hands hold at most two targets.
    assert world(s[2]).target_status.tolist() == [HELD, IN_SCENE, HELD]
    assert world(s[2]).hand_state.tolist() == [1.0, 0.0, 1.0, 0.0]
    assert float(s[0].metrics["reward/pick"]) == 1.0 and float(s[2].metrics["reward/pick"]) == 0.0


def test_container_needs_empty_hands_then_unlimited_load():
    env = tiny_env(
        episode=dict(
            start_position=[2.0, 4.5], targets=[[2.2, 4.4], [2.0, 4.2], [2.0, 5.5]], container=[3.0, 5.0]
        )
    )
    s = run_actions(env, [PICKUP])[0]
    assert world(s).target_status.tolist() == [HELD, IN_SCENE, IN_SCENE]
    # Walk onto the container (east, 1 m) so it is the closest pickable: refused with a target in hand.
    s2 = run_actions(env, [FORWARD] * 4 + [PICKUP], state=s)[-1]
    assert not bool(world(s2).container_held)
    # Drop here (away from the goal): the target goes back to the agent's position, hands empty.
    s3 = run_actions(env, [DROP], state=s2)[0]
    assert world(s3).target_status.tolist() == [IN_SCENE] * 3
    np.testing.assert_allclose(world(s3).target_pos[0], [3.0, 4.5], atol=1e-6)
    # Step north onto the container (3, 5) so that it is the closest: now it can be picked.
    s4 = run_actions(env, [TURN_LEFT] * 3 + [FORWARD] * 2 + [PICKUP], state=s3)[-1]
    np.testing.assert_allclose(world(s4).pose[:2], [3.0, 5.0], atol=1e-5)
    assert bool(world(s4).container_held)
    # With the container held, any number of targets: pick all three (each within R of (3, 5)).
    s4 = run_actions(env, [PICKUP, PICKUP, PICKUP], state=s4)[-1]
    assert world(s4).target_status.tolist() == [HELD, HELD, HELD]
    assert world(s4).hand_state.tolist() == [1.0, 1.0, 1.0, 1.0]


def test_drop_away_from_goal_puts_back_and_drop_at_goal_delivers():
    env = tiny_env(
        episode=dict(start_position=[6.0, 1.2], goal=[6.5, 2.0], targets=[[5.5, 1.2], [2.0, 2.0], [1.0, 5.0]])
    )
    s = run_actions(env, [PICKUP, DROP])
    # The goal at 0.94 m is within R: the held target is delivered.
    assert world(s[1]).target_status.tolist() == [DELIVERED, IN_SCENE, IN_SCENE]
    assert world(s[1]).goal_state.tolist() == [1.0, 0.0, 0.0]
    assert float(s[1].metrics["reward/goal"]) == 3.0
    assert float(s[1].metrics["progress"]) == pytest.approx(1 / 3)
    # A delivered target is gone for good: it cannot be picked again.
    s2 = run_actions(env, [PICKUP], state=s[1])[0]
    assert world(s2).target_status.tolist() == [DELIVERED, IN_SCENE, IN_SCENE]


def test_success_ends_episode_with_bonus():
    env = tiny_env(
        episode=dict(start_position=[6.0, 1.2], goal=[6.5, 2.0], targets=[[5.5, 1.2], [6.2, 1.6]], g_ref=1.0)
    )
    s = run_actions(env, [PICKUP, PICKUP, DROP])
    assert float(s[-1].done) == 1.0
    assert float(s[-1].metrics["success"]) == 1.0
    assert float(s[-1].metrics["reward/success"]) == 3.0
    # A finished world does not change any more.
    s2 = run_actions(env, [FORWARD], state=s[-1])[0]
    np.testing.assert_array_equal(world(s2).pose, world(s[-1]).pose)
    assert float(s2.reward) == 0.0


def test_time_limit():
    env = tiny_env(max_steps=5)
    s = run_actions(env, [TURN_LEFT] * 5)
    assert [float(x.done) for x in s] == [0, 0, 0, 0, 1]
    assert float(s[-1].metrics["success"]) == 0.0


@pytest.mark.parametrize("early", [False, True])
def test_early_termination_on_empty_pickup(early):
    env = tiny_env(early_termination=early)
    s = run_actions(env, [PICKUP])[0]
    # (2, 1) is within R, so this pickup is not empty: never terminates.
    assert float(s.done) == 0.0
    env2 = tiny_env(early_termination=early, episode=dict(start_position=[5.0, 3.0]))
    s2 = run_actions(env2, [PICKUP])[0]
    assert float(s2.done) == float(early)


def test_invalid_actions_are_rejected_at_the_boundary():
    env = tiny_env()
    state = env.reset_to(0)
    with pytest.raises(LongHotError, match="outside the action set"):
        env.step(state, jnp.int32(7))
    with pytest.raises(LongHotError, match="shape"):
        env.step(state, jnp.zeros(2, jnp.int32))


def test_futile_pickup_or_drop_pays_r_fpd_and_nothing_else_does():
    # Targets at (2, 1) and (2, 2) within R of the start (1.5, 1.2), the third far away; goal far away.
    from longhot_mjx.env.config import RewardConfig

    env = tiny_env(
        episode=dict(start_position=[1.5, 1.2], targets=[[2.0, 1.0], [2.0, 2.0], [1.0, 5.0]]),
        reward=RewardConfig(fpd=-0.3),
    )
    # DROP with empty hands, PICKUP, PICKUP, PICKUP refused (two in hand), DROP away from the goal (puts
    # both back: it changes the scene), then walk away from every object and PICKUP nothing.
    actions = [DROP, PICKUP, PICKUP, PICKUP, DROP, TURN_LEFT, TURN_LEFT, TURN_LEFT] + [FORWARD] * 8 + [PICKUP]
    s = run_actions(env, actions)
    fpd = [float(x.metrics["reward/fpd"]) for x in s]
    futile = {0, 3, len(actions) - 1}
    assert [i for i, v in enumerate(fpd) if v != 0.0] == sorted(futile)
    assert all(fpd[i] == pytest.approx(-0.3) for i in futile)
    assert world(s[-1]).target_status.tolist() == [IN_SCENE] * 3
    # The term is part of the reward, and off by default.
    terms = [k for k in s[0].metrics if k.startswith("reward/")]
    assert float(s[0].reward) == pytest.approx(sum(float(s[0].metrics[k]) for k in terms))
    s0 = run_actions(tiny_env(), [DROP])[0]
    assert float(s0.metrics["reward/fpd"]) == 0.0
