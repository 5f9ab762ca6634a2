"""Recurrent PPO: a tiny run on the tiny flat must learn; configs load; updates are deterministic."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envkit import tiny_env
from longhot_mjx.agents.networks import ActorCritic, NetworkConfig
from longhot_mjx.env.objectnav import ObjectNavConfig, ObjectNavEnv
from longhot_mjx.errors import CheckpointError, ConfigError
from longhot_mjx.evaluation.evaluate import evaluate_pool
from longhot_mjx.training.checkpoint import load_policy, resume_runner, save_runner
from longhot_mjx.training.ppo import TrainConfig, load_task_config, load_train_config, make_train, mean_return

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


@pytest.fixture(scope="module")
def trained(trainer):
    return trainer.train(jax.random.PRNGKey(0))


def test_tiny_run_learns_to_pick(trained):
    # The first update's rollout is the untrained (near-uniform) policy: it seldom walks to the target and
    # picks it (return ~0.5-0.8). Picking is worth r_pick = 1 plus 0.75 of d2o shaping, and carrying the
    # target towards the goal adds d2g, so a policy that has learned the task gets >= 2 more than that.
    runner, hist = trained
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
    # The all-in-jit variant traces to the same runner state structure.
    out, metrics = jax.eval_shape(trainer.train_scan, jax.random.PRNGKey(0))
    assert jax.tree.structure(out) == jax.tree.structure(a1) and metrics["loss"].shape == (UPDATES,)
    c1, _ = trainer.update(trainer.init(jax.random.PRNGKey(4)))
    assert not np.array_equal(jax.tree.leaves(a1.params)[0], jax.tree.leaves(c1.params)[0])


@pytest.mark.slow
def test_gradient_microbatches_give_the_same_update(trainer):
    """Summing each minibatch's gradient over 2 slices of its worlds is the same update (to float error)."""
    micro = make_train(dataclasses.replace(trainer.config, grad_microbatches=2), trainer.env.unwrapped)
    a, ma = trainer.update(trainer.init(jax.random.PRNGKey(5)))
    b, mb = micro.update(micro.init(jax.random.PRNGKey(5)))
    for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params), strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), rtol=1e-4, atol=1e-6)
    for key in ("loss", "policy_loss", "value_loss", "entropy", "grad_norm"):
        np.testing.assert_allclose(float(ma[key]), float(mb[key]), rtol=1e-4, atol=1e-6)
    assert not np.array_equal(
        jax.tree.leaves(a.params)[0], jax.tree.leaves(trainer.init(jax.random.PRNGKey(5)).params)[0]
    )
    with pytest.raises(ValueError, match="grad_microbatches"):
        dataclasses.replace(trainer.config, grad_microbatches=3)


class DictCarryNet(ActorCritic):
    """The flat network with its GRU state inside a dict beside a second per-world leaf (a step counter
    of shape (B, 3)): the same function of the same parameters through a pytree carry."""

    @nn.compact
    def __call__(self, carry, obs, resets):
        h, logits, value = super().__call__(carry["h"], obs, resets)
        n = jnp.where(resets[-1][:, None], 0.0, carry["n"]) + resets.shape[0]
        return {"h": h, "n": n}, logits, value

    def initial_carry(self, batch):
        return {"h": super().initial_carry(batch), "n": jnp.zeros((batch, 3), jnp.float32)}


@pytest.mark.slow
def test_pytree_carry_gives_the_same_update(trainer):
    """A pytree carry (init, rollout, minibatch selection, gradient slices) trains exactly as the (B, H)
    array the flat agents use: same parameters, losses and GRU state."""
    cfg = dataclasses.replace(trainer.config, grad_microbatches=2)
    plain = make_train(cfg, trainer.env.unwrapped)
    tree = make_train(cfg, trainer.env.unwrapped, network=DictCarryNet(kind=cfg.agent, config=cfg.network))
    a, ma = plain.update(plain.init(jax.random.PRNGKey(6)))
    b, mb = tree.update(tree.init(jax.random.PRNGKey(6)))
    assert jax.tree.all(jax.tree.map(lambda x, y: bool(np.array_equal(x, y)), a.params, b.params))
    assert {k: float(v) for k, v in ma.items()} == {k: float(v) for k, v in mb.items()}
    np.testing.assert_array_equal(np.asarray(a.carry), np.asarray(b.carry["h"]))
    assert b.carry["n"].shape == (16, 3) and float(b.carry["n"].max()) >= 1.0


@pytest.mark.parametrize(
    "name",
    ["nomap", "oraclemap_occ", "oraclemap_occ_obj", "objectnav", "oraclemap_waypoints", "projneuralmap"],
)
def test_train_configs_load(name):
    cfg = load_train_config(CONFIGS / f"{name}.yaml")
    assert cfg.agent == name
    # MultiON's hyper-parameters (docs/task.md §7) but for the recipe (results/training/README.md): 64
    # minibatches of 32 worlds and a constant learning rate and clip, in every shipped agent's config.
    wp = name == "oraclemap_waypoints"  # 512 worlds x 64 decisions in 16 minibatches (152 updates of 5M)
    assert (cfg.lr, cfg.clip_eps, cfg.update_epochs, cfg.num_steps) == (2.5e-4, 0.2, 2, 64 if wp else 128)
    assert (cfg.gamma, cfg.gae_lambda, cfg.ent_coef, cfg.vf_coef, cfg.max_grad_norm) == (
        0.99,
        0.95,
        0.01,
        0.5,
        0.2,
    )
    # Waypoints counts decisions of t_k = 8 transport steps: 5M of them are 40M env steps.
    steps = 5_000_000 if name == "oraclemap_waypoints" else 40_000_000
    assert (cfg.num_envs, cfg.num_minibatches, cfg.total_env_steps) == ((512, 16) if wp else (2048, 64)) + (
        steps,
    )
    assert cfg.anneal_lr is False and cfg.anneal_clip is False
    env = load_task_config(cfg)
    assert env.collision == "analytic"
    if name != "oraclemap_waypoints":
        assert env.resolution == 64 and env.render
    if name != "objectnav":
        # r_fpd on every transport agent; the two OracleMap agents read a 32-cell map over 10 m.
        assert env.reward.fpd == -0.05
        omap = {"oraclemap_occ": "occ", "oraclemap_occ_obj": "occ_obj", "oraclemap_waypoints": "occ_obj"}
        assert env.oracle_map == omap.get(name, "none")
        if name in ("oraclemap_occ", "oraclemap_occ_obj"):
            assert env.map_size == 32


