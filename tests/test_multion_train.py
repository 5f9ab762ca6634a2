"""The flat agents on m-ON: the train configs load, the training env is built from MultiON episodes, a
tiny run on the tiny flat must learn to walk to its target and call FOUND, and its checkpoint evaluates."""

from __future__ import annotations

from pathlib import Path

import jax
import numpy as np
import pytest

from longhot_mjx.agents.networks import NetworkConfig
from longhot_mjx.env.multion import MultiONConfig, MultiONEnv
from longhot_mjx.errors import CheckpointError, ConfigError
from longhot_mjx.evaluation.multion import evaluate_multion_pool
from longhot_mjx.training.checkpoint import save_runner
from longhot_mjx.training.ppo import (
    TrainConfig,
    build_env,
    load_task_config,
    load_train_config,
    make_train,
    mean_return,
)
from multion_kit import tiny_multion_env, tiny_multion_episode

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "train"
UPDATES = 30


@pytest.mark.parametrize(
    "name, omap",
    [("nomap_multion", "none"), ("oraclemap_occ_multion", "occ"), ("oraclemap_occ_obj_multion", "occ_obj")],
)
def test_train_configs_load(name, omap):
    cfg = load_train_config(CONFIGS / f"{name}.yaml")
    assert cfg.agent == name and cfg.num_episodes == 1000 and cfg.split == "train"
    assert cfg.episode_sets == 10  # 10,000 training episodes in ten sets (docs/task.md §9.6)
    # The transport agents' recipe (docs/task.md §7.3): MultiON's PPO settings but 64 minibatches and a
    # constant learning rate and clip, 2,048 worlds, ~40M steps.
    assert (cfg.lr, cfg.clip_eps, cfg.update_epochs, cfg.num_steps, cfg.num_minibatches) == (
        2.5e-4,
        0.2,
        2,
        128,
        64,
    )
    assert cfg.anneal_lr is False and cfg.anneal_clip is False and cfg.grad_microbatches == 1
    assert (cfg.num_envs, cfg.total_env_steps) == (2048, 40_000_000)
    env = load_task_config(cfg)
    assert isinstance(env, MultiONConfig) and env.num_objects == 3 and env.max_steps == 2500
    assert env.resolution == 64 and env.render and env.oracle_map == omap
    with pytest.raises(ConfigError, match="oracle_map"):
        load_task_config(load_train_config(CONFIGS / f"{name}.yaml", ["env_overrides=[oracle_map=bogus]"]))


def test_training_env_holds_multion_episodes():
    cfg = TrainConfig(
        agent="oraclemap_occ_obj_multion",
        num_envs=4,
        num_steps=4,
        total_env_steps=16,
        num_minibatches=2,
        num_episodes=2,
        env_overrides=("resolution=16", "oracle_map=occ_obj", "map_size=16"),
    )
    env = build_env(cfg)
    assert isinstance(env, MultiONEnv) and env.pool.size == 2 and env.pool.num_objects == 3
    assert env.pool.episode_ids[0].startswith("multion-train-m3-s0-")
    shapes = env.observation_size
    assert shapes["target"] == (8,) and shapes["map"] == (16, 16, 2) and shapes["rgb"] == (16, 16, 3)


def tiny_task():
    """One episode: the agent faces its single target 2.2 m ahead (3 FORWARDs, then FOUND), 24 steps."""
    env = tiny_multion_env(
        render=True,
        resolution=16,
        max_steps=24,
        episodes=[tiny_multion_episode(targets=[[3.2, 1.0]], target_colors=[1])],
    )
    net = NetworkConfig(hidden_size=32, visual_features=32, cnn_padding="SAME")
    cfg = TrainConfig(
        agent="nomap_multion",
        network=net,
        num_envs=16,
        num_steps=32,
        total_env_steps=16 * 32 * UPDATES,
        lr=1e-3,
        update_epochs=4,
    )
    return make_train(cfg, env)


@pytest.fixture(scope="module")
def trainer():
    return tiny_task()


@pytest.mark.slow
def test_tiny_run_learns_to_find(trainer, tmp_path):
    # The untrained (near-uniform) policy calls FOUND on a quarter of its steps, almost always before it
    # stands within 1.5 m of the target, which ends the episode (return ~0). Finding the target is worth
    # 3.0 plus 0.75 m of distance shaping, so a policy that has learned gets 3 more than that.
    runner, hist = trainer.train(jax.random.PRNGKey(0))
    untrained, final = hist[0]["episode_return"], mean_return(hist[-5:])
    success = np.mean([h["success"] for h in hist[-5:]])
    print(f"tiny MultiON run: untrained return {untrained:.3f}, final {final:.3f}, success {success:.2f}")
    assert hist[0]["episodes"] >= 16 and hist[0]["success"] < 0.3
    assert final > untrained + 2.0, (untrained, final)
    assert success > 0.8
    # `evaluate_multion_pool` acts from the checkpoint: the trained agent finds its target.
    env = trainer.env.unwrapped
    path = save_runner(tmp_path / "ck", runner, trainer.config, env.config)
    records = evaluate_multion_pool("nomap-multion", env.pool, env.config, checkpoint=str(path), seed=0)
    assert len(records) == 1 and records[0]["success"] == 1.0 and records[0]["spl"] == 1.0
    with pytest.raises(CheckpointError, match="holds a 'nomap_multion' agent"):
        evaluate_multion_pool("oraclemap-occ-multion", env.pool, env.config, checkpoint=str(path))
    with pytest.raises(CheckpointError, match="needs a checkpoint"):
        evaluate_multion_pool("nomap-multion", env.pool, env.config)
