"""The flat agents on m-ON: the train configs load, the training env is built from MultiON episodes, a
tiny run on the tiny flat must learn to walk to its target and call FOUND, and its checkpoint evaluates."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from longhot_mjx.agents.networks import NetworkConfig, init_params, observation_spec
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


def test_projneuralmap_multion_config_and_inputs():
    # ProjNeuralMap on 3-ON: the transport ProjNeuralMap's network and map with the target one-hot, trained
    # as the other 3-ON agents (ten episode sets, the recipe), reading RGB-D and odometry.
    cfg = load_train_config(CONFIGS / "projneuralmap_multion.yaml")
    pnm = load_train_config(CONFIGS / "projneuralmap.yaml")
    assert cfg.agent == "projneuralmap_multion" and cfg.episode_sets == 10 and cfg.grad_microbatches == 2
    assert cfg.network == pnm.network
    assert (cfg.num_envs, cfg.num_steps, cfg.num_minibatches, cfg.total_env_steps) == (
        2048,
        128,
        64,
        40_000_000,
    )
    env = load_task_config(cfg)
    assert isinstance(env, MultiONConfig) and env.render and env.oracle_map == "none" and env.num_objects == 3
    small = MultiONConfig(num_objects=3, resolution=16, render=True)
    assert set(observation_spec("projneuralmap_multion", small)) == {
        "rgb",
        "depth",
        "prev_action",
        "target",
        "odometry",
    }
    net_cfg = dataclasses.replace(
        pnm.network,
        hidden_size=32,
        visual_features=32,
        map_features=32,
        neural_map_cells=18,
        neural_map_crop=9,
        cnn_padding="SAME",
    )
    net, params = init_params("projneuralmap_multion", net_cfg, small, jax.random.PRNGKey(0))
    rng = np.random.default_rng(0)
    obs = {
        "rgb": jnp.asarray(rng.integers(0, 255, (2, 3, 16, 16, 3)), jnp.uint8),
        "depth": jnp.asarray(rng.uniform(0.5, 4.0, (2, 3, 16, 16, 1)), jnp.float32),
        "prev_action": jnp.zeros((2, 3), jnp.int32),
        "target": jnp.zeros((2, 3, 8)).at[..., 2].set(1.0),
        "odometry": jnp.asarray(rng.uniform(-1, 1, (2, 3, 3)), jnp.float32),
    }
    out, logits, value = net.apply(params, net.initial_carry(3), obs, jnp.zeros((2, 3), bool).at[0].set(True))
    assert logits.shape == (2, 3, 4) and value.shape == (2, 3) and float(out["map"].max()) > 0
    # Another target changes the policy: the one-hot is read.
    other = dict(obs, target=jnp.zeros((2, 3, 8)).at[..., 5].set(1.0))
    assert (
        float(
            jnp.abs(net.apply(params, net.initial_carry(3), other, jnp.zeros((2, 3), bool))[1] - logits).max()
        )
        > 0
    )
    with pytest.raises(ConfigError, match="oracle_map"):
        load_task_config(
            load_train_config(CONFIGS / "projneuralmap_multion.yaml", ["env_overrides=[oracle_map=occ]"])
        )


@pytest.mark.slow
def test_tiny_projneuralmap_multion_run_learns_to_find(tmp_path):
    # ProjNeuralMap on 3-ON learns the tiny task as NoMap does (its map in the carry, the target one-hot as
    # its state input), and its checkpoint evaluates through `projneuralmap-multion`.
    env = tiny_multion_env(
        render=True,
        resolution=16,
        max_steps=24,
        episodes=[tiny_multion_episode(targets=[[3.2, 1.0]], target_colors=[1])],
    )
    net = NetworkConfig(
        hidden_size=32,
        visual_features=32,
        map_features=32,
        cnn_padding="SAME",
        neural_map_cells=18,
        neural_map_crop=9,
    )
    cfg = TrainConfig(
        agent="projneuralmap_multion",
        network=net,
        num_envs=16,
        num_steps=32,
        total_env_steps=16 * 32 * UPDATES,
        lr=1e-3,
        update_epochs=4,
    )
    trainer = make_train(cfg, env)
    runner, hist = trainer.train(jax.random.PRNGKey(0))
    untrained, final = hist[0]["episode_return"], mean_return(hist[-5:])
    success = np.mean([h["success"] for h in hist[-5:]])
    print(f"tiny ProjNeuralMap 3-ON run: untrained {untrained:.3f}, final {final:.3f}, success {success:.2f}")
    assert final > untrained + 2.0 and success > 0.8, (untrained, final, success)
    path = save_runner(tmp_path / "ck", runner, trainer.config, trainer.env.unwrapped.config)
    pool, config = trainer.env.unwrapped.pool, trainer.env.unwrapped.config
    records = evaluate_multion_pool("projneuralmap-multion", pool, config, checkpoint=str(path), seed=0)
    assert len(records) == 1 and records[0]["success"] == 1.0
