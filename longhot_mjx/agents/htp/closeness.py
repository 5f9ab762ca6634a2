"""HTP's object-closeness predictor F_O (paper §3.1.2): one RGB-D frame -> one closeness score per object.

Outputs (`NUM_OUTPUTS` = K_MAX + 2 = 10 per frame, in the order of the object-nav one-hot):

  0 .. K_MAX-1   the target of palette colour j (`objects.TARGET_NAMES[j]`, whatever its slot in an episode)
  K_MAX          the container
  K_MAX + 1      the goal

The label of an object is ``max(1 - d / label_range, 0)`` (label_range 5 m) when it is in the scene and
seen in the frame, 0 otherwise (picked, delivered, not in the episode, out of view, hidden behind a wall,
or farther than 5 m); ``d`` is the planar distance from the agent to the object's centre (see
`longhot_mjx.training.closeness_frames` for why). Closeness ``F_O^th = 0.7`` is then ``d = 1.5 m``, the pickup
radius R.

Network (jittable, flax linen): rgb / 255 and depth / max_depth stacked as 4 channels, the ReLU CNN of
docs/task.md §7's visual encoder (kernels 8/4/3, strides 4/2/1, channels 32/64/32)
-> Dense `features` -> Dense 10
logits; the scores are their sigmoids.

Checkpoints (host-only; `save_closeness` / `load_closeness`) are folders of the format every learned part
shares (`longhot_mjx.checkpoint`):

  meta.json              {"format": 1, "model": "closeness", "step": training steps done}
  closeness_config.json  the `ClosenessConfig` (enough to rebuild the network)
  train_config.json      the training run's config (optional; provenance only)
  params/                orbax: the network parameters

Every problem of a folder raises `CheckpointError`.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from pathlib import Path
from typing import Any, Literal

import flax.linen as nn
import jax
import jax.numpy as jnp

from longhot_mjx.agents.layers import ConvEncoder
from longhot_mjx.checkpoint import open_checkpoint, read_checkpoint_json, restore_arrays, write_checkpoint
from longhot_mjx.config import config_from_dict
from longhot_mjx.env.objectnav import CONTAINER_SLOT, GOAL_SLOT, NUM_TARGET_SLOTS
from longhot_mjx.errors import CheckpointError, ConfigError, LongHotError
from longhot_mjx.scenes.objects import TARGET_NAMES

#: Scores per frame: the K_MAX palette colours, the container, the goal.
NUM_OUTPUTS = NUM_TARGET_SLOTS
CONTAINER_OUTPUT = CONTAINER_SLOT
GOAL_OUTPUT = GOAL_SLOT
OUTPUT_NAMES: tuple[str, ...] = (*TARGET_NAMES, "container", "goal")
MODEL = "closeness"


@dataclasses.dataclass(frozen=True)
class ClosenessConfig:
    """The F_O network and its label definition (what a checkpoint needs to rebuild it)."""

    #: Input image size (square): the Dense layer after the CNN fixes it.
    resolution: int = 64
    #: Depth (m) is divided by this before entering the CNN (the env's clip).
    max_depth: float = 5.0
    kernels: tuple[int, ...] = (8, 4, 3)
    strides: tuple[int, ...] = (4, 2, 1)
    channels: tuple[int, ...] = (32, 64, 32)
    features: int = 512
    #: "VALID" (as MultiON's CNN) needs images of at least 36 px at the default kernels; "SAME" takes any.
    padding: Literal["VALID", "SAME"] = "VALID"
    #: Labels are max(1 - d / label_range, 0), d in metres (paper: 5 m).
    label_range: float = 5.0
    #: F_O^th: a score at or above it means "within pickup range" (0.7 <=> 1.5 m, docs/task.md §7).
    threshold: float = 0.7

    def __post_init__(self) -> None:
        if self.resolution <= 0 or self.features <= 0:
            raise ValueError("resolution and features must be positive")
        if not len(self.kernels) == len(self.strides) == len(self.channels) or not self.kernels:
            raise ValueError("kernels, strides and channels must be non-empty and of one length")
        if min(self.kernels + self.strides + self.channels) <= 0:
            raise ValueError("kernels, strides and channels must be positive")
        if self.padding not in ("VALID", "SAME"):
            raise ValueError(f"padding must be VALID or SAME, got {self.padding!r}")
        if self.max_depth <= 0 or self.label_range <= 0:
            raise ValueError("max_depth and label_range must be positive")
        if not 0 < self.threshold < 1:
            raise ValueError(f"threshold must be in (0, 1), got {self.threshold}")

    @property
    def threshold_distance(self) -> float:
        """The distance (m) at which the label equals `threshold`."""
        return closeness_distance(self.threshold, self.label_range)


def closeness_label(
    distance: jax.Array, seen: jax.Array | bool = True, label_range: float = 5.0
) -> jax.Array:
    """float32 labels ``max(1 - d / label_range, 0)`` where `seen`, else 0 (any broadcastable shapes)."""
    d = jnp.asarray(distance, jnp.float32)
    return jnp.where(seen, jnp.maximum(1.0 - d / label_range, 0.0), 0.0).astype(jnp.float32)


def closeness_distance(score: Any, label_range: float = 5.0) -> Any:
    """The distance (m) that a closeness score stands for: ``label_range * (1 - score)``."""
    return label_range * (1.0 - score)


class ClosenessNet(nn.Module):
    """(rgb uint8 (B, R, R, 3), depth float32 (B, R, R) or (B, R, R, 1)) -> logits float32 (B, 10)."""

    config: ClosenessConfig

    @nn.compact
    def __call__(self, rgb: jax.Array, depth: jax.Array) -> jax.Array:
        cfg = self.config
        if depth.ndim == 3:
            depth = depth[..., None]
        r = cfg.resolution
        if rgb.ndim != 4 or rgb.shape[1:] != (r, r, 3) or depth.shape != (*rgb.shape[:3], 1):
            raise ConfigError(
                f"closeness network of resolution {r} needs rgb (B, {r}, {r}, 3) and depth "
                f"(B, {r}, {r}[, 1]), got {tuple(rgb.shape)} and {tuple(depth.shape)}"
            )
        x = jnp.concatenate(
            [rgb.astype(jnp.float32) / 255.0, depth.astype(jnp.float32) / cfg.max_depth], axis=-1
        )
        x = ConvEncoder(cfg.kernels, cfg.strides, cfg.channels, cfg.features, cfg.padding)(x)
        return nn.Dense(NUM_OUTPUTS, kernel_init=nn.initializers.orthogonal(0.01))(x)


@functools.partial(jax.jit, static_argnums=0)
def init_closeness(config: ClosenessConfig, rng: jax.Array) -> Any:
    """Freshly initialised parameters of `ClosenessNet(config)` (jitted; `config` static)."""
    r = config.resolution
    net = ClosenessNet(config)
    return net.init(rng, jnp.zeros((1, r, r, 3), jnp.uint8), jnp.zeros((1, r, r, 1), jnp.float32))


def closeness_logits(params: Any, rgb: jax.Array, depth: jax.Array, config: ClosenessConfig) -> jax.Array:
    """float32 (B, 10) logits (jittable; `config` static)."""
    return ClosenessNet(config).apply(params, rgb, depth)


@functools.partial(jax.jit, static_argnames="config")
def predict(
    params: Any, rgb: jax.Array, depth: jax.Array, config: ClosenessConfig = ClosenessConfig()
) -> jax.Array:
    """Closeness scores float32 (B, 10) in [0, 1] of frames rgb uint8 (B, R, R, 3), depth (B, R, R[, 1]).

    Jitted; `config` (static) must be the one the parameters were made for.
    """
    return jax.nn.sigmoid(closeness_logits(params, rgb, depth, config))


# -- checkpoints (host-only) ---------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class LoadedCloseness:
    """A trained F_O from `load_closeness`: its folder, config, training steps and parameters."""

    path: Path
    config: ClosenessConfig
    step: int
    params: Any

    def predict(self, rgb: jax.Array, depth: jax.Array) -> jax.Array:
        """float32 (B, 10) closeness scores (see `predict`)."""
        return predict(self.params, rgb, depth, self.config)


def save_closeness(
    path: str | os.PathLike,
    params: Any,
    config: ClosenessConfig,
    step: int = 0,
    train_config: Any = None,
) -> Path:
    """Write an F_O checkpoint folder at `path` (replacing one that is there); returns its path.

    `train_config` (a dataclass config, optional) is stored as train_config.json for provenance.
    """
    configs = {"closeness_config.json": config}
    if train_config is not None:
        configs["train_config.json"] = train_config
    return write_checkpoint(path, {"params": params}, configs, {"model": MODEL, "step": int(step)})


def read_closeness_config(path: str | os.PathLike) -> tuple[ClosenessConfig, int]:
    """The `ClosenessConfig` and step count of the checkpoint folder at `path` (its JSON side only)."""
    path, meta = open_checkpoint(path, "model", MODEL, other_hint="a trained agent goes to --checkpoint")
    step = meta["step"]
    file = path / "closeness_config.json"
    data = read_checkpoint_json(file)
    try:
        config = config_from_dict(ClosenessConfig, data, str(file))
    except LongHotError as err:
        raise CheckpointError(f"{path}: mismatched checkpoint config ({err})") from err
    return config, step


def load_closeness(path: str | os.PathLike) -> LoadedCloseness:
    """Rebuild a trained F_O from its checkpoint folder alone (host). Raises `CheckpointError`."""
    path = Path(path).absolute()
    config, step = read_closeness_config(path)
    template = jax.eval_shape(lambda k: init_closeness(config, k), jax.random.PRNGKey(0))
    params = restore_arrays(path / "params", template)
    return LoadedCloseness(path, config, step, params)


__all__ = [
    "CONTAINER_OUTPUT",
    "GOAL_OUTPUT",
    "NUM_OUTPUTS",
    "OUTPUT_NAMES",
    "ClosenessConfig",
    "ClosenessNet",
    "LoadedCloseness",
    "closeness_distance",
    "closeness_label",
    "closeness_logits",
    "init_closeness",
    "load_closeness",
    "predict",
    "read_closeness_config",
    "save_closeness",
]
