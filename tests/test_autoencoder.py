"""F_A: the network's shapes, the weighted MSE by hand, the target mask of rendered frames, a tiny training
run that lowers the loss, the evaluation against a NumPy recount, checkpoints (float32 and float16), the
entry point and the reconstruction picture."""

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
from longhot_mjx.agents.htp.autoencoder import (
    AutoencoderConfig,
    encode,
    init_autoencoder,
    load_autoencoder,
    num_params,
    read_autoencoder_config,
    reconstruct_and_encode,
    save_autoencoder,
)
from longhot_mjx.env.pool import build_pool
from longhot_mjx.errors import CheckpointError, ConfigError
from longhot_mjx.scenes import objects
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.training.autoencoder import (
    AutoencoderTrainConfig,
    load_autoencoder_train_config,
    main,
    make_autoencoder_train,
    weighted_mse,
)
from longhot_mjx.training.autoencoder_eval import evaluate_autoencoder, pixel_mask
from longhot_mjx.training.closeness_frames import SamplingConfig, frame_at, navigable_boxes, sample_frames

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "configs" / "train" / "autoencoder.yaml"
RES = 16
NET = AutoencoderConfig(resolution=RES, widths=(8, 16), blocks=(1, 1), latent=32, norm_groups=4)
TRAIN = AutoencoderTrainConfig(
    network=NET, batch_size=8, num_steps=30, steps_per_call=1, lr=3e-3, eval_frames=32, eval_batch=32
)


@pytest.fixture(scope="module")
def pool():
    return build_pool([tiny_episode()])


def test_shapes_batch_independence_and_config_checks():
    params = init_autoencoder(NET, jax.random.PRNGKey(0))
    rgb = jax.random.randint(jax.random.PRNGKey(1), (3, RES, RES, 3), 0, 256).astype(jnp.uint8)
    recon, z = jax.jit(reconstruct_and_encode, static_argnums=2)(params, rgb, NET)
    assert recon.shape == (3, RES, RES, 3) and recon.dtype == jnp.float32 and z.shape == (3, 32)
    assert float(recon.min()) >= 0 and float(recon.max()) <= 1
    # GroupNorm, not BatchNorm: a frame's latent does not depend on the other frames of its batch.
    others = rgb.at[1:].set(0)
    np.testing.assert_allclose(encode(params, others, NET)[0], z[0], rtol=1e-5, atol=1e-6)
    # The default (64 px, four stages of two blocks down to 4 x 4 x 128) without compiling it.
    default = AutoencoderConfig()
    shapes = jax.eval_shape(lambda k: init_autoencoder(default, k), jax.random.PRNGKey(0))
    out = jax.eval_shape(
        lambda p: reconstruct_and_encode(p, jnp.zeros((2, 64, 64, 3), jnp.uint8), default), shapes
    )
    assert out[0].shape == (2, 64, 64, 3) and out[1].shape == (2, 32) and default.bottleneck == 4
    enc = shapes["params"]["encoder"]
    assert sum(k.startswith("BasicBlock") for k in enc) == 8  # ResNet-18's 2 + 2 + 2 + 2 blocks
    assert enc["Dense_0"]["kernel"].shape == (4 * 4 * 128, 32)
    with pytest.raises(ValueError, match="multiple of 2 \\*\\* 4"):
        AutoencoderConfig(resolution=40)
    with pytest.raises(ConfigError, match="needs rgb"):
        encode(params, jnp.zeros((1, 32, 32, 3), jnp.uint8), NET)


def test_weighted_mse_by_hand():
    rgb = np.zeros((1, 2, 2, 3), np.uint8)
    rgb[0, 1, 1] = 255
    recon = np.zeros((1, 2, 2, 3), np.float32)
    recon[0, 0, 0] = 0.5  # error 0.25 per channel, a target pixel
    recon[0, 0, 1] = 0.1  # error 0.01 per channel
    recon[0, 1, 1] = 0.8  # error 0.04 per channel, a target pixel
    mask = np.array([[[True, False], [False, True]]])
    want = (2 * 3 * 0.25 + 3 * 0.01 + 2 * 3 * 0.04) / 12
    assert float(weighted_mse(jnp.asarray(recon), jnp.asarray(rgb), jnp.asarray(mask), 2.0)) == pytest.approx(
        want, rel=1e-5
    )
    plain = (3 * 0.25 + 3 * 0.01 + 3 * 0.04) / 12
    assert float(weighted_mse(recon, rgb, mask, 1.0)) == pytest.approx(plain, rel=1e-5)
    classes = jnp.array(
        [[[objects.CLASS_TARGET, objects.CLASS_WALL], [objects.CLASS_GOAL, objects.CLASS_CONTAINER]]]
    )
    classes = classes.astype(jnp.int8)
    np.testing.assert_array_equal(pixel_mask(classes, (objects.CLASS_TARGET,)), [[[1, 0], [0, 0]]])
    ids = AutoencoderTrainConfig(weighted_classes=("target", "goal")).class_ids
    np.testing.assert_array_equal(pixel_mask(classes, ids), [[[1, 0], [1, 0]]])
    with pytest.raises(ValueError, match="weighted_classes"):
        AutoencoderTrainConfig(weighted_classes=("wall",))


