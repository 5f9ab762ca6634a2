"""HTP's pre-trained encoder F_A (paper §3.1.1 and supplement): egocentric RGB -> a 32-d latent per frame.

The paper's F_A is "a ResNet-18 style encoder-decoder architecture with latent features of 32 dimensions",
trained as an auto-encoder with a weighted MSE (target-object pixels weighted lambda = 2; the loss and the
training are in `longhot_mjx.training.autoencoder`). Its latent is the node-direction feature of HTP's
topological graph (`agents.htp.node_latents`).

Network (jittable, flax linen; `AutoencoderConfig`): rgb uint8 (B, R, R, 3) / 255 ->

  encoder  stem Conv 3x3 stride 2 -> GroupNorm -> ReLU, then len(widths) stages of `blocks[i]` ResNet basic
           blocks (two Conv 3x3 + GroupNorm with an identity or 1x1-projection shortcut; the first block of
           every stage after the first has stride 2) -> flatten (R / 2^S, R / 2^S, widths[-1]) -> Dense latent
  decoder  Dense -> reshape to that grid -> the stages mirrored (widths reversed; before each stage after
           the first, and once more at the end, a nearest-neighbour 2x upsampling) -> Conv 3x3 -> 3 channels
           -> sigmoid: the reconstruction in [0, 1]

What is adapted from ResNet-18 (made for 224 px ImageNet images) to 64 x 64 frames:

* the stem is one 3x3 convolution of stride 2 with no max-pool (ResNet's 7x7 stride-2 convolution and
  stride-2 max-pool would leave 16 x 16 pixels before the first stage); with four stages, 64 px end at 4 x 4;
* GroupNorm instead of BatchNorm: no running statistics, so a frame's latent does not depend on the batch
  it is encoded in, and a checkpoint is parameters only;
* the widths are a config (ResNet-18: 64 / 128 / 256 / 512; `AutoencoderConfig`'s default 16 / 32 / 64 / 128,
  the 2-core CPU's shipped model 8 / 16 / 32 / 64) with ResNet-18's two blocks per stage;
* the last grid is flattened into the Dense latent rather than averaged: an auto-encoder must keep where
  things are in the frame, which global average pooling would discard.

Checkpoints (host-only; `save_autoencoder` / `load_autoencoder`) are folders of the format every learned part
shares (`longhot_mjx.checkpoint`):

  meta.json                {"format": 1, "model": "autoencoder", "step": training steps, "param_dtype": ...}
  autoencoder_config.json  the `AutoencoderConfig` (enough to rebuild the network)
  train_config.json        the training run's config (optional; provenance only)
  params/                  orbax: the parameters, stored as float16 or float32 (``param_dtype``); loaded as
                           float32

Every problem of a folder raises `CheckpointError`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
from pathlib import Path
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from longhot_mjx.agents.conv import conv_for_backend
from longhot_mjx.checkpoint import open_checkpoint, read_checkpoint_json, restore_arrays, write_checkpoint
from longhot_mjx.config import config_from_dict
from longhot_mjx.errors import CheckpointError, ConfigError, LongHotError

MODEL = "autoencoder"
#: Dtypes a checkpoint may store its parameters in (meta.json's ``param_dtype``).
PARAM_DTYPES = ("float32", "float16")


@dataclasses.dataclass(frozen=True)
class AutoencoderConfig:
    """The F_A network (what a checkpoint needs to rebuild it); see the module docstring."""

    #: Input image size (square); must be a multiple of 2 ** len(widths).
    resolution: int = 64
    #: Channels of the stages (ResNet-18: 64, 128, 256, 512).
    widths: tuple[int, ...] = (16, 32, 64, 128)
    #: Basic blocks per stage (ResNet-18: 2 each).
    blocks: tuple[int, ...] = (2, 2, 2, 2)
    #: The latent size (paper: 32).
    latent: int = 32
    #: GroupNorm groups (at most; a layer of c channels uses gcd(norm_groups, c)).
    norm_groups: int = 8

    def __post_init__(self) -> None:
        if self.resolution <= 0 or self.latent <= 0 or self.norm_groups <= 0:
            raise ValueError("resolution, latent and norm_groups must be positive")
        if not self.widths or len(self.widths) != len(self.blocks):
            raise ValueError("widths and blocks must be non-empty and of one length")
        if min(self.widths) <= 0 or min(self.blocks) <= 0:
            raise ValueError("widths and blocks must be positive")
        if self.resolution % (2 ** len(self.widths)):
            raise ValueError(
                f"resolution {self.resolution} must be a multiple of 2 ** {len(self.widths)} "
                f"(the stem and each stage after the first halve the image)"
            )

    @property
    def bottleneck(self) -> int:
        """Side of the encoder's last grid: ``resolution / 2 ** len(widths)``."""
        return self.resolution // 2 ** len(self.widths)


def _norm(channels: int, groups: int) -> nn.GroupNorm:
    return nn.GroupNorm(num_groups=math.gcd(groups, channels))


