"""Training on several episode sets in turn (`training.episode_sets`): the schedule, the samplers' ranges,
uniform pools, a switch without recompiling, and a run (and a resumed one) over two sets."""

from __future__ import annotations

import csv
from pathlib import Path

import jax
import numpy as np
import pytest

from longhot_mjx.agents.networks import NetworkConfig
from longhot_mjx.cli import main
from longhot_mjx.env.multion_pool import build_multion_pool
from longhot_mjx.env.pool import FAR
from longhot_mjx.errors import ConfigError
from longhot_mjx.scenes.multion_episodes import sample_multion_episodes
from longhot_mjx.scenes.occupancy import grid_shape_of
from longhot_mjx.scenes.splits import load_grid, load_plan, scene_seeds
from longhot_mjx.training.episode_sets import (
    EpisodeSets,
    set_index,
    set_range,
    split_grid_shape,
    uniform_pool,
)
from longhot_mjx.training.ppo import TrainConfig, make_train

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "train" / "nomap_multion.yaml"
# 6 updates of 8 worlds x 8 steps at 16 x 16 on two sets of two 3-ON training episodes.
TINY = [
    "num_envs=8",
    "num_steps=8",
    "num_minibatches=2",
    "total_env_steps=384",
    "num_episodes=2",
    "episode_sets=2",
    'env_overrides=["resolution=16", "render=true", "oracle_map=none", "max_steps=20"]',
    "network.hidden_size=16",
    "network.visual_features=16",
    "network.cnn_padding=SAME",
]


def _config(**kw) -> TrainConfig:
    base = dict(
        agent="nomap_multion",
        num_envs=4,
        num_steps=4,
        num_minibatches=2,
        total_env_steps=4 * 4 * 5,
        num_episodes=2,
        episode_sets=2,
        env_overrides=("resolution=16", "render=true", "oracle_map=none", "max_steps=20"),
        network=NetworkConfig(hidden_size=16, visual_features=16, cnn_padding="SAME"),
    )
    base.update(kw)
    return TrainConfig(**base)


def test_schedule_gives_each_set_an_equal_share():
    cfg = _config()
    assert cfg.num_updates == 5
    assert [set_index(cfg, u) for u in range(5)] == [0, 0, 0, 1, 1]
    assert set_range(cfg, 1) == (2, 4)
    three = _config(total_env_steps=4 * 4 * 9, episode_sets=3)
    assert [set_index(three, u) for u in range(9)] == [0, 0, 0, 1, 1, 1, 2, 2, 2]
    assert [set_index(_config(episode_sets=1), u) for u in range(5)] == [0] * 5
    with pytest.raises(ValueError, match="episode_sets"):
        _config(episode_sets=0)
    with pytest.raises(ValueError, match="exceeds the run's 5 updates"):
        _config(episode_sets=6)


def test_samplers_take_a_range_of_the_same_stream():
    whole = sample_multion_episodes("train", 5, 3, 0)
    part = sample_multion_episodes("train", 2, 3, 0, start=3)
    assert [e.to_dict() for e in part] == [e.to_dict() for e in whole[3:5]]
    assert part[0].episode_id.endswith("000003")
    with pytest.raises(ConfigError, match="start"):
        sample_multion_episodes("train", 2, 3, 0, start=-1)


def test_the_split_shape_bounds_its_grids_and_is_read_from_the_plans():
    family, seeds = scene_seeds("train")
    shapes = [load_grid(family, int(s)).navigable.shape for s in seeds[:6]]
    h, w = split_grid_shape("train")
    assert all(a <= h and b <= w for a, b in shapes)
    for s, shape in zip(seeds[:6], shapes, strict=True):
        plan = load_plan(family, int(s))
        assert grid_shape_of(plan.width, plan.depth) == shape


