"""F_O: labels, in-jit frames on the tiny flat, a tiny training run that must beat an image-blind
predictor, evaluation counts against a NumPy recount, and checkpoints."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envkit import tiny_episode
from longhot_mjx.agents.htp.closeness import (
    GOAL_OUTPUT,
    NUM_OUTPUTS,
    OUTPUT_NAMES,
    ClosenessConfig,
    closeness_distance,
    closeness_label,
    init_closeness,
    load_closeness,
    predict,
    save_closeness,
)
from longhot_mjx.env.pool import FAR, build_pool
from longhot_mjx.errors import CheckpointError, ConfigError
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.training.closeness_config import ClosenessTrainConfig, load_closeness_train_config
from longhot_mjx.training.closeness_frames import SamplingConfig, frame_at, navigable_boxes, sample_frames
from longhot_mjx.training.supervised import (
    closeness_loss,
    constant_baseline_loss,
    evaluate_closeness,
    make_closeness_train,
)

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "train" / "closeness.yaml"
RES = 16
CAM = CameraConfig(RES, RES)
SAMPLING = SamplingConfig()
NET = ClosenessConfig(
    resolution=RES, kernels=(4, 3, 3), strides=(2, 2, 1), channels=(16, 32, 16), features=64, padding="SAME"
)
# The tiny flat (tests/envkit.py): 8 m x 6 m, partition at x = 4 with a door for y in [2.5, 3.7]; targets
# red (2, 1), blue (2, 2), magenta (1, 5); container (3, 5); goal (6.5, 1.5).
RED, BLUE, MAGENTA, CONTAINER = 0, 1, 2, 8


@pytest.fixture(scope="module")
def pool():
    second = tiny_episode(
        episode_id="tiny-test-1",
        targets=[[6.0, 2.0], [2.0, 4.0], [1.5, 2.5]],
        target_colors=[3, 4, 5],
        container=[7.0, 4.5],
    )
    return build_pool([tiny_episode(), second])


@pytest.fixture(scope="module")
def frame(pool):
    return jax.jit(
        lambda ep, pose, hidden: frame_at(pool, ep, jnp.asarray(pose), jnp.asarray(hidden), CAM, SAMPLING)
    )


def test_label_function_on_hand_computed_distances():
    d = jnp.array([0.0, 1.0, 1.5, 2.5, 4.0, 5.0, 7.5])
    np.testing.assert_allclose(closeness_label(d), [1.0, 0.8, 0.7, 0.5, 0.2, 0.0, 0.0], atol=1e-6)
    seen = jnp.array([True, False, True, False, True, True, True])
    np.testing.assert_allclose(closeness_label(d, seen), [1.0, 0.0, 0.7, 0.0, 0.2, 0.0, 0.0], atol=1e-6)
    assert closeness_label(d).dtype == jnp.float32
    cfg = ClosenessConfig()
    assert math.isclose(cfg.threshold_distance, 1.5) and math.isclose(closeness_distance(0.2), 4.0)


def test_frame_labels_in_view_out_of_view_and_hidden(frame):
    no_hidden = np.zeros(4, bool)
    # At (1, 1) facing +x: red 1 m straight ahead, blue at 45 deg (the edge of the 90 deg view) at sqrt 2;
    # magenta and the container are behind the left edge; the goal is 5.52 m away.
    f = frame(0, [1.0, 1.0, 0.0], no_hidden)
    want = np.zeros(NUM_OUTPUTS)
    want[RED], want[BLUE] = 0.8, 1 - math.sqrt(2) / 5
    np.testing.assert_allclose(f.labels, want, atol=1e-5)
    assert f.seen.tolist() == [i in (RED, BLUE) for i in range(NUM_OUTPUTS)]
    assert f.present.tolist() == [
        i in (RED, BLUE, MAGENTA, CONTAINER, GOAL_OUTPUT) for i in range(NUM_OUTPUTS)
    ]
    assert float(f.distance[3]) == FAR and float(f.distance[GOAL_OUTPUT]) == pytest.approx(
        math.hypot(5.5, 0.5)
    )
    assert f.rgb.shape == (RES, RES, 3) and f.rgb.dtype == jnp.uint8 and f.depth.shape == (RES, RES, 1)

    # Red picked (hidden): not rendered, label 0, blue unchanged.
    f = frame(0, [1.0, 1.0, 0.0], np.array([True, False, False, False]))
    assert float(f.labels[RED]) == 0.0 and not bool(f.present[RED]) and float(f.distance[RED]) == FAR
    assert math.isclose(float(f.labels[BLUE]), 1 - math.sqrt(2) / 5, abs_tol=1e-5)

    # Facing -x: every object is behind the agent.
    f = frame(0, [1.0, 1.0, math.pi], no_hidden)
    assert not bool(jnp.any(f.seen)) and float(jnp.max(f.labels)) == 0.0

    # In the right room facing -y: the goal is 18 deg left of the axis at 1.58 m.
    f = frame(0, [6.0, 3.0, -math.pi / 2], no_hidden)
    want = np.zeros(NUM_OUTPUTS)
    want[GOAL_OUTPUT] = 1 - math.hypot(0.5, 1.5) / 5
    np.testing.assert_allclose(f.labels, want, atol=1e-5)

    # At (3, 1.5) facing +x the goal is 3.5 m straight ahead but behind the partition: label 0.
    f = frame(0, [3.0, 1.5, 0.0], no_hidden)
    assert float(f.distance[GOAL_OUTPUT]) == pytest.approx(3.5) and float(f.labels[GOAL_OUTPUT]) == 0.0


def test_outputs_follow_palette_colours_not_slots(frame):
    # Episode 1 has colours 3, 4, 5: its target 1 (orange, colour 4) stands at (2, 4), 1 m ahead of (1, 4).
    f = frame(1, [1.0, 4.0, 0.0], np.zeros(4, bool))
    assert OUTPUT_NAMES[4] == "orange"
    assert float(f.labels[4]) == pytest.approx(0.8, abs=1e-5)
    assert not bool(jnp.any(f.present[:3])) and float(jnp.max(f.labels[:3])) == 0.0


def test_geodesic_distance_option(pool):
    geo = SamplingConfig(distance="geodesic")
    f = jax.jit(lambda: frame_at(pool, 0, jnp.array([1.0, 1.0, 0.0]), jnp.zeros(4, bool), CAM, geo))()
    # Free straight line: the geodesic is the planar distance up to the grid's discretisation.
    assert float(f.labels[RED]) == pytest.approx(0.8, abs=0.03)
    # The goal is behind the partition: its geodesic (through the door) is longer than the 5.52 m line.
    assert float(f.distance[GOAL_OUTPUT]) > math.hypot(5.5, 0.5) + 0.5


@pytest.fixture(scope="module")
def sampler():
    return jax.jit(
        sample_frames, static_argnames=("batch_size", "camera", "sampling", "label_range", "layers")
    )


def test_batch_shapes_dtypes_invariants_and_determinism(pool, sampler):
    nb = navigable_boxes(pool)
    b = sampler(pool, jax.random.PRNGKey(0), 64, CAM, SAMPLING, nb)
    assert b.rgb.shape == (64, RES, RES, 3) and b.rgb.dtype == jnp.uint8
    assert b.depth.shape == (64, RES, RES, 1) and b.depth.dtype == jnp.float32
    for name in ("labels", "distance"):
        assert getattr(b, name).shape == (64, NUM_OUTPUTS) and getattr(b, name).dtype == jnp.float32
    assert b.seen.dtype == jnp.bool_ and b.present.dtype == jnp.bool_ and b.episode.dtype == jnp.int32
    labels, seen, present = np.asarray(b.labels), np.asarray(b.seen), np.asarray(b.present)
    assert labels.min() >= 0 and labels.max() <= 1
    assert not np.any(labels[~seen]) and not np.any(seen & ~present)
    np.testing.assert_allclose(labels[seen], np.maximum(1 - np.asarray(b.distance)[seen] / 5, 0), atol=1e-6)
    # Only the episode's colours can be present: 0-2 in episode 0, 3-5 in episode 1; the goal always.
    ep = np.asarray(b.episode)
    assert not present[ep == 0][:, 3:8].any() and not present[ep == 1][:, :3].any()
    assert present[:, GOAL_OUTPUT].all() and 0 < (ep == 1).mean() < 1
    # Every pose stands on a navigable cell, and frames near objects make a good share seen.
    p = np.asarray(b.pose)
    cells = np.floor((p[:, :2] - np.asarray(pool.grid_origin)[ep]) / pool.cell_size).astype(int)
    assert np.asarray(pool.navigable)[ep, cells[:, 1], cells[:, 0]].all()
    assert seen.any(axis=1).mean() > 0.4 and (labels >= 0.7).any()

    again = sampler(pool, jax.random.PRNGKey(0), 64, CAM, SAMPLING, nb)
    for a, c in zip(jax.tree.leaves(b), jax.tree.leaves(again), strict=True):
        np.testing.assert_array_equal(a, c)
    other = sampler(pool, jax.random.PRNGKey(1), 64, CAM, SAMPLING, nb)
    assert not np.array_equal(b.pose, other.pose)


def test_losses():
    labels = jnp.array([[0.0, 0.8]])
    logits = jnp.array([[0.0, math.log(4.0)]])  # p = 0.5, 0.8
    bce = -(math.log(0.5) + 0.8 * math.log(0.8) + 0.2 * math.log(0.2)) / 2
    assert float(closeness_loss(logits, labels, "bce")) == pytest.approx(bce, rel=1e-5)
    assert float(closeness_loss(logits, labels, "mse")) == pytest.approx(0.125, rel=1e-5)
    with pytest.raises(ConfigError, match="unknown closeness loss"):
        closeness_loss(logits, labels, "l1")


TRAIN = ClosenessTrainConfig(
    network=NET, batch_size=32, num_steps=600, steps_per_call=1, lr=3e-3, eval_frames=64, eval_batch=64
)


@pytest.fixture(scope="module")
def trained(pool):
    trainer = make_closeness_train(TRAIN, pool)
    state, history = trainer.train(jax.random.PRNGKey(0))
    return trainer, state, history


def test_tiny_run_beats_an_image_blind_predictor(pool, sampler, trained):
    trainer, state, history = trained
    assert int(state.step) == 600 and len(history) == 600
    first = history[0]["loss"]
    last = float(np.mean([h["loss"] for h in history[-100:]]))
    assert first == pytest.approx(math.log(2), abs=0.02)  # logits start near 0
    assert last < 0.4 * first
    # Learning each output's mean label gets ~0.21 without looking; the trained net must do clearly better.
    held = [sampler(pool, jax.random.PRNGKey(100 + i), 64, CAM, SAMPLING, trainer.nav_box) for i in range(6)]
    held = jax.tree.map(lambda *x: jnp.concatenate(x), *held)
    blind = constant_baseline_loss(held)
    p = np.clip(np.asarray(predict(state.params, held.rgb, held.depth, NET), np.float64), 1e-7, 1 - 1e-7)
    y = np.asarray(held.labels, np.float64)
    loss = float(np.mean(-(y * np.log(p) + (1 - y) * np.log1p(-p))))
    assert loss < 0.8 * blind, (loss, blind)


def test_evaluation_matches_a_numpy_recount(pool, sampler, trained):
    _, state, _ = trained
    key = jax.random.PRNGKey(7)
    ev = evaluate_closeness(state.params, TRAIN, pool, key)
    assert ev["frames"] == 64 and set(ev["per_type"]) == set(OUTPUT_NAMES)
    b = sampler(pool, jax.random.fold_in(key, 0), 64, CAM, SAMPLING, navigable_boxes(pool))
    pred = np.asarray(predict(state.params, b.rgb, b.depth, NET))
    labels, seen = np.asarray(b.labels), np.asarray(b.seen)
    yes, truth = pred >= 0.7, labels >= 0.7
    tp, fp, fn = (yes & truth).sum(), (yes & ~truth).sum(), (~yes & truth).sum()
    assert ev["mae"] == pytest.approx(np.abs(pred - labels).mean(), rel=1e-4)
    assert ev["mae_seen"] == pytest.approx(np.abs(pred - labels)[seen].mean(), rel=1e-4)
    assert ev["positives"] == tp + fn and ev["predicted_positives"] == tp + fp and tp + fn > 0
    assert ev["recall"] == pytest.approx(tp / (tp + fn))
    if tp + fp:
        assert ev["precision"] == pytest.approx(tp / (tp + fp))
    blue = ev["per_type"]["blue"]
    assert blue["positives"] == truth[:, BLUE].sum() and blue["seen"] == seen[:, BLUE].sum()
    assert ev["per_type"]["black"]["positives"] == 0 and ev["per_type"]["black"]["recall"] is None


def test_checkpoint_round_trip_gives_identical_predictions(tmp_path, pool, sampler, trained):
    trainer, state, _ = trained
    path = save_closeness(tmp_path / "ck", state.params, NET, int(state.step), TRAIN)
    assert sorted(p.name for p in path.iterdir()) == [
        "closeness_config.json",
        "meta.json",
        "params",
        "train_config.json",
    ]
    loaded = load_closeness(path)
    assert loaded.config == NET and loaded.step == 600
    b = sampler(pool, jax.random.PRNGKey(5), 64, CAM, SAMPLING, trainer.nav_box)
    out = loaded.predict(b.rgb, b.depth)
    assert out.shape == (64, NUM_OUTPUTS) and out.dtype == jnp.float32
    np.testing.assert_array_equal(out, predict(state.params, b.rgb, b.depth, NET))
    np.testing.assert_array_equal(out, loaded.predict(b.rgb, b.depth[..., 0]))
    # Saving again over the folder replaces it.
    save_closeness(path, loaded.params, NET, 601)
    assert load_closeness(path).step == 601 and not (path / "train_config.json").exists()


def zero_params(config: ClosenessConfig):
    shapes = jax.eval_shape(lambda k: init_closeness(config, k), jax.random.PRNGKey(0))
    return jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), shapes)


@pytest.fixture()
def saved(tmp_path):
    params = zero_params(NET)
    return save_closeness(tmp_path / "ck", params, NET, 3)


def test_corrupt_or_mismatched_checkpoints_raise(saved):
    with pytest.raises(CheckpointError, match="no checkpoint folder"):
        load_closeness(saved.parent / "missing")
    (saved / "meta.json").write_text("{ not json")
    with pytest.raises(CheckpointError, match="corrupt checkpoint file"):
        load_closeness(saved)
    (saved / "meta.json").write_text(json.dumps({"format": 1, "model": "nomap", "step": 3}))
    with pytest.raises(CheckpointError, match="not 'closeness'"):
        load_closeness(saved)
    (saved / "meta.json").write_text(json.dumps({"format": 1, "model": "closeness", "step": 3}))
    cfg = json.loads((saved / "closeness_config.json").read_text())
    (saved / "closeness_config.json").write_text(json.dumps(dict(cfg, features=128)))
    with pytest.raises(CheckpointError, match="arrays"):
        load_closeness(saved)
    (saved / "closeness_config.json").write_text(json.dumps(dict(cfg, featurez=64)))
    with pytest.raises(CheckpointError, match="mismatched checkpoint config.*featurez"):
        load_closeness(saved)
    (saved / "closeness_config.json").write_text(json.dumps(cfg))
    assert load_closeness(saved).step == 3
    for leaf in sorted((saved / "params").rglob("*")):
        if leaf.is_file() and leaf.stat().st_size > 0:
            leaf.write_bytes(b"\0" * 8)
    with pytest.raises(CheckpointError, match="arrays"):
        load_closeness(saved)
    shutil.rmtree(saved / "params")
    with pytest.raises(CheckpointError, match="params/ is missing"):
        load_closeness(saved)


def test_predict_rejects_frames_of_another_size():
    params = zero_params(NET)
    with pytest.raises(ConfigError, match="resolution 16"):
        predict(params, jnp.zeros((1, 32, 32, 3), jnp.uint8), jnp.zeros((1, 32, 32)), NET)


def test_yaml_config_loads_with_overrides():
    cfg = load_closeness_train_config(
        CONFIG, ["num_steps=10", "sampling.distance=geodesic", "network.resolution=32"]
    )
    assert cfg.network.resolution == 32 and cfg.camera.width_px == 32 and cfg.num_steps == 10
    assert cfg.sampling.distance == "geodesic" and cfg.network.kernels == (8, 4, 3)
    assert cfg.eval_sampling is cfg.sampling
    with pytest.raises(ConfigError, match="batch_sise"):
        load_closeness_train_config(CONFIG, ["batch_sise=3"])
    with pytest.raises(ConfigError, match="near_fraction"):
        load_closeness_train_config(None, ["sampling.near_fraction=1.5"])


def test_frame_rejects_a_wrong_hidden_mask(pool):
    with pytest.raises(ValueError, match=r"hidden must have shape \(4,\)"):
        frame_at(pool, 0, jnp.zeros(3), jnp.zeros(3, bool), CAM)