def test_frame_class_image_marks_the_target_in_view(pool):
    # The tiny flat: red target at (2, 1); from (1, 1) facing +x it fills the middle of the frame.
    cam = CameraConfig(RES, RES)
    frame = jax.jit(lambda hidden: frame_at(pool, 0, jnp.array([1.0, 1.0, 0.0]), hidden, cam))
    f = frame(jnp.zeros(4, bool))
    mask = np.asarray(f.classes == objects.CLASS_TARGET)
    assert f.classes.shape == (RES, RES) and f.classes.dtype == jnp.int8 and 0 < mask.sum() < RES * RES
    red = np.asarray(f.rgb, np.float64)[mask].mean(axis=0)  # the target's pixels are red on average
    assert red[0] > red[1] + 60 and red[0] > red[2] + 60
    # The three targets hidden (picked or delivered): no target pixel is left.
    assert not np.any(np.asarray(frame(jnp.array([1, 1, 1, 0], bool)).classes) == objects.CLASS_TARGET)


@pytest.fixture(scope="module")
def trained(pool):
    trainer = make_autoencoder_train(TRAIN, pool)
    state, history = trainer.train(jax.random.PRNGKey(0))
    return trainer, state, history


def test_a_few_training_steps_lower_the_loss(trained):
    _, state, history = trained
    assert int(state.step) == 30 and len(history) == 30
    first = history[0]["first_loss"]
    last = float(np.mean([h["loss"] for h in history[-5:]]))
    assert last < 0.7 * first, (first, last)
    assert all(math.isfinite(h["loss"]) for h in history) and history[0]["target_fraction"] >= 0


def test_evaluation_matches_a_numpy_recount(pool, trained):
    _, state, _ = trained
    key = jax.random.PRNGKey(7)
    ev = evaluate_autoencoder(state.params, TRAIN, pool, key)
    assert ev["frames"] == 32 and ev["target_weight"] == 2.0 and ev["weighted_classes"] == ["target"]
    nav_box = navigable_boxes(pool)

    @jax.jit
    def frames_and_reconstructions(params, key):
        b = sample_frames(pool, key, 32, TRAIN.camera, TRAIN.sampling, nav_box)
        return b, reconstruct_and_encode(params, b.rgb, NET)[0]

    b, recon = frames_and_reconstructions(state.params, jax.random.fold_in(key, 0))
    x = np.asarray(b.rgb, np.float64) / 255
    recon = np.asarray(recon, np.float64)
    mask = np.asarray(b.classes) == objects.CLASS_TARGET
    err = (recon - x) ** 2
    assert mask.any()
    assert ev["mse"] == pytest.approx(err.mean(), rel=1e-4)
    assert ev["weighted_mse"] == pytest.approx((np.where(mask, 2.0, 1.0)[..., None] * err).mean(), rel=1e-4)
    assert ev["target_mse"] == pytest.approx(err[mask].mean(), rel=1e-4)
    blind = (x - x.mean(axis=0)) ** 2
    assert ev["baseline_mse"] == pytest.approx(blind.mean(), rel=1e-3)
    assert ev["baseline_target_mse"] == pytest.approx(blind[mask].mean(), rel=1e-3)
    assert ev["target_pixel_fraction"] == pytest.approx(mask.mean())
    assert ev["frames_with_target"] == mask.any(axis=(1, 2)).sum()


def test_checkpoint_round_trip_float32_and_float16(tmp_path, trained):
    _, state, _ = trained
    rgb = jax.random.randint(jax.random.PRNGKey(3), (4, RES, RES, 3), 0, 256).astype(jnp.uint8)
    p32 = save_autoencoder(tmp_path / "f32", state.params, NET, 30, TRAIN, "float32")
    loaded = load_autoencoder(p32)
    assert loaded.config == NET and loaded.step == 30 and loaded.param_dtype == "float32"
    np.testing.assert_array_equal(loaded.encode(rgb), encode(state.params, rgb, NET))
    p16 = save_autoencoder(tmp_path / "f16", state.params, NET, 30, None, "float16")
    half = load_autoencoder(p16)
    assert half.param_dtype == "float16" and not (p16 / "train_config.json").exists()
    for a, b in zip(jax.tree.leaves(half.params), jax.tree.leaves(state.params), strict=True):
        assert a.dtype == jnp.float32
        np.testing.assert_array_equal(a, np.asarray(b).astype(np.float16).astype(np.float32))
    size = lambda p: sum(f.stat().st_size for f in (p / "params").rglob("*") if f.is_file())  # noqa: E731
    assert size(p16) < 0.75 * size(p32)
    assert float(jnp.max(jnp.abs(half.reconstruct(rgb) - loaded.reconstruct(rgb)))) < 0.05
    assert num_params(half.params) == num_params(state.params)

    # Damaged folders: one-line CheckpointErrors.
    meta = json.loads((p16 / "meta.json").read_text())
    (p16 / "meta.json").write_text(json.dumps({**meta, "param_dtype": "int8"}))
    with pytest.raises(CheckpointError, match="param_dtype"):
        load_autoencoder(p16)
    bad = tmp_path / "bad"
    shutil.copytree(p32, bad)
    cfg = json.loads((bad / "autoencoder_config.json").read_text())
    (bad / "autoencoder_config.json").write_text(json.dumps({**cfg, "widths": [8, 32]}))
    with pytest.raises(CheckpointError, match="do not match|mismatched"):
        load_autoencoder(bad)
    (bad / "autoencoder_config.json").write_text(json.dumps({**cfg, "resolution": 18}))
    with pytest.raises(CheckpointError, match="mismatched checkpoint config"):
        read_autoencoder_config(bad)
    with pytest.raises(CheckpointError, match="'closeness' model"):
        load_autoencoder(ROOT / "checkpoints" / "closeness_cpu")