def _conv(features: int, kernel: int, stride: int = 1) -> nn.Conv:
    return nn.Conv(
        features,
        (kernel, kernel),
        (stride, stride),
        padding="SAME",
        use_bias=False,
        conv_general_dilated=conv_for_backend(),
    )


class BasicBlock(nn.Module):
    """ResNet's basic block: (B, H, W, C) -> (B, H / stride, W / stride, features)."""

    features: int
    stride: int = 1
    groups: int = 8

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        y = nn.relu(_norm(self.features, self.groups)(_conv(self.features, 3, self.stride)(x)))
        # The second norm starts at zero scale: each block starts as the identity (as in Goyal et al.'s
        # ResNet training recipe), which keeps the deep auto-encoder's first steps stable.
        y = nn.GroupNorm(num_groups=math.gcd(self.groups, self.features), scale_init=nn.initializers.zeros)(
            _conv(self.features, 3)(y)
        )
        if x.shape[-1] != self.features or self.stride != 1:
            x = _norm(self.features, self.groups)(_conv(self.features, 1, self.stride)(x))
        return nn.relu(x + y)


def _upsample(x: jax.Array) -> jax.Array:
    """Nearest-neighbour 2x upsampling of (B, H, W, C)."""
    return jnp.repeat(jnp.repeat(x, 2, axis=1), 2, axis=2)


class Encoder(nn.Module):
    """rgb uint8 (B, R, R, 3) -> latent float32 (B, latent)."""

    config: AutoencoderConfig

    @nn.compact
    def __call__(self, rgb: jax.Array) -> jax.Array:
        cfg = self.config
        x = rgb.astype(jnp.float32) / 255.0
        x = nn.relu(_norm(cfg.widths[0], cfg.norm_groups)(_conv(cfg.widths[0], 3, 2)(x)))
        for i, (width, n) in enumerate(zip(cfg.widths, cfg.blocks, strict=True)):
            for j in range(n):
                x = BasicBlock(width, 2 if (i > 0 and j == 0) else 1, cfg.norm_groups)(x)
        return nn.Dense(cfg.latent)(x.reshape(x.shape[0], -1))


class Decoder(nn.Module):
    """latent float32 (B, latent) -> reconstruction float32 (B, R, R, 3) in [0, 1]."""

    config: AutoencoderConfig

    @nn.compact
    def __call__(self, z: jax.Array) -> jax.Array:
        cfg = self.config
        s, top = cfg.bottleneck, cfg.widths[-1]
        x = nn.relu(nn.Dense(s * s * top)(z)).reshape(z.shape[0], s, s, top)
        stages = list(zip(cfg.widths, cfg.blocks, strict=True))[::-1]
        for i, (width, n) in enumerate(stages):
            if i > 0:
                x = _upsample(x)
            for _ in range(n):
                x = BasicBlock(width, 1, cfg.norm_groups)(x)
        x = _upsample(x)
        return nn.sigmoid(nn.Conv(3, (3, 3), padding="SAME", conv_general_dilated=conv_for_backend())(x))


class Autoencoder(nn.Module):
    """F_A: ``__call__(rgb)`` -> (reconstruction (B, R, R, 3) in [0, 1], latent (B, latent)); also
    ``encode(rgb)`` and ``decode(z)`` (via ``apply(..., method=...)``)."""

    config: AutoencoderConfig

    def setup(self) -> None:
        self.encoder = Encoder(self.config)
        self.decoder = Decoder(self.config)

    def _check(self, rgb: jax.Array) -> None:
        r = self.config.resolution
        if rgb.ndim != 4 or rgb.shape[1:] != (r, r, 3):
            raise ConfigError(
                f"auto-encoder of resolution {r} needs rgb (B, {r}, {r}, 3), got {tuple(rgb.shape)}"
            )

    def encode(self, rgb: jax.Array) -> jax.Array:
        self._check(rgb)
        return self.encoder(rgb)

    def decode(self, z: jax.Array) -> jax.Array:
        return self.decoder(z)

    def __call__(self, rgb: jax.Array) -> tuple[jax.Array, jax.Array]:
        z = self.encode(rgb)
        return self.decode(z), z


@functools.partial(jax.jit, static_argnums=0)
def init_autoencoder(config: AutoencoderConfig, rng: jax.Array) -> Any:
    """Freshly initialised float32 parameters of `Autoencoder(config)` (jitted; `config` static)."""
    r = config.resolution
    return Autoencoder(config).init(rng, jnp.zeros((1, r, r, 3), jnp.uint8))


def reconstruct_and_encode(
    params: Any, rgb: jax.Array, config: AutoencoderConfig
) -> tuple[jax.Array, jax.Array]:
    """(reconstruction float32 (B, R, R, 3) in [0, 1], latent float32 (B, latent)) of rgb uint8 (B, R, R, 3)
    (jittable; `config` static). The training loss differentiates this."""
    return Autoencoder(config).apply(params, rgb)


