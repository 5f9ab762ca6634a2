"""Training of HTP's auto-encoder F_A (paper supplement, "Pre-trained Encoder"), frames made inside `jit`.

Frames: `training.closeness_frames.sample_frames` on episodes of the training split (poses near objects or
uniform over the navigable cells, targets and the container hidden at random), rendered by the environment's
in-jit ray caster, so F_A sees what the agents see; a fresh batch every step. The renderer's class image
gives the target-object mask.

Loss (`weighted_mse`): the paper's weighted MSE, the mean over pixels and colour channels of
``w * (reconstruction - rgb / 255) ** 2`` with ``w = target_weight`` (lambda = 2) on pixels of the classes in
`weighted_classes` (default the targets; the container and the goal may be added) and 1 elsewhere. The
mean is over every pixel (not normalised by the weights' sum), so a frame with more target pixels weighs
more, which is the point of the weighting.

Training (`make_autoencoder_train`): Adam with gradient-norm clipping and optional cosine decay; a chunk of
`steps_per_call` steps is one jitted `lax.scan` (on a CPU use 1, as for F_O). Evaluation
(`training.autoencoder_eval.evaluate_autoencoder`): a fixed set of frames of held-out scenes (the val
split): the MSE over all pixels, the weighted MSE, the MSE over target pixels alone, and the MSE of the best
image-blind predictor (each pixel's mean over those frames) for scale.

Entry point (host):

  python -m longhot_mjx.training.autoencoder --config configs/train/autoencoder.yaml --out DIR [key=value ...]

trains, prints progress, writes ``DIR/checkpoint`` (`autoencoder.save_autoencoder`, parameters stored as
`param_dtype`) and ``DIR/metrics.json`` (the evaluation is of the parameters as stored). A picture of
reconstructions: ``python -m longhot_mjx.viz.reconstructions``.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, Literal

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from longhot_mjx.agents.htp.autoencoder import (
    MODEL,
    PARAM_DTYPES,
    AutoencoderConfig,
    cast_params,
    init_autoencoder,
    num_params,
    reconstruct_and_encode,
    save_autoencoder,
)
from longhot_mjx.checkpoint import open_checkpoint
from longhot_mjx.config import load_config, to_dict
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.errors import CheckpointError, LongHotError, OutputError
from longhot_mjx.files import (
    check_output_folder,
    check_replaceable,
    looks_like_json_object,
    read_json,
    write_json,
)
from longhot_mjx.render import raycast
from longhot_mjx.scenes import objects
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.training.autoencoder_eval import evaluate_autoencoder, pixel_mask
from longhot_mjx.training.closeness_frames import SamplingConfig, navigable_boxes, sample_frames

#: Classes that `weighted_classes` may name (the renderer's object classes).
WEIGHTABLE = ("target", "container", "goal")


@dataclasses.dataclass(frozen=True)
class AutoencoderTrainConfig:
    """One F_A training run; YAML twin ``configs/train/autoencoder.yaml``."""

    network: AutoencoderConfig = dataclasses.field(default_factory=AutoencoderConfig)
    sampling: SamplingConfig = dataclasses.field(default_factory=lambda: SamplingConfig(near_fraction=0.5))
    #: lambda of the weighted MSE, on the pixels of `weighted_classes` (paper: 2.0 on target objects).
    target_weight: float = 2.0
    weighted_classes: tuple[str, ...] = ("target",)
    #: Episodes: `sample_episodes(split, level, num_episodes, num_objects, episode_seed)`; `val_split` with
    #: `val_episodes` for evaluation (held-out scenes).
    split: str = "train"
    val_split: str = "val"
    level: str = "default"
    num_objects: int = 4
    num_episodes: int = 1000
    val_episodes: int = 200
    episode_seed: int = 0
    #: Processes for episode sampling and geodesic fields (results do not depend on it).
    workers: int = 1
    seed: int = 0
    batch_size: int = 128
    num_steps: int = 20000
    steps_per_call: int = 200
    lr: float = 1e-3
    lr_schedule: Literal["constant", "cosine"] = "cosine"
    max_grad_norm: float = 1.0
    eval_frames: int = 4096
    eval_batch: int = 256
    render_layers: int = raycast.DEFAULT_LAYERS
    #: Stop training (then save and evaluate) after this many seconds, if set.
    time_limit: float | None = None
    #: How the checkpoint stores the parameters (float16 halves it; loaded back as float32).
    param_dtype: str = "float16"

    def __post_init__(self) -> None:
        for name in ("num_objects", "num_episodes", "val_episodes", "workers", "batch_size", "num_steps"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("steps_per_call", "eval_frames", "eval_batch"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not 1 <= self.num_objects <= objects.K_MAX:
            raise ValueError(f"num_objects must be in 1..{objects.K_MAX}, got {self.num_objects}")
        if self.lr <= 0 or self.max_grad_norm <= 0 or self.target_weight <= 0:
            raise ValueError("lr, max_grad_norm and target_weight must be positive")
        bad = [c for c in self.weighted_classes if c not in WEIGHTABLE]
        if bad or len(set(self.weighted_classes)) != len(self.weighted_classes):
            raise ValueError(
                f"weighted_classes must be distinct names among {', '.join(WEIGHTABLE)}, "
                f"got {list(self.weighted_classes)}"
            )
        if not 1 <= self.render_layers <= raycast.MAX_LAYERS:
            raise ValueError(f"render_layers must be in 1..{raycast.MAX_LAYERS}, got {self.render_layers}")
        if self.time_limit is not None and self.time_limit <= 0:
            raise ValueError(f"time_limit must be positive, got {self.time_limit}")
        if self.param_dtype not in PARAM_DTYPES:
            raise ValueError(
                f"param_dtype must be one of {', '.join(PARAM_DTYPES)}, got {self.param_dtype!r}"
            )

    @property
    def camera(self) -> CameraConfig:
        """The camera of the frames: the network's resolution, the env's optics and depth clip."""
        r = self.network.resolution
        return CameraConfig(height_px=r, width_px=r)

    @property
    def class_ids(self) -> tuple[int, ...]:
        """The renderer's class ids (`objects.CLASS_*`) of `weighted_classes`."""
        return tuple(objects.CLASS_NAMES.index(c) for c in self.weighted_classes)


