"""Supervised training of HTP's object-closeness predictor F_O (paper §3.1.2), data made inside `jit`.

The run's settings: `training.closeness_config.ClosenessTrainConfig` (YAML twin
``configs/train/closeness.yaml``). Frames and labels: `training.closeness_frames` (sampled poses, hidden
objects, rendered in-jit, labels ``max(1 - d / 5, 0)`` for shown objects).

Loss: binary cross-entropy of the logits against the soft labels (``loss: bce``, default). Its expected
value is minimised at p = E[label | image], like MSE, but its gradient does not vanish where the sigmoid
saturates (the ~90% of outputs whose label is 0 push the logits far negative, where MSE's gradient is
~p(1-p) small and a later visible object would be learnt slowly); ``loss: mse`` is available.

Training (`make_closeness_train`): Adam (gradient-norm clipping, optional cosine decay); a chunk of
`steps_per_call` steps, each sampling a fresh batch, runs as one jitted `lax.scan` (on a CPU use 1:
XLA:CPU runs convolution gradients inside a loop ~3x slower, measured on the tiny flat). Evaluation
(`evaluate_closeness`): a fixed set of frames from held-out episodes (the val split), MAE (over all
outputs and over the seen ones) and precision / recall / F1 of the decision "score >= F_O^th" against
"label >= 0.7", overall and per object type.

Entry point (host):

  python -m longhot_mjx.training.supervised --config configs/train/closeness.yaml --out DIR [key=value ...]

trains, prints progress, writes ``DIR/checkpoint`` (`closeness.save_closeness`) and ``DIR/metrics.json``;
``--compare CKPT`` (repeatable) also scores other F_O checkpoints on the same val frames
(`training.closeness_compare`).
Host-only: `ClosenessTrainer.train`, `evaluate_closeness`, `build_pools`, `main`.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from longhot_mjx.agents.htp.closeness import (
    NUM_OUTPUTS,
    OUTPUT_NAMES,
    ClosenessConfig,
    closeness_logits,
    init_closeness,
    save_closeness,
)
from longhot_mjx.config import to_dict
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.errors import ConfigError, LongHotError
from longhot_mjx.files import write_json
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.training.closeness_compare import check_comparable, compare_closeness, comparison_lines
from longhot_mjx.training.closeness_config import ClosenessTrainConfig, load_closeness_train_config
from longhot_mjx.training.closeness_frames import (
    ClosenessBatch,
    SamplingConfig,
    navigable_boxes,
    sample_frames,
)

# -- training ------------------------------------------------------------------------------------


def closeness_loss(logits: jax.Array, labels: jax.Array, kind: str = "bce") -> jax.Array:
    """Mean loss float32 () of logits (B, 10) against labels (B, 10): "bce" (soft-label) or "mse"."""
    if kind == "bce":
        return jnp.mean(optax.sigmoid_binary_cross_entropy(logits, labels))
    if kind == "mse":
        return jnp.mean((jax.nn.sigmoid(logits) - labels) ** 2)
    raise ConfigError(f"unknown closeness loss {kind!r}; known: bce, mse")


@struct.dataclass
class ClosenessTrainState:
    """params, optimiser state, PRNG key and int32 () steps done."""

    params: Any
    opt_state: Any
    rng: jax.Array
    step: jax.Array


def make_optimizer(config: ClosenessTrainConfig) -> optax.GradientTransformation:
    """Adam with global-norm clipping; constant or cosine-decayed learning rate over `num_steps`."""
    lr = config.lr
    if config.lr_schedule == "cosine":
        lr = optax.cosine_decay_schedule(config.lr, config.num_steps)
    return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.adam(lr))


@dataclasses.dataclass(frozen=True)
class ClosenessTrainer:
    """The functions of one run over a training pool (see `make_closeness_train`)."""

    config: ClosenessTrainConfig
    pool: EpisodePool
    init: Callable[[jax.Array], ClosenessTrainState]
    #: (state, pool, nav_box) -> (state, metrics (n,)) for n steps, jitted per n.
    steps: Callable[[int], Callable[..., tuple[ClosenessTrainState, dict[str, jax.Array]]]]
    nav_box: jax.Array

    def train(
        self,
        rng: jax.Array,
        num_steps: int | None = None,
        callback: Callable[[dict[str, float]], None] | None = None,
        state: ClosenessTrainState | None = None,
    ) -> tuple[ClosenessTrainState, list[dict[str, float]]]:
        """Host loop of chunks up to `num_steps` (default the config's); one history row per chunk.

        Rows: ``step``, mean ``loss`` and ``mae`` of the chunk, ``steps_per_second`` and
        ``frames_per_second`` (wall clock; the first chunk's include compilation).
        """
        state = self.init(rng) if state is None else state
        total = self.config.num_steps if num_steps is None else int(num_steps)
        done, history = 0, []
        start = time.perf_counter()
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
                "mae": float(np.mean(m["mae"])),
                "first_loss": float(m["loss"][0]),
                "steps_per_second": n / dt,
                "frames_per_second": n * self.config.batch_size / dt,
            }
            history.append(row)
            if callback is not None:
                callback(row)
        return state, history


def make_closeness_train(config: ClosenessTrainConfig, pool: EpisodePool) -> ClosenessTrainer:
    """The trainer of `config` on the episodes of `pool` (host: builds the jitted functions)."""
    cam, samp, net = config.camera, config.sampling, config.network
    tx = make_optimizer(config)
    nav_box = navigable_boxes(pool)

    def init(rng: jax.Array) -> ClosenessTrainState:
        k_init, k_run = jax.random.split(rng)
        params = init_closeness(net, k_init)
        return ClosenessTrainState(params, tx.init(params), k_run, jnp.zeros((), jnp.int32))

    def loss_fn(params: Any, batch: ClosenessBatch) -> tuple[jax.Array, jax.Array]:
        logits = closeness_logits(params, batch.rgb, batch.depth, net)
        mae = jnp.mean(jnp.abs(jax.nn.sigmoid(logits) - batch.labels))
        return closeness_loss(logits, batch.labels, config.loss), mae

    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    def one_step(pool: EpisodePool, nav_box: jax.Array):
        def step(state: ClosenessTrainState, _) -> tuple[ClosenessTrainState, dict[str, jax.Array]]:
            rng, key = jax.random.split(state.rng)
            batch = sample_frames(
                pool, key, config.batch_size, cam, samp, nav_box, net.label_range, config.render_layers
            )
            (loss, mae), grads = grad_fn(state.params, batch)
            updates, opt_state = tx.update(grads, state.opt_state, state.params)
            params = optax.apply_updates(state.params, updates)
            metrics = {
                "loss": loss,
                "mae": mae,
                "grad_norm": optax.tree.norm(grads),
                "label_mean": jnp.mean(batch.labels),
                "seen_fraction": jnp.mean(jnp.any(batch.seen, axis=-1)),
            }
            return ClosenessTrainState(params, opt_state, rng, state.step + 1), metrics

        return step

    cache: dict[int, Callable] = {}

    def steps(n: int):
        if n not in cache:

            def run(state: ClosenessTrainState, pool: EpisodePool, nav_box: jax.Array):
                return jax.lax.scan(one_step(pool, nav_box), state, None, length=n)

            cache[n] = jax.jit(run)
        return cache[n]

    return ClosenessTrainer(
        config=config,
        pool=pool,
        init=jax.jit(init),
        steps=steps,
        nav_box=nav_box,
    )


# -- evaluation ----------------------------------------------------------------------------------


def _ratio(num: float, den: float) -> float | None:
    return float(num / den) if den > 0 else None


def _f1(p: float | None, r: float | None) -> float | None:
    if p is None or r is None:
        return None
    return 0.0 if p + r == 0 else 2 * p * r / (p + r)


def _summary(s: dict[str, np.ndarray]) -> dict[str, Any]:
    """Metrics of summed counts (scalars or per-output arrays already reduced)."""
    p = _ratio(s["tp"], s["tp"] + s["fp"])
    r = _ratio(s["tp"], s["tp"] + s["fn"])
    return {
        "mae": _ratio(s["abs_err"], s["n"]),
        "mae_seen": _ratio(s["abs_err_seen"], s["n_seen"]),
        "precision": p,
        "recall": r,
        "f1": _f1(p, r),
        "positives": int(s["tp"] + s["fn"]),
        "predicted_positives": int(s["tp"] + s["fp"]),
        "seen": int(s["n_seen"]),
        "frames": int(s["n"]),
    }


@functools.partial(jax.jit, static_argnames=("batch_size", "camera", "sampling", "network", "layers"))
def _eval_sums(
    params: Any,
    pool: EpisodePool,
    nav_box: jax.Array,
    key: jax.Array,
    batch_size: int,
    camera: CameraConfig,
    sampling: SamplingConfig,
    network: ClosenessConfig,
    layers: int,
) -> dict[str, jax.Array]:
    """Per-output sums float32 (10,) of one evaluation batch (errors, counts, decision outcomes)."""
    batch = sample_frames(pool, key, batch_size, camera, sampling, nav_box, network.label_range, layers)
    pred = jax.nn.sigmoid(closeness_logits(params, batch.rgb, batch.depth, network))
    err = jnp.abs(pred - batch.labels)
    yes, truth = pred >= network.threshold, batch.labels >= network.threshold
    return {
        "abs_err": jnp.sum(err, axis=0),
        "n": jnp.full(NUM_OUTPUTS, batch_size, jnp.float32),
        "abs_err_seen": jnp.sum(jnp.where(batch.seen, err, 0.0), axis=0),
        "n_seen": jnp.sum(batch.seen, axis=0).astype(jnp.float32),
        "tp": jnp.sum(yes & truth, axis=0).astype(jnp.float32),
        "fp": jnp.sum(yes & ~truth, axis=0).astype(jnp.float32),
        "fn": jnp.sum(~yes & truth, axis=0).astype(jnp.float32),
    }


def evaluate_closeness(
    params: Any,
    config: ClosenessTrainConfig,
    pool: EpisodePool,
    key: jax.Array,
    num_frames: int | None = None,
) -> dict[str, Any]:
    """Metrics of F_O on frames of `pool` drawn with `key` (host loop over jitted batches).

    Batch i is ``sample_frames(pool, fold_in(key, i), eval_batch, ...)`` with `config.eval_sampling`;
    ``num_frames`` (default ``config.eval_frames``) is rounded up to whole batches. Returns ``mae`` (all
    outputs), ``mae_seen`` (outputs whose object the frame shows), ``precision``, ``recall`` and ``f1`` of
    "score >= threshold" against "label >= threshold" (micro over outputs; None where undefined), the
    counts behind them, and the same under ``per_type[name]`` for each output of `OUTPUT_NAMES`.
    """
    nav_box = navigable_boxes(pool)
    n = int(config.eval_frames if num_frames is None else num_frames)
    b = min(config.eval_batch, n)
    num_batches = -(-n // b)
    static = dict(
        batch_size=b,
        camera=config.camera,
        sampling=config.eval_sampling,
        network=config.network,
        layers=config.render_layers,
    )
    total = {k: np.zeros(NUM_OUTPUTS, np.float64) for k in _SUM_KEYS}
    for i in range(num_batches):
        out = jax.device_get(_eval_sums(params, pool, nav_box, jax.random.fold_in(key, i), **static))
        for k, v in out.items():
            total[k] += np.asarray(v, np.float64)
    result = _summary({k: v.sum() for k, v in total.items()})
    result["frames"] = num_batches * b
    result["threshold"] = config.network.threshold
    result["per_type"] = {
        name: _summary({k: v[j] for k, v in total.items()}) for j, name in enumerate(OUTPUT_NAMES)
    }
    return result


_SUM_KEYS = ("abs_err", "n", "abs_err_seen", "n_seen", "tp", "fp", "fn")


def constant_baseline_loss(batch: ClosenessBatch, kind: str = "bce") -> float:
    """The loss of the best image-blind predictor on `batch`: each output's mean label (host)."""
    labels = jnp.asarray(batch.labels)
    p = jnp.clip(jnp.mean(labels, axis=0, keepdims=True), 1e-6, 1 - 1e-6)
    logits = jnp.broadcast_to(jnp.log(p) - jnp.log1p(-p), labels.shape)
    return float(closeness_loss(logits, labels, kind))


# -- entry point (host) ---------------------------------------------------------------------------


def build_pools(config: ClosenessTrainConfig) -> tuple[EpisodePool, EpisodePool]:
    """The training and validation pools of `config` (host; samples episodes and geodesic fields)."""
    from longhot_mjx.env.pool import build_pool
    from longhot_mjx.scenes.episodes import sample_episodes

    def pool(split: str, n: int) -> EpisodePool:
        eps = sample_episodes(split, config.level, n, config.num_objects, config.episode_seed, config.workers)
        return build_pool(eps, workers=config.workers)

    return pool(config.split, config.num_episodes), pool(config.val_split, config.val_episodes)


def run(
    config: ClosenessTrainConfig,
    out: str | os.PathLike,
    command: Sequence[str] = (),
    compare: Sequence[str | os.PathLike] = (),
) -> dict[str, Any]:
    """Train F_O, evaluate it (and the F_O checkpoints of `compare`, on the same frames) on the val pool,
    write ``out/checkpoint`` and ``out/metrics.json`` (host)."""
    from longhot_mjx import provenance

    check_comparable(compare, config.network)
    out = Path(out)
    t_start = time.perf_counter()
    print(f"device: {provenance.device()}", flush=True)
    train_pool, val_pool = build_pools(config)
    print(
        f"pools: {train_pool.size} {config.split} / {val_pool.size} {config.val_split} episodes "
        f"({time.perf_counter() - t_start:.1f} s)",
        flush=True,
    )
    trainer = make_closeness_train(config, train_pool)
    root = jax.random.PRNGKey(config.seed)
    k_train, k_eval = jax.random.split(root)

    def progress(row: dict[str, float]) -> None:
        first = row["step"] <= config.steps_per_call
        print(
            f"step {row['step']}/{config.num_steps} | loss {row['loss']:.4f} | mae {row['mae']:.4f} | "
            f"{row['steps_per_second']:.1f} steps/s | {row['frames_per_second']:.0f} frames/s"
            + (" (with compilation)" if first else ""),
            flush=True,
        )

    t0 = time.perf_counter()
    state, history = trainer.train(k_train, callback=progress)
    train_seconds = time.perf_counter() - t0
    save_closeness(out / "checkpoint", state.params, config.network, int(state.step), config)
    t1 = time.perf_counter()
    evaluation = evaluate_closeness(state.params, config, val_pool, k_eval)
    comparison = compare_closeness(compare, config, val_pool, k_eval, evaluation, evaluate_closeness)
    eval_seconds = time.perf_counter() - t1
    metrics = {
        "model": "closeness",
        "evaluation": {
            "split": config.val_split,
            "episodes": val_pool.size,
            "sampling": to_dict(config.eval_sampling),
            **evaluation,
        },
        "training": {
            "steps": int(state.step),
            "frames": int(state.step) * config.batch_size,
            "initial_loss": history[0]["first_loss"] if history else None,
            "final_loss": history[-1]["loss"] if history else None,
            "seconds": train_seconds,
            # The first chunk's rate includes compilation; the last one's is the steady rate.
            "last_chunk_frames_per_second": history[-1]["frames_per_second"] if history else None,
        },
        **({"comparison": comparison} if compare else {}),
        "eval_seconds": eval_seconds,
        "checkpoint": "checkpoint",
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
        f"eval on {ev['frames']} {config.val_split} frames: mae {ev['mae']:.4f} | mae_seen "
        f"{_fmt(ev['mae_seen'])} | precision {_fmt(ev['precision'])} | recall {_fmt(ev['recall'])} | "
        f"f1 {_fmt(ev['f1'])} (score >= {config.network.threshold})",
        flush=True,
    )
    for line in comparison_lines(comparison):
        print(line, flush=True)
    return metrics


def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.3f}"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m longhot_mjx.training.supervised",
        description="Train HTP's object-closeness predictor F_O; write DIR/checkpoint and DIR/metrics.json.",
    )
    p.add_argument("--config", default=None, help="YAML config (e.g. configs/train/closeness.yaml)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("overrides", nargs="*", help="dotted overrides, e.g. num_steps=1000 network.resolution=64")
    p.add_argument(
        "--compare", action="append", default=[], metavar="CKPT", help="also score this F_O on the val frames"
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; user errors print one line and return 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        config = load_closeness_train_config(args.config, args.overrides)
        run(config, args.out, ["python", "-m", "longhot_mjx.training.supervised", *argv], args.compare)
    except LongHotError as err:
        print(f"supervised: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