@functools.partial(jax.jit, static_argnames="config")
def encode(params: Any, rgb: jax.Array, config: AutoencoderConfig = AutoencoderConfig()) -> jax.Array:
    """F_A's latents float32 (B, latent) of frames rgb uint8 (B, R, R, 3) (jitted; `config` static).

    The node-direction features of HTP's graph; a frame's latent does not depend on the rest of the batch.
    """
    return Autoencoder(config).apply(params, rgb, method=Autoencoder.encode)


@functools.partial(jax.jit, static_argnames="config")
def reconstruct(params: Any, rgb: jax.Array, config: AutoencoderConfig = AutoencoderConfig()) -> jax.Array:
    """float32 (B, R, R, 3) reconstructions in [0, 1] of rgb uint8 (B, R, R, 3) (jitted)."""
    return reconstruct_and_encode(params, rgb, config)[0]


def cast_params(params: Any, dtype: str) -> Any:
    """`params` with every floating leaf cast to `dtype` (one of `PARAM_DTYPES`)."""
    if dtype not in PARAM_DTYPES:
        raise ConfigError(f"param_dtype must be one of {', '.join(PARAM_DTYPES)}, got {dtype!r}")
    return jax.tree.map(lambda x: jnp.asarray(x, dtype), params)


# -- checkpoints (host-only) ---------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class LoadedAutoencoder:
    """A trained F_A from `load_autoencoder`: its folder, config, training steps, float32 parameters and
    the dtype they were stored in."""

    path: Path
    config: AutoencoderConfig
    step: int
    params: Any
    param_dtype: str

    def encode(self, rgb: jax.Array) -> jax.Array:
        """float32 (B, latent) latents of rgb uint8 (B, R, R, 3) (see `encode`)."""
        return encode(self.params, rgb, self.config)

    def reconstruct(self, rgb: jax.Array) -> jax.Array:
        """float32 (B, R, R, 3) reconstructions in [0, 1] (see `reconstruct`)."""
        return reconstruct(self.params, rgb, self.config)


def save_autoencoder(
    path: str | os.PathLike,
    params: Any,
    config: AutoencoderConfig,
    step: int = 0,
    train_config: Any = None,
    param_dtype: str = "float32",
) -> Path:
    """Write an F_A checkpoint folder at `path` (replacing one that is there); returns its path.

    The parameters are stored as `param_dtype` (float16 halves the folder; `load_autoencoder` gives them
    back as float32, each value rounded to float16 once). `train_config` (a dataclass, optional) is stored
    as train_config.json for provenance.
    """
    stored = cast_params(params, param_dtype)
    configs = {"autoencoder_config.json": config}
    if train_config is not None:
        configs["train_config.json"] = train_config
    meta = {"model": MODEL, "step": int(step), "param_dtype": param_dtype}
    return write_checkpoint(path, {"params": stored}, configs, meta)


def read_autoencoder_config(path: str | os.PathLike) -> tuple[AutoencoderConfig, int, str]:
    """The `AutoencoderConfig`, step count and stored parameter dtype of the checkpoint folder at `path`."""
    path, meta = open_checkpoint(path, "model", MODEL, other_hint="a trained agent goes to --checkpoint")
    dtype = meta.get("param_dtype")
    if dtype not in PARAM_DTYPES:
        raise CheckpointError(
            f"{path}/meta.json: param_dtype must be one of {', '.join(PARAM_DTYPES)}, got {dtype!r}"
        )
    file = path / "autoencoder_config.json"
    data = read_checkpoint_json(file)
    try:
        config = config_from_dict(AutoencoderConfig, data, str(file))
    except (LongHotError, ValueError) as err:
        raise CheckpointError(f"{path}: mismatched checkpoint config ({err})") from err
    return config, meta["step"], dtype


def load_autoencoder(path: str | os.PathLike) -> LoadedAutoencoder:
    """Rebuild a trained F_A from its checkpoint folder alone (host). Raises `CheckpointError`."""
    path = Path(path).absolute()
    config, step, dtype = read_autoencoder_config(path)
    shapes = jax.eval_shape(lambda k: init_autoencoder(config, k), jax.random.PRNGKey(0))
    template = jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, jnp.dtype(dtype)), shapes)
    params = cast_params(restore_arrays(path / "params", template), "float32")
    return LoadedAutoencoder(path, config, step, params, dtype)


def num_params(params: Any) -> int:
    """Number of scalars in a parameter pytree."""
    return int(sum(x.size for x in jax.tree.leaves(params)))


__all__ = [
    "MODEL",
    "PARAM_DTYPES",
    "Autoencoder",
    "AutoencoderConfig",
    "BasicBlock",
    "Decoder",
    "Encoder",
    "LoadedAutoencoder",
    "cast_params",
    "encode",
    "init_autoencoder",
    "load_autoencoder",
    "num_params",
    "read_autoencoder_config",
    "reconstruct",
    "reconstruct_and_encode",
    "save_autoencoder",
]