def load_autoencoder_train_config(
    path: str | os.PathLike | None = None, overrides: Iterable[str] = ()
) -> AutoencoderTrainConfig:
    """An `AutoencoderTrainConfig` from YAML (``configs/train/autoencoder.yaml``) and dotted overrides."""
    return load_config(AutoencoderTrainConfig, path, overrides)


# -- loss ----------------------------------------------------------------------------------------


def weighted_mse(recon: jax.Array, rgb: jax.Array, mask: jax.Array, weight: float = 2.0) -> jax.Array:
    """The paper's weighted MSE float32 (): mean over (B, R, R, 3) of ``w * (recon - rgb / 255) ** 2``.

    recon float32 (B, R, R, 3) in [0, 1]; rgb uint8 (B, R, R, 3); mask bool (B, R, R): ``w = weight`` there,
    1 elsewhere.
    """
    err = (recon - rgb.astype(jnp.float32) / 255.0) ** 2
    w = jnp.where(mask, jnp.float32(weight), jnp.float32(1.0))[..., None]
    return jnp.mean(w * err)


# -- training ------------------------------------------------------------------------------------


@struct.dataclass
class AutoencoderTrainState:
    """params, optimiser state, PRNG key and int32 () steps done."""

    params: Any
    opt_state: Any
    rng: jax.Array
    step: jax.Array


def make_optimizer(config: AutoencoderTrainConfig) -> optax.GradientTransformation:
    """Adam with global-norm clipping; constant or cosine-decayed learning rate over `num_steps`."""
    lr = config.lr
    if config.lr_schedule == "cosine":
        lr = optax.cosine_decay_schedule(config.lr, config.num_steps)
    return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.adam(lr))


