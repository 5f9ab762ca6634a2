"""Supervised training of HTP's exploration-score predictor F_E, CNN variant (paper §3.2), data made
inside `jit`.

Frames and labels: `training.exploration_frames` (sampled poses on the episodes of the training split,
hidden objects, rendered in-jit; three labels ``max(max_o (d_ao - d_fo) / 5, 0)`` for the farthest frontier
of each angle range). Loss: the mean squared error of the three outputs (a regression: the labels are not
bounded by 1, `agents.htp.exploration`).

Training (`make_exploration_train`): Adam (gradient-norm clipping, optional cosine decay); a chunk of
`steps_per_call` steps, each sampling a fresh batch, runs as one jitted `lax.scan` (on a CPU use 1, as for
F_O: XLA:CPU runs convolution gradients inside a loop ~3x slower). Evaluation (`evaluate_exploration`): a
fixed set of frames from held-out episodes (the val split): per range the MAE, the Pearson correlation of
predictions and labels, the MAE of the best constant (the val labels' mean; what a network that ignores
the image could reach at best), the mean label and the share of frames with a frontier in the range.

Entry point (host):

  python -m longhot_mjx.training.exploration --config configs/train/exploration.yaml --out DIR [key=value ...]

trains, prints progress, writes ``DIR/checkpoint`` (`exploration.save_exploration`) and ``DIR/metrics.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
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

from longhot_mjx.agents.htp.exploration import (
    NUM_RANGES,
    RANGE_NAMES,
    ExplorationConfig,
    exploration_outputs,
    init_exploration,
    save_exploration,
)
from longhot_mjx.config import load_config, to_dict
from longhot_mjx.env.pool import EpisodePool
from longhot_mjx.errors import LongHotError
from longhot_mjx.files import write_json
from longhot_mjx.render import raycast
from longhot_mjx.scenes import objects
from longhot_mjx.scenes.camera import CameraConfig
from longhot_mjx.training.closeness_frames import SamplingConfig, navigable_boxes
from longhot_mjx.training.exploration_frames import ExplorationBatch, sample_exploration_frames
from longhot_mjx.training.supervised import build_pools


def _default_sampling() -> SamplingConfig:
    # Exploring agents stand anywhere: most poses uniform, some near an object (F_O's sampler).
    return SamplingConfig(near_fraction=0.2)


@dataclasses.dataclass(frozen=True)
class ExplorationTrainConfig:
    """One F_E training run; YAML twin ``configs/train/exploration.yaml``."""

    network: ExplorationConfig = dataclasses.field(default_factory=ExplorationConfig)
    sampling: SamplingConfig = dataclasses.field(default_factory=_default_sampling)
    #: Episodes: `sample_episodes(split, level, num_episodes, num_objects, episode_seed)`, and the same of
    #: `val_split` with `val_episodes` for evaluation (held-out scenes).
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
    batch_size: int = 256
    num_steps: int = 20000
    #: Steps per jitted call (one `lax.scan`); progress is printed between calls.
    steps_per_call: int = 200
    lr: float = 3e-4
    lr_schedule: Literal["constant", "cosine"] = "cosine"
    max_grad_norm: float = 1.0
    eval_frames: int = 8192
    eval_batch: int = 512
    #: Non-wall objects the ray caster tests per column (`raycast.render`'s `layers`).
    render_layers: int = raycast.DEFAULT_LAYERS
    #: Stop training (then save and evaluate) after this many seconds, if set (short spells).
    time_limit: float | None = None

    def __post_init__(self) -> None:
        for name in ("num_episodes", "val_episodes", "workers", "batch_size", "num_steps"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        for name in ("steps_per_call", "eval_frames", "eval_batch"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not 1 <= self.num_objects <= objects.K_MAX:
            raise ValueError(f"num_objects must be in 1..{objects.K_MAX}, got {self.num_objects}")
        if self.lr <= 0 or self.max_grad_norm <= 0:
            raise ValueError("lr and max_grad_norm must be positive")
        if self.time_limit is not None and not self.time_limit > 0:
            raise ValueError(f"time_limit must be positive (or null), got {self.time_limit}")
        if not 1 <= self.render_layers <= raycast.MAX_LAYERS:
            raise ValueError(f"render_layers must be in 1..{raycast.MAX_LAYERS}, got {self.render_layers}")

    @property
    def camera(self) -> CameraConfig:
        """The camera of the frames: the network's resolution and depth clip, the env's optics."""
        r = self.network.resolution
        return CameraConfig(height_px=r, width_px=r, max_depth=self.network.max_depth)


def load_exploration_train_config(
    path: str | os.PathLike | None = None, overrides: Iterable[str] = ()
) -> ExplorationTrainConfig:
    """An `ExplorationTrainConfig` from YAML (``configs/train/exploration.yaml``) and dotted overrides."""
    return load_config(ExplorationTrainConfig, path, overrides)


# -- training ------------------------------------------------------------------------------------


def exploration_loss(outputs: jax.Array, labels: jax.Array) -> jax.Array:
    """Mean squared error float32 () of outputs (B, 3) against labels (B, 3)."""
    return jnp.mean((outputs - labels) ** 2)


@struct.dataclass
class ExplorationTrainState:
    """params, optimiser state, PRNG key and int32 () steps done."""

    params: Any
    opt_state: Any
    rng: jax.Array
    step: jax.Array


def make_optimizer(config: ExplorationTrainConfig) -> optax.GradientTransformation:
    """Adam with global-norm clipping; constant or cosine-decayed learning rate over `num_steps`."""
    lr = config.lr
    if config.lr_schedule == "cosine":
        lr = optax.cosine_decay_schedule(config.lr, config.num_steps)
    return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), optax.adam(lr))


@dataclasses.dataclass(frozen=True)
class ExplorationTrainer:
    """The functions of one run over a training pool (see `make_exploration_train`)."""

    config: ExplorationTrainConfig
    pool: EpisodePool
    init: Callable[[jax.Array], ExplorationTrainState]
    #: n -> jitted (state, pool, nav_box) -> (state, metrics of each step (n,)).
    steps: Callable[[int], Callable[..., tuple[ExplorationTrainState, dict[str, jax.Array]]]]
    nav_box: jax.Array

    def train(
        self,
        rng: jax.Array,
        num_steps: int | None = None,
        callback: Callable[[dict[str, float]], None] | None = None,
        state: ExplorationTrainState | None = None,
    ) -> tuple[ExplorationTrainState, list[dict[str, float]]]:
        """Host loop of chunks up to `num_steps` (default the config's, within ``time_limit``); one history
        row per chunk: ``step``, the chunk's mean ``loss`` and ``mae``, its first step's ``first_loss``,
        ``frames_per_second`` (wall clock; the first chunk's includes compilation)."""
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
                "label_mean": float(np.mean(m["label_mean"])),
                "frames_per_second": n * self.config.batch_size / dt,
            }
            history.append(row)
            if callback is not None:
                callback(row)
        return state, history


def make_exploration_train(config: ExplorationTrainConfig, pool: EpisodePool) -> ExplorationTrainer:
    """The trainer of `config` on the episodes of `pool` (host: builds the jitted functions)."""
    cam, samp, net = config.camera, config.sampling, config.network
    tx = make_optimizer(config)
    nav_box = navigable_boxes(pool)

    def init(rng: jax.Array) -> ExplorationTrainState:
        k_init, k_run = jax.random.split(rng)
        params = init_exploration(net, k_init)
        return ExplorationTrainState(params, tx.init(params), k_run, jnp.zeros((), jnp.int32))

    def loss_fn(params: Any, batch: ExplorationBatch) -> tuple[jax.Array, jax.Array]:
        out = exploration_outputs(params, batch.rgb, batch.depth, net)
        return exploration_loss(out, batch.labels), jnp.mean(jnp.abs(out - batch.labels))

    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    def one_step(pool: EpisodePool, nav_box: jax.Array):
        def step(state: ExplorationTrainState, _) -> tuple[ExplorationTrainState, dict[str, jax.Array]]:
            rng, key = jax.random.split(state.rng)
            batch = sample_exploration_frames(
                pool, key, config.batch_size, cam, samp, nav_box, net, config.render_layers
            )
            (loss, mae), grads = grad_fn(state.params, batch)
            updates, opt_state = tx.update(grads, state.opt_state, state.params)
            params = optax.apply_updates(state.params, updates)
            metrics = {
                "loss": loss,
                "mae": mae,
                "grad_norm": optax.tree.norm(grads),
                "label_mean": jnp.mean(batch.labels),
            }
            return ExplorationTrainState(params, opt_state, rng, state.step + 1), metrics

        return step

    cache: dict[int, Callable] = {}

    def steps(n: int):
        if n not in cache:

            def run(state: ExplorationTrainState, pool: EpisodePool, nav_box: jax.Array):
                return jax.lax.scan(one_step(pool, nav_box), state, None, length=n)

            cache[n] = jax.jit(run)
        return cache[n]

    return ExplorationTrainer(config=config, pool=pool, init=jax.jit(init), steps=steps, nav_box=nav_box)


# -- evaluation ----------------------------------------------------------------------------------

_SUM_KEYS = ("n", "p", "y", "pp", "yy", "py", "abs_err", "frontier")


@functools.partial(jax.jit, static_argnames=("batch_size", "camera", "sampling", "network", "layers"))
def _eval_sums(
    params: Any,
    pool: EpisodePool,
    nav_box: jax.Array,
    key: jax.Array,
    batch_size: int,
    camera: CameraConfig,
    sampling: SamplingConfig,
    network: ExplorationConfig,
    layers: int,
) -> dict[str, jax.Array]:
    """Per-range sums float32 (3,) of one evaluation batch (moments of predictions and labels), and its
    ``labels`` (B, 3)."""
    batch = sample_exploration_frames(pool, key, batch_size, camera, sampling, nav_box, network, layers)
    p = exploration_outputs(params, batch.rgb, batch.depth, network)
    y = batch.labels
    return {
        "n": jnp.full(NUM_RANGES, batch_size, jnp.float32),
        "p": jnp.sum(p, axis=0),
        "y": jnp.sum(y, axis=0),
        "pp": jnp.sum(p * p, axis=0),
        "yy": jnp.sum(y * y, axis=0),
        "py": jnp.sum(p * y, axis=0),
        "abs_err": jnp.sum(jnp.abs(p - y), axis=0),
        "frontier": jnp.sum(batch.has_frontier, axis=0).astype(jnp.float32),
        "labels": y,
    }


def _summary(s: dict[str, float], labels: np.ndarray) -> dict[str, Any]:
    """Metrics of one range from summed moments and its labels (for the constant's MAE)."""
    n = s["n"]
    mp, my = s["p"] / n, s["y"] / n
    cov = s["py"] / n - mp * my
    vp, vy = s["pp"] / n - mp * mp, s["yy"] / n - my * my
    corr = float(cov / np.sqrt(vp * vy)) if vp > 1e-12 and vy > 1e-12 else None
    return {
        "mae": float(s["abs_err"] / n),
        "correlation": corr,
        "constant_mae": float(np.mean(np.abs(labels - my))),
        "label_mean": float(my),
        "prediction_mean": float(mp),
        "frontier_share": float(s["frontier"] / n),
        "frames": int(n),
    }


def evaluate_exploration(
    params: Any,
    config: ExplorationTrainConfig,
    pool: EpisodePool,
    key: jax.Array,
    num_frames: int | None = None,
) -> dict[str, Any]:
    """Metrics of F_E on frames of `pool` drawn with `key` (host loop over jitted batches).

    Batch i is ``sample_exploration_frames(pool, fold_in(key, i), eval_batch, ...)``; ``num_frames``
    (default ``config.eval_frames``) is rounded up to whole batches. Returns per range (``per_range[name]``,
    `RANGE_NAMES`) and over the three: ``mae``, ``correlation`` (Pearson; None for a constant), the
    best constant's ``constant_mae``, ``label_mean``, ``prediction_mean``, ``frontier_share``.
    """
    nav_box = navigable_boxes(pool)
    n = int(config.eval_frames if num_frames is None else num_frames)
    b = min(config.eval_batch, n)
    static = dict(
        batch_size=b,
        camera=config.camera,
        sampling=config.sampling,
        network=config.network,
        layers=config.render_layers,
    )
    total = {k: np.zeros(NUM_RANGES, np.float64) for k in _SUM_KEYS}
    labels = []
    for i in range(-(-n // b)):
        k = jax.random.fold_in(key, i)
        out = jax.device_get(_eval_sums(params, pool, nav_box, k, **static))
        labels.append(np.asarray(out.pop("labels"), np.float64))
        for name, v in out.items():
            total[name] += np.asarray(v, np.float64)
    y = np.concatenate(labels)
    result = _summary({k: v.sum() for k, v in total.items()}, y.reshape(-1))
    result["per_range"] = {
        name: _summary({k: v[j] for k, v in total.items()}, y[:, j]) for j, name in enumerate(RANGE_NAMES)
    }
    return result


# -- entry point (host) ---------------------------------------------------------------------------


def run(
    config: ExplorationTrainConfig, out: str | os.PathLike, command: Sequence[str] = ()
) -> dict[str, Any]:
    """Train F_E, evaluate it on the val pool, write ``out/checkpoint`` and ``out/metrics.json`` (host)."""
    from longhot_mjx import provenance

    out = Path(out)
    t_start = time.perf_counter()
    # The code that runs is the checkout's now: a commit made while it trains must not be credited.
    commit = provenance.commit()
    print(f"device: {provenance.device()}", flush=True)
    train_pool, val_pool = build_pools(config)
    print(
        f"pools: {train_pool.size} {config.split} / {val_pool.size} {config.val_split} episodes "
        f"({time.perf_counter() - t_start:.1f} s)",
        flush=True,
    )
    trainer = make_exploration_train(config, train_pool)
    k_train, k_eval = jax.random.split(jax.random.PRNGKey(config.seed))

    def progress(row: dict[str, float]) -> None:
        first = row["step"] <= config.steps_per_call
        print(
            f"step {row['step']}/{config.num_steps} | loss {row['loss']:.4f} | mae {row['mae']:.4f} | "
            f"label mean {row['label_mean']:.3f} | {row['frames_per_second']:.0f} frames/s"
            + (" (with compilation)" if first else ""),
            flush=True,
        )

    t0 = time.perf_counter()
    state, history = trainer.train(k_train, callback=progress)
    train_seconds = time.perf_counter() - t0
    save_exploration(out / "checkpoint", state.params, config.network, int(state.step), config)
    t1 = time.perf_counter()
    evaluation = evaluate_exploration(state.params, config, val_pool, k_eval)
    metrics = {
        "model": "exploration",
        "evaluation": {"split": config.val_split, "episodes": val_pool.size, **evaluation},
        "training": {
            "steps": int(state.step),
            "frames": int(state.step) * config.batch_size,
            "initial_loss": history[0]["first_loss"] if history else None,
            "final_loss": history[-1]["loss"] if history else None,
            "seconds": train_seconds,
            "last_chunk_frames_per_second": history[-1]["frames_per_second"] if history else None,
        },
        "eval_seconds": time.perf_counter() - t1,
        "checkpoint": "checkpoint",
        "config": to_dict(config),
        "provenance": {
            "commit": commit,
            "device": provenance.device(),
            "command": list(command),
            "time_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        },
    }
    write_json(out / "metrics.json", metrics)
    for name in RANGE_NAMES:
        r = evaluation["per_range"][name]
        corr = "n/a" if r["correlation"] is None else f"{r['correlation']:.3f}"
        print(
            f"eval {name}: mae {r['mae']:.4f} (constant {r['constant_mae']:.4f}) | correlation {corr} | "
            f"label mean {r['label_mean']:.3f} | frontier share {r['frontier_share']:.2f}",
            flush=True,
        )
    return metrics


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m longhot_mjx.training.exploration",
        description="Train HTP's exploration scores F_E (CNN); write DIR/checkpoint and DIR/metrics.json.",
    )
    p.add_argument("--config", default=None, help="YAML config (e.g. configs/train/exploration.yaml)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("overrides", nargs="*", help="dotted overrides, e.g. num_steps=1000 batch_size=64")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Command-line entry point; user errors print one line and return 2."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    try:
        config = load_exploration_train_config(args.config, args.overrides)
        run(config, args.out, ["python", "-m", "longhot_mjx.training.exploration", *argv])
    except LongHotError as err:
        print(f"exploration: error: {err}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