def test_nomap_128_config_is_the_recipe_at_half_the_worlds():
    """configs/train/nomap_128.yaml differs from nomap.yaml only in resolution, worlds and minibatches, so a
    minibatch stays 32 worlds and the Adam steps per env step stay the recipe's."""
    a, b = load_train_config(CONFIGS / "nomap.yaml"), load_train_config(CONFIGS / "nomap_128.yaml")
    assert b.num_envs // b.num_minibatches == a.num_envs // a.num_minibatches == 32
    assert (b.num_envs, b.num_minibatches) == (1024, 32)
    skip = {"num_envs", "num_minibatches", "env_overrides"}
    same = {f.name for f in dataclasses.fields(a)} - skip
    assert {k: getattr(b, k) for k in same} == {k: getattr(a, k) for k in same}
    ea, eb = load_task_config(a), load_task_config(b)
    assert (ea.resolution, eb.resolution) == (64, 128)
    assert dataclasses.replace(eb, resolution=64) == ea


def test_bad_train_configs_raise(tmp_path):
    with pytest.raises(ConfigError, match="num_minibatches"):
        load_train_config(CONFIGS / "nomap.yaml", ["num_envs=6"])
    with pytest.raises(ConfigError, match="agnet"):
        load_train_config(CONFIGS / "nomap.yaml", ["agnet=nomap"])
    with pytest.raises(ConfigError, match="network.hidden_size"):
        load_train_config(None, ["network.hidden_size=big"])
    with pytest.raises(ConfigError, match="render=true"):
        make_train(TrainConfig(num_envs=4, num_steps=4, total_env_steps=16), tiny_env(render=False))
    with pytest.raises(ConfigError, match="oracle_map='occ'"):
        make_train(
            TrainConfig(agent="oraclemap_occ", num_envs=4, num_steps=4, total_env_steps=16),
            tiny_env(render=True),
        )


def test_checkpoint_resume_and_evaluate(trainer, trained, tmp_path):
    runner, _ = trained
    env_config = trainer.env.unwrapped.config
    path = save_runner(tmp_path / "ck", runner, trainer.config, env_config)
    resumed = resume_runner(trainer, jax.random.PRNGKey(9), path)
    assert int(resumed.update) == UPDATES
    assert jax.tree.all(jax.tree.map(lambda a, b: bool(np.array_equal(a, b)), resumed.params, runner.params))
    more, m = trainer.update(resumed)
    assert int(more.update) == UPDATES + 1 and float(m["env_steps"]) == (UPDATES + 1) * 16 * 32
    other = make_train(dataclasses.replace(trainer.config, lr=5e-4), trainer.env.unwrapped)
    with pytest.raises(CheckpointError, match="differing keys: lr"):
        resume_runner(other, jax.random.PRNGKey(0), path)
    # `longhot evaluate`'s nomap method acts from the checkpoint: the trained agent picks its target.
    records = evaluate_pool("nomap", trainer.env.unwrapped.pool, env_config, checkpoint=str(path), seed=0)
    assert len(records) == 1 and records[0]["picked"] == 1.0
    with pytest.raises(CheckpointError, match="holds a 'nomap' agent"):
        evaluate_pool("oraclemap-occ", trainer.env.unwrapped.pool, env_config, checkpoint=str(path))
    with pytest.raises(CheckpointError, match="needs a checkpoint"):
        evaluate_pool("nomap", trainer.env.unwrapped.pool, env_config)


@pytest.mark.slow
def test_objectnav_agent_trains_on_objectnav_env(tiny, tmp_path):
    env = ObjectNavEnv(tiny[1], ObjectNavConfig(resolution=16, max_steps=6))
    net = NetworkConfig(hidden_size=8, visual_features=8, cnn_padding="SAME")
    cfg = TrainConfig(
        agent="objectnav", network=net, num_envs=4, num_steps=8, total_env_steps=64, num_minibatches=2
    )
    trainer = make_train(cfg, env)
    runner, m = trainer.update(trainer.init(jax.random.PRNGKey(0)))
    assert float(m["episodes"]) == 4 and {"success", "spl", "distance_to_target"} <= set(m)
    assert np.isfinite(float(m["loss"]))
    path = save_runner(tmp_path / "nav", runner, cfg, env.config)
    pol = load_policy(path, "objectnav")
    assert pol.info.env_config == env.config
    actions, _ = pol.act(pol.initial_carry(4), runner.env_state.obs, runner.resets, jax.random.PRNGKey(0))
    assert actions.shape == (4,) and int(actions.max()) < 3
