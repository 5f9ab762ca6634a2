"""F_E, CNN variant: a frame's frontiers, labels by hand on the tiny flat, the network's shapes, a tiny
training run, the evaluation against a NumPy recount, checkpoints and the training command's errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envkit import tiny_episode
from longhot_mjx.agents.htp.closeness import ClosenessConfig, init_closeness, save_closeness
from longhot_mjx.agents.htp.exploration import (
    NUM_RANGES,
    RANGE_NAMES,
    ExplorationConfig,
    exploration_outputs,
    init_exploration,
    load_exploration,
    predict_exploration,
    save_exploration,
)
from longhot_mjx.env.pool import build_pool
from longhot_mjx.errors import CheckpointError, ConfigError
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.training.closeness_frames import SamplingConfig, navigable_boxes
from longhot_mjx.training.exploration import (
    ExplorationTrainConfig,
    evaluate_exploration,
    load_exploration_train_config,
    main,
    make_exploration_train,
)
from longhot_mjx.training.exploration_frames import (
    exploration_targets,
    range_index,
    sample_exploration_frames,
    view_frontiers,
)

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "train" / "exploration.yaml"
RES = 16
CAM = CameraConfig(RES, RES)
NET = ExplorationConfig(
    resolution=RES, kernels=(4, 3, 3), strides=(2, 2, 1), channels=(16, 32, 16), features=64, padding="SAME"
)
# The tiny flat (tests/envkit.py): 8 m x 6 m, partition at x = 4 with a door for y in [2.5, 3.7]; targets
# (2, 1), (2, 2), magenta (1, 5); container (3, 5); goal (6.5, 1.5) beyond the partition.
OBJECTS = np.array([[2.0, 1.0], [2.0, 2.0], [1.0, 5.0], [3.0, 5.0], [6.5, 1.5]])
MAGENTA = 2


@pytest.fixture(scope="module")
def pool():
    return build_pool([tiny_episode()])


def wall_depth(far: dict[int, float]) -> np.ndarray:
    """float32 (16, 16): every column shows a wall 1 m ahead, except columns `far` (column -> depth)."""
    depth = np.full((RES, RES), 1.0, np.float32)
    for col, d in far.items():
        depth[:, col] = d
    return depth


def test_frame_frontiers_are_open_columns_occlusion_edges_and_the_view_edges():
    t, frontier = view_frontiers(jnp.asarray(wall_depth({8: 3.0, 13: 5.0})), CAM, NET)
    u = np.tan(math.radians(45)) * (2 * (np.arange(RES) + 0.5) / RES - 1)
    # Column 8: 2 m farther than its neighbours (an occlusion edge), placed 0.3 m before its wall along
    # the ray; column 13 shows nothing within 5 m (open: its end at the clip); columns 0 and 15 are the
    # view's edges. Columns 7 and 9 are nearer than a neighbour, not farther: no frontier.
    assert np.flatnonzero(np.asarray(frontier)).tolist() == [0, 8, 13, 15]
    assert float(t[8]) == pytest.approx(3.0 - 0.3 / math.hypot(1, u[8]), abs=1e-5)
    assert float(t[13]) == pytest.approx(5.0)
    assert float(t[0]) == pytest.approx(1.0 - 0.3 / math.hypot(1, u[0]), abs=1e-5)
    # Floor and ceiling pixels are no obstacles: a column of floor / ceiling only is open.
    depth = wall_depth({})
    depth[:8, 4] = 5.0  # the upper half sees nothing; the lower half: floor 1 m ahead is at height ~0
    depth[8:, 4] = 0.88 / np.tan(np.radians(45)) / ((np.arange(8) + 0.5) / 8)  # the floor under the camera
    t, frontier = view_frontiers(jnp.asarray(depth), CAM, NET)
    assert bool(frontier[4]) and float(t[4]) == pytest.approx(5.0)
    # Ranges: the left third (counter-clockwise, +15..+45 deg) is the image's left columns.
    assert range_index(CAM, NET).tolist() == [2] * 6 + [1] * 4 + [0] * 6  # column 5: 17 degrees left


def euclid_label(point, agent, present) -> float:
    gains = [
        np.hypot(*(o - agent)) - np.hypot(*(o - point)) for o, p in zip(OBJECTS, present, strict=True) if p
    ]
    return max(max(gains), 0.0) / 5.0


def test_labels_by_hand_on_the_tiny_flat(pool):
    agent = np.array([1.5, 1.0])
    pose = jnp.asarray([*agent, math.pi / 2], jnp.float32)  # facing north, up the west room
    depth = jnp.asarray(wall_depth({8: 3.0, 13: 3.0}))
    present = np.ones(5, bool)
    labels, has, points, gain = exploration_targets(pool, 0, pose, jnp.asarray(present), depth, CAM, NET)
    assert has.tolist() == [True, True, True]
    u = np.tan(math.radians(45)) * (2 * (np.arange(RES) + 0.5) / RES - 1)

    def along(col: int, t: float) -> np.ndarray:  # facing north, rightward is +x
        return agent + t * np.array([u[col], 1.0])

    right = along(13, 3.0 - 0.3 / math.hypot(1, u[13]))  # (3.39, 3.75): nearer the container by 2.96 m
    middle = along(8, 3.0 - 0.3 / math.hypot(1, u[8]))  # (1.67, 3.70): nearer magenta by 2.57 m
    left = along(0, 1.0 - 0.3 / math.hypot(1, u[0]))  # (0.77, 1.78), the view's edge: magenta, 0.80 m
    np.testing.assert_allclose(np.asarray(points), [right, middle, left], atol=1e-4)
    # Geodesic distances in the open west room are the straight lines (within the fields' 0.1 m cells).
    want = [euclid_label(p, agent, present) for p in (right, middle, left)]
    np.testing.assert_allclose(np.asarray(labels), want, atol=0.01)
    assert want == pytest.approx([0.593, 0.514, 0.161], abs=2e-3)
    np.testing.assert_allclose(np.asarray(gain), np.asarray(want) * 5, atol=0.05)

    # Magenta picked (out of the scene): the middle and left frontiers now approach the container most.
    present[MAGENTA] = False
    labels, *_ = exploration_targets(pool, 0, pose, jnp.asarray(present), depth, CAM, NET)
    want = [euclid_label(p, agent, present) for p in (right, middle, left)]
    np.testing.assert_allclose(np.asarray(labels), want, atol=0.01)
    assert want[1] == pytest.approx(0.482, abs=2e-3)

    # Against the west wall: the left third's only frontier point (the view's edge) is off the grid, so
    # that range has no frontier and scores 0; a frontier that approaches no object scores 0 too.
    pose = jnp.asarray([0.5, 1.0, math.pi / 2], jnp.float32)
    labels, has, _, gain = exploration_targets(pool, 0, pose, jnp.ones(5, bool), depth, CAM, NET)
    assert has.tolist() == [True, True, False] and float(labels[2]) == 0.0 and float(gain[2]) == 0.0
    away = jnp.asarray([1.5, 5.5, -math.pi / 2], jnp.float32)  # facing south from the north-west corner
    only_magenta = jnp.asarray([False, False, True, False, False])
    labels, has, _, gain = exploration_targets(pool, 0, away, only_magenta, depth, CAM, NET)
    assert bool(has[1]) and float(gain[1]) < 0 and float(labels[1]) == 0.0


def test_network_shapes_and_refusals():
    params = init_exploration(NET, jax.random.PRNGKey(0))
    rgb = jnp.zeros((5, RES, RES, 3), jnp.uint8)
    out = predict_exploration(params, rgb, jnp.ones((5, RES, RES)), NET)
    assert out.shape == (5, NUM_RANGES) and out.dtype == jnp.float32
    with pytest.raises(ConfigError, match="resolution 16 needs rgb"):
        exploration_outputs(params, jnp.zeros((5, 32, 32, 3), jnp.uint8), jnp.ones((5, 32, 32)), NET)
    with pytest.raises(ValueError, match="4 increasing angles"):
        ExplorationConfig(range_edges_deg=(-45.0, 15.0, -15.0, 45.0))
    with pytest.raises(ValueError, match="occlusion_jump"):
        ExplorationConfig(occlusion_jump=0.0)


@pytest.fixture(scope="module")
def trained(pool):
    config = ExplorationTrainConfig(
        network=NET,
        sampling=SamplingConfig(near_fraction=0.2),
        batch_size=16,
        num_steps=40,
        steps_per_call=20,
        lr=2e-3,
        lr_schedule="constant",
        eval_frames=64,
        eval_batch=32,
    )
    trainer = make_exploration_train(config, pool)
    state, history = trainer.train(jax.random.PRNGKey(0))
    return config, state, history, trainer


def test_tiny_run_learns_and_is_deterministic(pool, trained):
    config, state, history, trainer = trained
    assert int(state.step) == 40 and [r["step"] for r in history] == [20, 40]
    assert history[-1]["loss"] < 0.7 * history[0]["first_loss"]
    first, _ = trainer.train(jax.random.PRNGKey(0), num_steps=20)  # the compiled chunk of 20 steps
    again, _ = trainer.train(jax.random.PRNGKey(0), num_steps=20)
    assert int(again.step) == 20
    leaves = zip(jax.tree.leaves(again.params), jax.tree.leaves(first.params), strict=True)
    assert all(np.array_equal(a, b) for a, b in leaves)


def test_evaluation_matches_a_numpy_recount(pool, trained):
    config, state, _, _ = trained
    key = jax.random.PRNGKey(7)
    result = evaluate_exploration(state.params, config, pool, key)
    nav_box = navigable_boxes(pool)
    preds, labels, fronts = [], [], []

    @jax.jit
    def frames_and_outputs(params, k):
        b = sample_exploration_frames(pool, k, 32, config.camera, config.sampling, nav_box, NET)
        return b, exploration_outputs(params, b.rgb, b.depth, NET)

    for i in range(2):  # 64 frames in batches of 32, as the evaluation draws them
        b, out = frames_and_outputs(state.params, jax.random.fold_in(key, i))
        preds.append(np.asarray(out))
        labels.append(np.asarray(b.labels))
        fronts.append(np.asarray(b.has_frontier))
    p, y, f = (np.concatenate(a).astype(np.float64) for a in (preds, labels, fronts))
    for j, name in enumerate(RANGE_NAMES):
        r = result["per_range"][name]
        assert r["frames"] == 64
        assert r["mae"] == pytest.approx(np.mean(np.abs(p[:, j] - y[:, j])), rel=1e-4, abs=1e-6)
        assert r["correlation"] == pytest.approx(np.corrcoef(p[:, j], y[:, j])[0, 1], abs=1e-3)
        assert r["constant_mae"] == pytest.approx(np.mean(np.abs(y[:, j] - y[:, j].mean())), abs=1e-5)
        assert r["frontier_share"] == pytest.approx(f[:, j].mean())
    assert result["mae"] == pytest.approx(np.mean(np.abs(p - y)), rel=1e-4)


def test_checkpoint_round_trip_and_refusals(tmp_path, trained):
    config, state, _, _ = trained
    path = save_exploration(tmp_path / "fe", state.params, NET, int(state.step), config)
    loaded = load_exploration(path)
    assert loaded.config == NET and loaded.step == 40
    rgb = jnp.full((2, RES, RES, 3), 90, jnp.uint8)
    depth = jnp.full((2, RES, RES), 2.0)
    np.testing.assert_array_equal(
        loaded.predict(rgb, depth), predict_exploration(state.params, rgb, depth, NET)
    )
    assert json.loads((path / "meta.json").read_text()) == {"format": 1, "model": "exploration", "step": 40}
    closeness = ClosenessConfig(resolution=RES, padding="SAME")
    other = save_closeness(tmp_path / "fo", init_closeness(closeness, jax.random.PRNGKey(0)), closeness)
    with pytest.raises(CheckpointError, match="holds a 'closeness' model, not 'exploration'"):
        load_exploration(other)
    (path / "exploration_config.json").write_text(json.dumps({"features": 32}))
    with pytest.raises(CheckpointError, match="do not match|mismatched"):
        load_exploration(path)


def test_yaml_config_and_the_command_refuse_bad_input(tmp_path, capsys):
    config = load_exploration_train_config(CONFIG, ["num_steps=10", "network.resolution=32"])
    assert config.num_steps == 10 and config.network.resolution == 32
    assert config.network.range_edges_deg == (-45.0, -15.0, 15.0, 45.0)
    assert config.sampling == ExplorationTrainConfig().sampling
    assert main(["--config", str(CONFIG), "--out", str(tmp_path / "run"), "network.label_scale=-1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "label_scale" in err[0]
    assert not (tmp_path / "run").exists()