@dataclasses.dataclass(frozen=True)
class AutoencoderTrainer:
    """The jitted functions of one run over a training pool (see `make_autoencoder_train`)."""

    config: AutoencoderTrainConfig
    pool: EpisodePool
    init: Callable[[jax.Array], AutoencoderTrainState]
    #: n -> jitted (state, pool, nav_box) -> (state, metrics of each step (n,)).
    steps: Callable[[int], Callable[..., tuple[AutoencoderTrainState, dict[str, jax.Array]]]]
    nav_box: jax.Array

    def train(
        self,
        rng: jax.Array,
        num_steps: int | None = None,
        callback: Callable[[dict[str, float]], None] | None = None,
        state: AutoencoderTrainState | None = None,
    ) -> tuple[AutoencoderTrainState, list[dict[str, float]]]:
        """Host loop of chunks up to `num_steps` (default the config's) or `time_limit`; a history row per
        chunk: ``step``, the chunk's mean ``loss`` and ``mse``, ``first_loss``, ``frames_per_second`` (wall
        clock; the first chunk's includes compilation)."""
        state = self.init(rng) if state is None else state
        total = self.config.num_steps if num_steps is None else int(num_steps)
        done, history, start = 0, [], time.perf_counter()
        limit = self.config.time_limit
        while done < total and (limit is None or time.perf_counter() - start < limit):
            n = min(self.config.steps_per_call, total - done)
            t0 = time.perf_counter()
            state, m = self.steps(n)(state, self.pool, self.nav_box)
            m = jax.device_get(m)
            dt = time.perf_counter() - t0
            done += n
            row = {
                "step": int(state.step),
                "loss": float(np.mean(m["loss"])),
                "mse": float(np.mean(m["mse"])),
                "first_loss": float(m["loss"][0]),
                "target_fraction": float(np.mean(m["target_fraction"])),
                "frames_per_second": n * self.config.batch_size / dt,
            }
            history.append(row)
            if callback is not None:
                callback(row)
        return state, history


def make_autoencoder_train(config: AutoencoderTrainConfig, pool: EpisodePool) -> AutoencoderTrainer:
    """The trainer of `config` on the episodes of `pool` (host: builds the jitted functions)."""
    cam, samp, net = config.camera, config.sampling, config.network
    tx = make_optimizer(config)
    nav_box = navigable_boxes(pool)
    ids = config.class_ids

    def init(rng: jax.Array) -> AutoencoderTrainState:
        k_init, k_run = jax.random.split(rng)
        params = init_autoencoder(net, k_init)
        return AutoencoderTrainState(params, tx.init(params), k_run, jnp.zeros((), jnp.int32))

    def loss_fn(params: Any, rgb: jax.Array, mask: jax.Array) -> tuple[jax.Array, jax.Array]:
        recon, _ = reconstruct_and_encode(params, rgb, net)
        mse = jnp.mean((recon - rgb.astype(jnp.float32) / 255.0) ** 2)
        return weighted_mse(recon, rgb, mask, config.target_weight), mse

    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    def one_step(pool: EpisodePool, nav_box: jax.Array):
        def step(state: AutoencoderTrainState, _) -> tuple[AutoencoderTrainState, dict[str, jax.Array]]:
            rng, key = jax.random.split(state.rng)
            batch = sample_frames(
                pool, key, config.batch_size, cam, samp, nav_box, layers=config.render_layers
            )
            mask = pixel_mask(batch.classes, ids)
            (loss, mse), grads = grad_fn(state.params, batch.rgb, mask)
            updates, opt_state = tx.update(grads, state.opt_state, state.params)
            params = optax.apply_updates(state.params, updates)
            metrics = {"loss": loss, "mse": mse, "target_fraction": jnp.mean(mask)}
            return AutoencoderTrainState(params, opt_state, rng, state.step + 1), metrics

        return step

    cache: dict[int, Callable] = {}

    def steps(n: int):
        if n not in cache:

            def run(state: AutoencoderTrainState, pool: EpisodePool, nav_box: jax.Array):
                return jax.lax.scan(one_step(pool, nav_box), state, None, length=n)

            cache[n] = jax.jit(run)
        return cache[n]

    return AutoencoderTrainer(config, pool, jax.jit(init), steps, nav_box)


# -- entry point (host) ---------------------------------------------------------------------------


def build_pools(config: AutoencoderTrainConfig) -> tuple[EpisodePool, EpisodePool]:
    """The training and validation pools of `config` (host; samples episodes and geodesic fields)."""
    from longhot_mjx.env.pool import build_pool
    from longhot_mjx.scenes.episodes import sample_episodes

    def pool(split: str, n: int) -> EpisodePool:
        eps = sample_episodes(split, config.level, n, config.num_objects, config.episode_seed, config.workers)
        return build_pool(eps, workers=config.workers)

    return pool(config.split, config.num_episodes), pool(config.val_split, config.val_episodes)


