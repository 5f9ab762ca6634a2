"""HTP's exploration-score predictor F_E, CNN variant (paper §3.2, "CNN Exploration Score"): one RGB-D frame
-> three exploration scores.

Outputs (`NUM_RANGES` = 3 per frame), for the angle ranges around the agent's heading (counter-clockwise
positive, as the graph's directions):

  0   -45 .. -15 degrees (the right third of the view)   stored at node-direction theta - 1
  1   -15 .. +15 degrees (the middle)                     stored at theta
  2   +15 .. +45 degrees (the left third)                 stored at theta + 1

Each score predicts how much nearer to an object the agent gets by exploring the farthest frontier that
the frame shows within that range: the label is ``max(max_o (d_ao - d_fo) / label_scale, 0)`` (label_scale
5 m) with d_ao, d_fo the geodesic distances from the agent and from the frontier to object o, and 0 when
the range shows no frontier (`training.exploration_frames` defines the frame's frontiers and makes the
labels). The labels are not bounded by 1 (a frontier up to ~7 m away can be that much nearer), so the
network regresses them: no squashing of its outputs.

Network (jittable, flax linen): rgb / 255 and depth / max_depth stacked as 4 channels, the ReLU CNN of
docs/task.md §7's visual encoder (kernels 8/4/3, strides 4/2/1, channels 32/64/32, as F_O's)
-> Dense `features` -> Dense 3.

Checkpoints (host-only; `save_exploration` / `load_exploration`) are folders of the format every learned
part shares (`longhot_mjx.checkpoint`):

  meta.json                {"format": 1, "model": "exploration", "step": training steps done}
  exploration_config.json  the `ExplorationConfig` (enough to rebuild the network)
  train_config.json        the training run's config (optional; provenance only)
  params/                  orbax: the network parameters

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

from longhot_mjx.agents.networks import ConvEncoder
from longhot_mjx.checkpoint import open_checkpoint, read_checkpoint_json, restore_arrays, write_checkpoint
from longhot_mjx.config import config_from_dict
from longhot_mjx.errors import CheckpointError, ConfigError, LongHotError

#: Scores per frame: right, middle and left thirds of the view.
NUM_RANGES = 3
#: Node-direction offsets (from the current direction theta) of the three scores.
DIRECTION_OFFSETS = (-1, 0, 1)
RANGE_NAMES = ("right", "middle", "left")
MODEL = "exploration"


@dataclasses.dataclass(frozen=True)
class ExplorationConfig:
    """The F_E network and its label definition (what a checkpoint needs to rebuild it)."""

    #: Input image size (square): the Dense layer after the CNN fixes it.
    resolution: int = 64
    #: Depth (m) is divided by this before entering the CNN (the env's clip).
    max_depth: float = 5.0
    kernels: tuple[int, ...] = (8, 4, 3)
    strides: tuple[int, ...] = (4, 2, 1)
    channels: tuple[int, ...] = (32, 64, 32)
    features: int = 512
    #: "VALID" needs images of at least 36 px at the default kernels; "SAME" takes any.
    padding: Literal["VALID", "SAME"] = "VALID"
    #: Bounds (degrees, counter-clockwise from the heading) of the three ranges: right, middle, left.
    range_edges_deg: tuple[float, float, float, float] = (-45.0, -15.0, 15.0, 45.0)
    #: Labels are max(max_o (d_ao - d_fo) / label_scale, 0), distances in metres (paper: 5 m).
    label_scale: float = 5.0
    #: A column of the view whose obstacle lies this much (m) nearer than a neighbour's opens an occlusion
    #: edge: the farther column borders the unknown space behind the nearer obstacle (a frontier).
    occlusion_jump: float = 0.5
    #: A frontier at an obstacle is placed this far (m) in front of it along its ray (the agent's radius
    #: and a margin), where an agent can stand.
    clearance: float = 0.3

    def __post_init__(self) -> None:
        if self.resolution <= 0 or self.features <= 0:
            raise ValueError("resolution and features must be positive")
        if not len(self.kernels) == len(self.strides) == len(self.channels) or not self.kernels:
            raise ValueError("kernels, strides and channels must be non-empty and of one length")
        if min(self.kernels + self.strides + self.channels) <= 0:
            raise ValueError("kernels, strides and channels must be positive")
        if self.padding not in ("VALID", "SAME"):
            raise ValueError(f"padding must be VALID or SAME, got {self.padding!r}")
        edges = tuple(self.range_edges_deg)
        if len(edges) != NUM_RANGES + 1 or any(b <= a for a, b in zip(edges, edges[1:], strict=False)):
            raise ValueError(f"range_edges_deg must be 4 increasing angles, got {list(edges)}")
        if self.max_depth <= 0 or self.label_scale <= 0:
            raise ValueError("max_depth and label_scale must be positive")
        if self.occlusion_jump <= 0 or self.clearance < 0:
            raise ValueError("occlusion_jump must be positive and clearance >= 0")


class ExplorationNet(nn.Module):
    """(rgb uint8 (B, R, R, 3), depth float32 (B, R, R) or (B, R, R, 1)) -> scores float32 (B, 3)."""

    config: ExplorationConfig

    @nn.compact
    def __call__(self, rgb: jax.Array, depth: jax.Array) -> jax.Array:
        cfg = self.config
        if depth.ndim == 3:
            depth = depth[..., None]
        r = cfg.resolution
        if rgb.ndim != 4 or rgb.shape[1:] != (r, r, 3) or depth.shape != (*rgb.shape[:3], 1):
            raise ConfigError(
                f"exploration network of resolution {r} needs rgb (B, {r}, {r}, 3) and depth "
                f"(B, {r}, {r}[, 1]), got {tuple(rgb.shape)} and {tuple(depth.shape)}"
            )
        x = jnp.concatenate(
            [rgb.astype(jnp.float32) / 255.0, depth.astype(jnp.float32) / cfg.max_depth], axis=-1
        )
        x = ConvEncoder(cfg.kernels, cfg.strides, cfg.channels, cfg.features, cfg.padding)(x)
        return nn.Dense(NUM_RANGES, kernel_init=nn.initializers.orthogonal(0.01))(x)


@functools.partial(jax.jit, static_argnums=0)
def init_exploration(config: ExplorationConfig, rng: jax.Array) -> Any:
    """Freshly initialised parameters of `ExplorationNet(config)` (jitted; `config` static)."""
    r = config.resolution
    net = ExplorationNet(config)
    return net.init(rng, jnp.zeros((1, r, r, 3), jnp.uint8), jnp.zeros((1, r, r, 1), jnp.float32))


def exploration_outputs(
    params: Any, rgb: jax.Array, depth: jax.Array, config: ExplorationConfig
) -> jax.Array:
    """float32 (B, 3) scores (jittable; `config` static)."""
    return ExplorationNet(config).apply(params, rgb, depth)


@functools.partial(jax.jit, static_argnames="config")
def predict_exploration(
    params: Any, rgb: jax.Array, depth: jax.Array, config: ExplorationConfig = ExplorationConfig()
) -> jax.Array:
    """Exploration scores float32 (B, 3) (right, middle, left) of frames rgb uint8 (B, R, R, 3), depth
    (B, R, R[, 1]). Jitted; `config` (static) must be the one the parameters were made for."""
    return exploration_outputs(params, rgb, depth, config)


# -- checkpoints (host-only) ---------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class LoadedExploration:
    """A trained F_E from `load_exploration`: its folder, config, training steps and parameters."""

    path: Path
    config: ExplorationConfig
    step: int
    params: Any

    def predict(self, rgb: jax.Array, depth: jax.Array) -> jax.Array:
        """float32 (B, 3) exploration scores (see `predict_exploration`)."""
        return predict_exploration(self.params, rgb, depth, self.config)


def save_exploration(
    path: str | os.PathLike,
    params: Any,
    config: ExplorationConfig,
    step: int = 0,
    train_config: Any = None,
) -> Path:
    """Write an F_E checkpoint folder at `path` (replacing one that is there); returns its path.

    `train_config` (a dataclass config, optional) is stored as train_config.json for provenance.
    """
    configs = {"exploration_config.json": config}
    if train_config is not None:
        configs["train_config.json"] = train_config
    return write_checkpoint(path, {"params": params}, configs, {"model": MODEL, "step": int(step)})


def read_exploration_config(path: str | os.PathLike) -> tuple[ExplorationConfig, int]:
    """The `ExplorationConfig` and step count of the checkpoint folder at `path` (its JSON side only)."""
    path, meta = open_checkpoint(path, "model", MODEL, other_hint="a trained agent goes to --checkpoint")
    file = path / "exploration_config.json"
    data = read_checkpoint_json(file)
    try:
        config = config_from_dict(ExplorationConfig, data, str(file))
    except LongHotError as err:
        raise CheckpointError(f"{path}: mismatched checkpoint config ({err})") from err
    return config, meta["step"]


def load_exploration(path: str | os.PathLike) -> LoadedExploration:
    """Rebuild a trained F_E from its checkpoint folder alone (host). Raises `CheckpointError`."""
    path = Path(path).absolute()
    config, step = read_exploration_config(path)
    template = jax.eval_shape(lambda k: init_exploration(config, k), jax.random.PRNGKey(0))
    params = restore_arrays(path / "params", template)
    return LoadedExploration(path, config, step, params)


__all__ = [
    "DIRECTION_OFFSETS",
    "MODEL",
    "NUM_RANGES",
    "RANGE_NAMES",
    "ExplorationConfig",
    "ExplorationNet",
    "LoadedExploration",
    "exploration_outputs",
    "init_exploration",
    "load_exploration",
    "predict_exploration",
    "read_exploration_config",
    "save_exploration",
]
