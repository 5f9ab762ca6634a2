"""Other F_O checkpoints scored on the very frames a closeness run is evaluated on (host-only).

A run of `training.supervised` with ``--compare DIR`` (repeatable) evaluates each checkpoint DIR with
`supervised.evaluate_closeness` on the run's val pool with the run's evaluation key, sampling, label range
and threshold, so the new F_O and, say, ``checkpoints/closeness_cpu`` are scored on identical frames and
labels; metrics.json gets a ``comparison`` list (each checkpoint's folder, training steps, evaluation, and
its F1 / precision / recall minus the run's own).

`check_comparable` runs before any work: a checkpoint that cannot be read, or one whose network takes
frames of another resolution or depth scale than the run renders, stops the run with one line.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Callable, Sequence
from typing import Any

import jax

from longhot_mjx.agents.htp.closeness import LoadedCloseness, load_closeness, read_closeness_config
from longhot_mjx.errors import ConfigError


def check_comparable(paths: Sequence[str | os.PathLike], network: Any) -> None:
    """Raise `CheckpointError` / `ConfigError` unless every F_O checkpoint of `paths` can be scored on the
    frames of a run whose network config is `network` (same resolution and depth scale)."""
    for path in paths:
        cfg, _ = read_closeness_config(path)
        if (cfg.resolution, cfg.max_depth) != (network.resolution, network.max_depth):
            raise ConfigError(
                f"--compare {path}: its F_O takes {cfg.resolution} px frames with depth / {cfg.max_depth}, "
                f"this run renders {network.resolution} px with depth / {network.max_depth}"
            )


def compare_closeness(
    paths: Sequence[str | os.PathLike],
    config: Any,
    pool: Any,
    key: jax.Array,
    own: dict[str, Any],
    evaluate: Callable[..., dict[str, Any]],
) -> list[dict[str, Any]]:
    """One entry per checkpoint of `paths`: ``checkpoint`` (its folder as given), ``step``, ``evaluation``
    (on the frames of ``evaluate(params, config, pool, key)``) and ``minus_own`` (its f1, precision,
    recall, mae and mae_seen minus those of `own`, the run's evaluation; None where either is undefined).

    `config` is the run's `ClosenessTrainConfig`; each checkpoint is scored with its own network but the
    run's label range and threshold, so the labels and the decision are the run's.
    """
    out = []
    for path in paths:
        loaded: LoadedCloseness = load_closeness(path)
        net = dataclasses.replace(
            loaded.config, label_range=config.network.label_range, threshold=config.network.threshold
        )
        ev = evaluate(loaded.params, dataclasses.replace(config, network=net), pool, key)
        diff = {
            k: (None if ev[k] is None or own[k] is None else ev[k] - own[k])
            for k in ("f1", "precision", "recall", "mae", "mae_seen")
        }
        out.append({"checkpoint": str(path), "step": loaded.step, "evaluation": ev, "minus_own": diff})
    return out


def comparison_lines(comparison: Sequence[dict[str, Any]]) -> list[str]:
    """One printed line per entry of `compare_closeness`'s result."""

    def fmt(x: float | None) -> str:
        return "n/a" if x is None else f"{x:.3f}"

    return [
        f"  {c['checkpoint']} on the same frames: f1 {fmt(c['evaluation']['f1'])} | precision "
        f"{fmt(c['evaluation']['precision'])} | recall {fmt(c['evaluation']['recall'])} | mae_seen "
        f"{fmt(c['evaluation']['mae_seen'])}"
        for c in comparison
    ]


__all__ = ["check_comparable", "compare_closeness", "comparison_lines"]
