"""`longhot evaluate --method objectnav`: the navigation tasks, the records, determinism and errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from envkit import tiny_episode
from longhot_mjx import cli
from longhot_mjx.agents.networks import NetworkConfig, random_params
from longhot_mjx.env.objectnav import ObjectNavConfig
from longhot_mjx.env.pool import build_pool
from longhot_mjx.evaluation.objectnav import evaluate_objectnav_pool, navigation_tasks, object_names
from longhot_mjx.scenes.records import EPISODE_GENERATOR_VERSION
from longhot_mjx.training.checkpoint import save_checkpoint
from longhot_mjx.training.ppo import TrainConfig


def test_navigation_tasks_skip_objects_already_within_reach(tiny):
    # Start (1, 1): targets at 1.0, 1.41 and 4.0 m, the container at 4.47 m, the goal at 5.52 m.
    _, pool = tiny
    np.testing.assert_array_equal(navigation_tasks(pool, 1.5), [[0, 2], [0, 3], [0, 4]])
    np.testing.assert_array_equal(navigation_tasks(pool, 1.2), [[0, 1], [0, 2], [0, 3], [0, 4]])
    assert navigation_tasks(pool, 6.0).shape == (0, 2)
    assert object_names(3) == ["target 0", "target 1", "target 2", "container", "goal"]


@pytest.fixture(scope="module")
def nav_checkpoint(tmp_path_factory):
    env = ObjectNavConfig(resolution=16, max_steps=12)
    net = NetworkConfig(
        hidden_size=8, visual_features=8, state_features=8, action_embedding=8, cnn_padding="SAME"
    )
    train = TrainConfig(agent="objectnav", network=net, num_envs=4, num_steps=8, total_env_steps=320)
    params = random_params("objectnav", net, env, seed=1)
    return save_checkpoint(tmp_path_factory.mktemp("nav") / "ck", params, None, 1, train, env)


def test_objectnav_evaluation_records_each_task_deterministically(nav_checkpoint):
    pool = build_pool([tiny_episode(episode_id="a"), tiny_episode(episode_id="b", start_position=[4.0, 1.0])])
    records, config = evaluate_objectnav_pool(pool, str(nav_checkpoint), batch_size=4, seed=0)
    tasks = navigation_tasks(pool, config["success_distance"])
    assert len(records) == len(tasks) and config["max_steps"] == 12
    assert [(r["episode_id"], r["object"]) for r in records] == [("ab"[e], o) for e, o in tasks]
    for r in records:
        assert r["success"] in (0.0, 1.0) and 0.0 <= r["spl"] <= r["success"]
        assert 0 < r["steps"] <= 12 and r["path_length"] >= 0.0 and r["distance_to_target"] >= 0.0
        assert r["object_name"] == object_names(3)[r["object"]]
    again, _ = evaluate_objectnav_pool(pool, str(nav_checkpoint), batch_size=4, seed=0)
    assert again == records
    other, _ = evaluate_objectnav_pool(pool, str(nav_checkpoint), batch_size=4, seed=1)
    assert [r["path_length"] for r in other] != [r["path_length"] for r in records]  # sampled actions


@pytest.mark.slow
def test_objectnav_command_writes_metrics_and_refuses_what_does_not_apply(nav_checkpoint, tmp_path, capsys):
    argv = ["evaluate", "--method", "objectnav", "--checkpoint", str(nav_checkpoint), "--split", "test"]
    argv += ["--episodes", "1", "--workers", "1", "--batch", "8"]
    assert cli.main([*argv, "--out", str(tmp_path / "a")]) == 0
    doc = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert doc["method"] == "objectnav" and doc["episodes"] == 1 and doc["tasks"] == len(doc["records"]) > 0
    assert doc["source"]["dataset_version"] == EPISODE_GENERATOR_VERSION
    lo, hi = doc["success"]["ci95"]
    assert lo <= doc["success"]["mean"] <= hi and set(doc["by_object"]) <= {"target", "container", "goal"}
    assert sum(v["tasks"] for v in doc["by_object"].values()) == doc["tasks"]
    assert "Success" in capsys.readouterr().out
    assert cli.main([*argv, "--range", "0:1", "--out", str(tmp_path / "b")]) == 2
    assert "does not take --range" in capsys.readouterr().err
    # Without --checkpoint the shipped object-nav policy runs.
    assert cli.main([*argv[:3], *argv[5:], "--out", str(tmp_path / "c")]) == 0
    shipped = json.loads((tmp_path / "c" / "metrics.json").read_text())["checkpoint"]
    assert shipped.endswith("checkpoints/objectnav"), shipped
    nomap = [a if a != str(nav_checkpoint) else "checkpoints/nomap" for a in argv]
    assert cli.main([*nomap, "--out", str(tmp_path / "d")]) == 2
    assert "not 'objectnav'" in capsys.readouterr().err