def test_yaml_config_loads_with_overrides():
    cfg = load_autoencoder_train_config(CONFIG, ["num_steps=10", "network.widths=[8,16,32,64]"])
    assert cfg.network.widths == (8, 16, 32, 64) and cfg.network.blocks == (2, 2, 2, 2)
    assert cfg.network.latent == 32 and cfg.target_weight == 2.0 and cfg.weighted_classes == ("target",)
    assert cfg.camera.width_px == 64 and cfg.param_dtype == "float16" and cfg.split == "train"
    assert cfg.sampling == SamplingConfig(near_fraction=0.5)
    with pytest.raises(ConfigError, match="param_dtype"):
        load_autoencoder_train_config(CONFIG, ["param_dtype=int8"])


TINY = [
    "num_episodes=2",
    "val_episodes=2",
    "num_steps=2",
    "batch_size=2",
    "steps_per_call=1",
    f"network.resolution={RES}",
    "network.widths=[4,8]",
    "network.blocks=[1,1]",
    "eval_frames=4",
    "eval_batch=4",
    "workers=1",
]


@pytest.mark.slow
def test_entry_point_writes_checkpoint_metrics_and_a_picture(tmp_path, capsys):
    from longhot_mjx.viz import reconstructions

    out = tmp_path / "run"
    assert main(["--config", str(CONFIG), "--out", str(out), *TINY]) == 0
    printed = capsys.readouterr().out
    assert "step 2/2" in printed and "image-blind" in printed
    metrics = json.loads((out / "metrics.json").read_text())
    ev = metrics["evaluation"]
    assert metrics["model"] == "autoencoder" and ev["split"] == "val" and ev["frames"] == 4
    assert ev["param_dtype"] == "float16" and 0 < ev["mse"] < 1 and ev["baseline_mse"] > 0
    assert metrics["training"]["steps"] == 2 and metrics["provenance"]["command"][-1] == "workers=1"
    loaded = load_autoencoder(out / "checkpoint")
    assert loaded.step == 2 and loaded.config.widths == (4, 8) and loaded.param_dtype == "float16"

    png = tmp_path / "pic.png"
    args = ["--checkpoint", str(out / "checkpoint"), "--out", str(png), "--episodes", "1", "--examples", "2"]
    assert reconstructions.main([*args, "--min-target-pixels", "1"]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # A file of another kind at --out is refused, and so is a metrics.json of another model.
    (tmp_path / "notes.png").write_text("x")
    assert reconstructions.main([*args[:2], "--out", str(tmp_path / "notes.png")]) == 2
    other = tmp_path / "other"
    other.mkdir()
    (other / "metrics.json").write_text(json.dumps({"model": "closeness", "evaluation": {}}))
    assert main(["--config", str(CONFIG), "--out", str(other), *TINY]) == 2
    err = capsys.readouterr().err
    assert "reconstructions: error:" in err and "autoencoder: error:" in err and "F_A metrics" in err
    assert main(["--config", str(CONFIG), "--out", str(tmp_path / "x"), "batch_sise=8"]) == 2
    assert "batch_sise" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_shipped_checkpoint_loads_small_and_encodes():
    shipped = ROOT / "checkpoints" / "autoencoder_cpu"
    fa = load_autoencoder(shipped)
    assert fa.param_dtype == "float16" and fa.config.latent == 32 and fa.config.blocks == (2, 2, 2, 2)
    assert sum(f.stat().st_size for f in shipped.rglob("*") if f.is_file()) < 3_000_000
    metrics = json.loads((ROOT / "checkpoints" / "autoencoder_cpu.metrics.json").read_text())
    assert metrics["training"]["steps"] == fa.step and metrics["parameters"] == num_params(fa.params)
    ev = metrics["evaluation"]
    assert ev["mse"] < 0.5 * ev["baseline_mse"] and ev["target_mse"] < ev["baseline_target_mse"]
    z = fa.encode(jnp.zeros((1, 64, 64, 3), jnp.uint8))
    assert z.shape == (1, 32) and bool(jnp.all(jnp.isfinite(z)))