def check_outputs(out: str | os.PathLike) -> Path:
    """Check, before any work, that `out` can take the run: a writable folder where ``metrics.json`` is
    absent or an F_A metrics document and ``checkpoint`` absent or an F_A checkpoint (both are replaced).
    Raises `OutputError` / `CheckpointError` naming the problem."""
    out = check_output_folder(out)
    check_replaceable(out / "metrics.json", "F_A metrics document", _is_autoencoder_metrics)
    ckpt = out / "checkpoint"
    if ckpt.is_symlink() or ckpt.exists():
        try:
            open_checkpoint(ckpt, "model", MODEL)
        except CheckpointError as err:
            raise OutputError(
                f"{ckpt}: exists and is not an F_A checkpoint; refusing to replace it ({err})"
            ) from None
    return out


def _is_autoencoder_metrics(path: Path) -> bool:
    return looks_like_json_object(("model", "evaluation"))(path) and read_json(path).get("model") == MODEL


def run(
    config: AutoencoderTrainConfig, out: str | os.PathLike, command: Sequence[str] = ()
) -> dict[str, Any]:
    """Train F_A, evaluate it on the val pool, write ``out/checkpoint`` and ``out/metrics.json`` (host)."""
    from longhot_mjx import provenance

    out = check_outputs(out)
    t_start = time.perf_counter()
    print(f"device: {provenance.device()}", flush=True)
    train_pool, val_pool = build_pools(config)
    print(
        f"pools: {train_pool.size} {config.split} / {val_pool.size} {config.val_split} episodes "
        f"({time.perf_counter() - t_start:.1f} s)",
        flush=True,
    )
    trainer = make_autoencoder_train(config, train_pool)
    k_train, k_eval = jax.random.split(jax.random.PRNGKey(config.seed))

    def progress(row: dict[str, float]) -> None:
        first = row["step"] <= config.steps_per_call
        print(
            f"step {row['step']}/{config.num_steps} | loss {row['loss']:.5f} | mse {row['mse']:.5f} | "
            f"{row['frames_per_second']:.0f} frames/s" + (" (with compilation)" if first else ""),
            flush=True,
        )

    t0 = time.perf_counter()
    state, history = trainer.train(k_train, callback=progress)
    train_seconds = time.perf_counter() - t0
    path = save_autoencoder(
        out / "checkpoint", state.params, config.network, int(state.step), config, config.param_dtype
    )
    # Evaluate the parameters as the checkpoint stores them (rounded to param_dtype once).
    stored = cast_params(cast_params(state.params, config.param_dtype), "float32")
    t1 = time.perf_counter()
    evaluation = evaluate_autoencoder(stored, config, val_pool, k_eval)
    eval_seconds = time.perf_counter() - t1
    metrics = {
        "model": "autoencoder",
        "evaluation": {
            "split": config.val_split,
            "episodes": val_pool.size,
            "param_dtype": config.param_dtype,
            **evaluation,
        },
        "training": {
            "steps": int(state.step),
            "frames": int(state.step) * config.batch_size,
            "initial_loss": history[0]["first_loss"] if history else None,
            "final_loss": history[-1]["loss"] if history else None,
            "seconds": train_seconds,
            "last_chunk_frames_per_second": history[-1]["frames_per_second"] if history else None,
        },
        "eval_seconds": eval_seconds,
        "parameters": num_params(state.params),
        "checkpoint": "checkpoint",
        "checkpoint_bytes": sum(f.stat().st_size for f in path.rglob("*") if f.is_file()),
        "config": to_dict(config),
        "provenance": {
            "commit": provenance.commit(),
            "device": provenance.device(),
            "command": list(command),
            "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        },
    }
    write_json(out / "metrics.json", metrics)
    ev = evaluation
    print(
        f"eval on {ev['frames']} {config.val_split} frames: mse {ev['mse']:.5f} (image-blind "
        f"{ev['baseline_mse']:.5f}) | weighted {ev['weighted_mse']:.5f} | target pixels "
        f"{_fmt(ev['target_mse'])} (image-blind {_fmt(ev['baseline_target_mse'])})",
        flush=True,
    )
    return metrics


def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.5f}"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m longhot_mjx.training.autoencoder",
        description="Train HTP's auto-encoder F_A; write DIR/checkpoint and DIR/metrics.json.",
    )
    p.add_argument("--config", default=None, help="YAML config (e.g. configs/train/autoencoder.yaml)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("overrides", nargs="*", help="dotted overrides, e.g. num_steps=1000 network.widths=[8,16]")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; user errors print one line and return 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        config = load_autoencoder_train_config(args.config, args.overrides)
        run(config, args.out, ["python", "-m", "longhot_mjx.training.autoencoder", *argv])
    except LongHotError as err:
        print(f"autoencoder: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