def test_uniform_pool_pads_the_grids_and_drops_the_ids():
    pool = build_multion_pool(sample_multion_episodes("train", 2, 3, 0))
    h, w = pool.navigable.shape[-2:]
    big = uniform_pool(pool, (h + 3, w + 2))
    assert big.navigable.shape == (2, h + 3, w + 2) and big.target_fields.shape == (2, 3, h + 3, w + 2)
    np.testing.assert_array_equal(np.asarray(big.target_fields)[..., :h, :w], np.asarray(pool.target_fields))
    assert np.all(np.asarray(big.target_fields)[..., h:, :] == FAR)
    assert not np.asarray(big.navigable)[:, :, w:].any()
    assert big.episode_ids == () and big.scene_ids == ()
    np.testing.assert_array_equal(np.asarray(big.start_pose), np.asarray(pool.start_pose))
    with pytest.raises(ValueError, match="cannot pad"):
        uniform_pool(pool, (h - 1, w))


@pytest.mark.slow
def test_sets_hold_their_ranges_and_switch_without_recompiling():
    cfg = _config()
    sets = EpisodeSets(cfg)
    try:
        env0, _ = sets.env(0)
        env1, _ = sets.env(1)
    finally:
        sets.close()
    want = build_multion_pool(sample_multion_episodes("train", 2, 3, 0, start=2))
    np.testing.assert_array_equal(np.asarray(env1.pool.start_pose), np.asarray(want.start_pose))
    assert not np.array_equal(np.asarray(env0.pool.start_pose), np.asarray(env1.pool.start_pose))
    assert jax.tree.structure(env0.pool) == jax.tree.structure(env1.pool)
    assert env0.pool.navigable.shape[-2:] == env1.pool.navigable.shape[-2:] == split_grid_shape("train")

    trainer = make_train(cfg, env0)
    runner, _ = trainer.update(trainer.init(jax.random.PRNGKey(0)))
    other = trainer.with_env(env1)
    restarted = other.restart(runner)
    assert bool(np.all(np.asarray(restarted.resets))) and int(restarted.update) == 1
    jax.tree.map(np.testing.assert_array_equal, restarted.params, runner.params)
    runner, metrics = other.update(restarted)
    assert int(runner.update) == 2 and np.isfinite(float(metrics["loss"]))
    if hasattr(trainer.update_program, "_cache_size"):
        assert trainer.update_program._cache_size() == 1  # the second set ran the same program


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_run_over_two_sets_and_resume_on_the_second(tmp_path, capsys):
    out = tmp_path / "run"
    args = [
        "train",
        "--config",
        str(CONFIG),
        "--out",
        str(out),
        "--no-tensorboard",
        "--checkpoint-every",
        "1",
    ]
    assert main([*args, "--max-updates", "4", *TINY]) == 0
    log = capsys.readouterr().out
    assert "episode set 1 of 2: episodes 0..1" in log
    assert "update 3: episode set 2 of 2 (episodes 2..3" in log
    assert len(_rows(out / "progress.csv")) == 4
    assert main(["train", "--out", str(out), "--resume", "--no-tensorboard"]) == 0
    log = capsys.readouterr().out
    assert "episode set 2 of 2: episodes 2..3" in log and "episode set 1 of 2" not in log
    rows = _rows(out / "progress.csv")
    assert [int(float(r["update"])) for r in rows] == [1, 2, 3, 4, 5, 6]


def test_close_waits_for_the_set_being_built():
    # A run that stops while the next set is still being built must not leave its thread running: one still
    # sampling with worker processes at interpreter exit aborts the process (a failing exit status after
    # the checkpoint was saved). close() joins it.
    import threading
    import time

    started, finished = threading.Event(), []

    class Slow(EpisodeSets):
        def _build(self, index):
            started.set()
            time.sleep(0.5)
            finished.append(index)
            return None

    sets = Slow(_config())
    sets.prefetch(1)
    started.wait(5)
    build = sets._pending[1]
    sets.close()
    assert finished == [1] and not build.is_alive() and not sets._pending
