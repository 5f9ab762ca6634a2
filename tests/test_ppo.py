"""Recurrent PPO: a tiny run on the tiny flat must learn; configs load; updates are deterministic."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path

import jax
import numpy as np
import pytest

from envkit import tiny_env
from longhot_mjx.agents.networks import NetworkConfig
from longhot_mjx.env.config import load_env_config
from longhot_mjx.errors import ConfigError
from longhot_mjx.training.ppo import TrainConfig, load_train_config, make_train, mean_return

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "train"
UPDATES = 30


def tiny_task():
    """One episode: the agent faces its single target 2.2 m ahead (3 FORWARD then PICKUP), 24 steps."""
    env = tiny_env(
        render=True,
        resolution=16,
        max_steps=24,
        episode=dict(targets=[[3.2, 1.0]], target_colors=[0], reference_order=[0]),
    )
    net = NetworkConfig(hidden_size=32, visual_features=32, cnn_padding="SAME")
    cfg = TrainConfig(
        network=net, num_envs=16, num_steps=32, total_env_steps=16 * 32 * UPDATES, lr=1e-3, update_epochs=4
    )
    return make_train(cfg, env)


@pytest.fixture(scope="module")
def trainer():
    return tiny_task()


def test_tiny_run_learns_to_pick(trainer):
    # The first update's rollout is the untrained (near-uniform) policy: it seldom walks to the target and
    # picks it (return ~0.5-0.8). Picking is worth r_pick = 1 plus 0.75 of d2o shaping, and carrying the
    # target towards the goal adds d2g, so a policy that has learned the task gets >= 2 more than that.
    runner, hist = trainer.train(jax.random.PRNGKey(0))
    assert len(hist) == UPDATES
    untrained = hist[0]["episode_return"]
    assert hist[0]["episodes"] >= 16 and hist[0]["entropy"] > 1.55
    final = mean_return(hist[-5:])
    picked = np.mean([h["picked"] for h in hist[-5:]])
    print(f"tiny run: untrained return {untrained:.3f}, final {final:.3f}, picked {picked:.2f}")
    assert final > untrained + 1.5, (untrained, final)
    assert picked > 0.8
    assert hist[-1]["env_steps"] == UPDATES * 16 * 32
    assert all(np.isfinite(h["loss"]) and h["steps_per_second"] > 0 for h in hist)
    assert int(runner.update) == UPDATES


def test_update_is_deterministic_and_steppable(trainer):
    a = trainer.init(jax.random.PRNGKey(3))
    a1, ma = trainer.update(a)
    b1, mb = trainer.update(trainer.init(jax.random.PRNGKey(3)))
    assert jax.tree.all(jax.tree.map(lambda x, y: bool(np.array_equal(x, y)), a1.params, b1.params))
    assert {k: float(v) for k, v in ma.items()} == {k: float(v) for k, v in mb.items()}
    # Stepping on from the returned state continues the run (a host loop may checkpoint in between).
    a2, m2 = trainer.update(a1)
    assert int(a2.update) == 2 and float(m2["env_steps"]) == 2 * 16 * 32
    c1, _ = trainer.update(trainer.init(jax.random.PRNGKey(4)))
    assert not np.array_equal(jax.tree.leaves(a1.params)[0], jax.tree.leaves(c1.params)[0])


@pytest.mark.parametrize("name", ["nomap", "oraclemap_occ", "oraclemap_occ_obj"])
def test_train_configs_load(name):
    cfg = load_train_config(CONFIGS / f"{name}.yaml")
    assert cfg.agent == name
    assert (cfg.lr, cfg.clip_eps, cfg.update_epochs, cfg.num_minibatches, cfg.num_steps) == (
        2.5e-4,
        0.2,
        2,
        4,
        128,
    )
    assert (cfg.gamma, cfg.gae_lambda, cfg.ent_coef, cfg.vf_coef, cfg.max_grad_norm) == (
        0.99,
        0.95,
        0.01,
        0.5,
        0.2,
    )
    env = load_env_config(cfg.env_config, cfg.env_overrides)
    assert env.oracle_map == {"nomap": "none", "oraclemap_occ": "occ", "oraclemap_occ_obj": "occ_obj"}[name]


def test_bad_train_configs_raise(tmp_path):
    with pytest.raises(ConfigError, match="num_minibatches"):
        load_train_config(CONFIGS / "nomap.yaml", ["num_envs=6"])
    with pytest.raises(ConfigError, match="agnet"):
        load_train_config(CONFIGS / "nomap.yaml", ["agnet=nomap"])
    with pytest.raises(ConfigError, match="network.hidden_size"):
        load_train_config(None, ["network.hidden_size=big"])
