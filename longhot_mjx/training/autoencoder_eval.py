"""Evaluation of HTP's auto-encoder F_A on held-out frames, and the target-pixel mask (jittable parts and a
host loop; used by `training.autoencoder`).

`evaluate_autoencoder` draws a fixed set of frames of a pool (the val split's held-out scenes) exactly as the
training draws its own (`training.closeness_frames.sample_frames` with the run's sampling), and reports the
reconstruction errors on the [0, 1] colour scale: over all pixels, weighted as the training loss, over the
target pixels alone, and those of the best image-blind predictor (each pixel's mean colour over the same
frames) for scale.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx.agents.htp.autoencoder import AutoencoderConfig, reconstruct_and_encode
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.training.closeness_frames import SamplingConfig, navigable_boxes, sample_frames


def pixel_mask(classes: jax.Array, class_ids: Sequence[int]) -> jax.Array:
    """bool (B, R, R): pixels of the class image (B, R, R) whose class is one of `class_ids`."""
    return jnp.isin(classes, jnp.asarray(class_ids, classes.dtype))


@functools.partial(jax.jit, static_argnames=("batch_size", "camera", "sampling", "network", "layers", "ids"))
def _eval_sums(
    params: Any,
    pool: EpisodePool,
    nav_box: jax.Array,
    key: jax.Array,
    weight: jax.Array,
    batch_size: int,
    camera: CameraConfig,
    sampling: SamplingConfig,
    network: AutoencoderConfig,
    layers: int,
    ids: tuple[int, ...],
) -> dict[str, jax.Array]:
    """Sums over one evaluation batch: squared errors (all, weighted, target pixels), pixel counts, and the
    per-pixel sums of the frames and of their squares (for the image-blind predictor)."""
    batch = sample_frames(pool, key, batch_size, camera, sampling, nav_box, layers=layers)
    x = batch.rgb.astype(jnp.float32) / 255.0
    recon, _ = reconstruct_and_encode(params, batch.rgb, network)
    mask = pixel_mask(batch.classes, ids)
    err = jnp.sum((recon - x) ** 2, axis=-1)  # (B, R, R), summed over channels
    return {
        "sq_err": jnp.sum(err),
        "weighted_sq_err": jnp.sum(jnp.where(mask, weight, 1.0) * err),
        "target_sq_err": jnp.sum(jnp.where(mask, err, 0.0)),
        "target_pixels": jnp.sum(mask).astype(jnp.float32),
        "frames_with_target": jnp.sum(jnp.any(mask, axis=(1, 2))).astype(jnp.float32),
        "x_sum": jnp.sum(x, axis=0),
        "x2_sum": jnp.sum(x * x, axis=0),
        "target_x_sum": jnp.sum(jnp.where(mask[..., None], x, 0.0), axis=0),
        "target_x2_sum": jnp.sum(jnp.where(mask[..., None], x * x, 0.0), axis=0),
        "target_count": jnp.sum(mask, axis=0).astype(jnp.float32)[..., None],
    }


def evaluate_autoencoder(
    params: Any,
    config: Any,
    pool: EpisodePool,
    key: jax.Array,
    num_frames: int | None = None,
) -> dict[str, Any]:
    """Reconstruction errors of F_A on frames of `pool` drawn with `key` (host loop over jitted batches).

    `config`: the run's `training.autoencoder.AutoencoderTrainConfig` (network, sampling, camera, weighted
    classes and lambda, evaluation sizes).

    Batch i is ``sample_frames(pool, fold_in(key, i), eval_batch, ...)``; `num_frames` (default
    ``config.eval_frames``) is rounded up to whole batches. Errors are on the [0, 1] colour scale, averaged
    over pixels and channels: ``mse``, ``weighted_mse`` (the training loss), ``target_mse`` (target pixels
    only; None without any), and ``baseline_mse`` / ``baseline_target_mse``, those of predicting every
    pixel's mean colour over the same frames (an image-blind predictor), with the pixel counts behind them.
    """
    nav_box = navigable_boxes(pool)
    n = int(config.eval_frames if num_frames is None else num_frames)
    b = min(config.eval_batch, n)
    num_batches = -(-n // b)
    static = dict(
        batch_size=b,
        camera=config.camera,
        sampling=config.sampling,
        network=config.network,
        layers=config.render_layers,
        ids=config.class_ids,
    )
    total: dict[str, np.ndarray] = {}
    weight = jnp.float32(config.target_weight)
    for i in range(num_batches):
        out = jax.device_get(_eval_sums(params, pool, nav_box, jax.random.fold_in(key, i), weight, **static))
        for k, v in out.items():
            total[k] = total.get(k, 0.0) + np.asarray(v, np.float64)
    frames = num_batches * b
    values = frames * config.network.resolution**2 * 3
    tp = float(total["target_pixels"])
    # The image-blind predictor: each pixel's mean colour m over the frames. Its squared error summed over
    # frames is sum(x^2) - 2 m sum(x) + m^2 count, over every pixel and over the target pixels alone.
    m = total["x_sum"] / frames
    blind = np.sum(total["x2_sum"] - m * total["x_sum"])
    blind_target = np.sum(
        total["target_x2_sum"] - 2 * m * total["target_x_sum"] + m * m * total["target_count"]
    )
    return {
        "frames": frames,
        "mse": float(total["sq_err"]) / values,
        "weighted_mse": float(total["weighted_sq_err"]) / values,
        "target_mse": float(total["target_sq_err"]) / (3 * tp) if tp > 0 else None,
        "baseline_mse": float(blind) / values,
        "baseline_target_mse": float(blind_target) / (3 * tp) if tp > 0 else None,
        "target_pixel_fraction": tp / (frames * config.network.resolution**2),
        "frames_with_target": int(total["frames_with_target"]),
        "target_weight": config.target_weight,
        "weighted_classes": list(config.weighted_classes),
    }


__all__ = ["evaluate_autoencoder", "pixel_mask"]
