"""The building blocks of the agents' networks (flax linen, jittable): `NetworkConfig`, the convolutional
encoders (`ConvEncoder`, with the map's embeddings folded into the first convolution by `FoldedConv`),
the embedding tables, the episode-resetting GRU (`ScannedGRU`), and the RGB-D input and encoder every
image-reading agent shares. The flat agents (`agents.networks`) and ProjNeuralMap (`agents.projneural`)
are built from them.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping, Sequence
from typing import Literal

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from longhot_mjx.agents.conv import conv_for_backend
from longhot_mjx.errors import ConfigError


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    """Sizes of the flat agents (docs/task.md §7 defaults); `hidden_size` is the GRU state size."""

    hidden_size: int = 512
    visual_features: int = 512
    state_features: int = 32
    action_embedding: int = 32
    map_embedding: int = 16
    map_features: int = 256
    #: Convolution padding: "VALID" (as MultiON's CNN) needs images of at least 36 px; "SAME" takes any size.
    cnn_padding: Literal["VALID", "SAME"] = "VALID"
    #: Depth is divided by this before entering the CNN (the env's clip, metres).
    max_depth: float = 5.0
    #: Arithmetic of the RGB-D and map encoders: "bfloat16" runs their convolutions and Dense layers in
    #: bfloat16 (parameters, GRU, heads and losses stay float32), for GPUs with bfloat16 tensor cores.
    compute_dtype: Literal["float32", "bfloat16"] = "float32"
    #: ProjNeuralMap's allocentric map (`agents.projneural`): cells per side G, cell edge (m; MultiON's
    #: 0.8), and the side in cells of the egocentric crop its map encoder reads (MultiON's 51). 112 cells
    #: of 0.8 m reach 44.8 m from the start pose along both axes: every point of a standard scene (sides
    #: of at most 30 m, diagonals of at most 42.4 m).
    neural_map_cells: int = 112
    neural_map_cell: float = 0.8
    neural_map_crop: int = 51

    def __post_init__(self) -> None:
        for name in (
            "hidden_size",
            "visual_features",
            "state_features",
            "action_embedding",
            "map_embedding",
            "neural_map_cells",
            "neural_map_crop",
        ):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)}")
        if not self.neural_map_cell > 0:
            raise ValueError(f"neural_map_cell must be positive, got {self.neural_map_cell}")
        if self.cnn_padding not in ("VALID", "SAME"):
            raise ValueError(f"cnn_padding must be VALID or SAME, got {self.cnn_padding!r}")
        if self.max_depth <= 0:
            raise ValueError(f"max_depth must be positive, got {self.max_depth}")
        if self.compute_dtype not in ("float32", "bfloat16"):
            raise ValueError(f"compute_dtype must be float32 or bfloat16, got {self.compute_dtype!r}")


#: The convolutions' kernel initialiser (their biases start at zero, `nn.Conv`'s default).
CONV_KERNEL_INIT = nn.initializers.orthogonal(2**0.5)


def _dense(features: int, scale: float = np.sqrt(2), dtype: str = "float32") -> nn.Dense:
    return nn.Dense(
        features, kernel_init=nn.initializers.orthogonal(scale), bias_init=nn.initializers.zeros, dtype=dtype
    )


class ConvEncoder(nn.Module):
    """A ReLU CNN then a Dense layer: (N, H, W, C) float -> float32 (N, features); the layers compute in
    `dtype` (their parameters are float32). On the CPU the convolutions take `agents.conv`'s
    `conv_general_dilated` (the same values, a kernel gradient that XLA:CPU runs fast)."""

    kernels: tuple[int, ...]
    strides: tuple[int, ...]
    channels: tuple[int, ...]
    features: int
    padding: str = "VALID"
    dtype: str = "float32"
    #: Also return the last convolution's ReLU output, float32 (N, H', W', channels[-1]) (ProjNeuralMap
    #: projects it onto its map): the call gives (features, feature map).
    return_features: bool = False

    @nn.compact
    def __call__(self, x: jnp.ndarray, tables: Sequence[jnp.ndarray] | None = None) -> jnp.ndarray:
        """With `tables`, `x` holds int classes (N, H, W, C), channel c embedded by ``tables[c]`` before the
        first convolution (computed as `FoldedConv`); else `x` is the float input (N, H, W, C)."""
        if tables is None:
            x = x.astype(self.dtype)
        for i, (k, s, c) in enumerate(zip(self.kernels, self.strides, self.channels, strict=True)):
            if self.padding == "VALID" and min(x.shape[1:3]) < k:
                raise ConfigError(
                    f"input of {x.shape[1]}x{x.shape[2]} cells is too small for a {k}x{k} VALID convolution; "
                    "use a larger resolution or network.cnn_padding=SAME"
                )
            # Named as flax names them unnamed (Conv_0, Conv_1, ...), so checkpoints hold the same tree.
            if i == 0 and tables is not None:
                x = FoldedConv(c, k, s, self.padding, self.dtype, name="Conv_0")(x, tables)
            else:
                x = nn.Conv(
                    c,
                    (k, k),
                    (s, s),
                    padding=self.padding,
                    kernel_init=CONV_KERNEL_INIT,
                    dtype=self.dtype,
                    conv_general_dilated=conv_for_backend(),
                    name=f"Conv_{i}",
                )(x)
            x = nn.relu(x)
        fmap = x
        x = x.reshape(x.shape[0], -1)
        out = nn.relu(_dense(self.features, dtype=self.dtype)(x)).astype(jnp.float32)
        return (out, fmap.astype(jnp.float32)) if self.return_features else out


class FoldedConv(nn.Module):
    """Embedding lookups then a convolution, as one convolution of one-hot classes (jittable).

    ``conv(concat_c(tables[c][classes[..., c]]), kernel)`` equals ``conv(concat_c(one_hot(classes[..., c])),
    K)`` with ``K[h, w, class of c, o] = sum_e tables[c][class, e] * kernel[h, w, e of c, o]``: zero padding
    of either input adds nothing. The parameters are `nn.Conv`'s (``kernel`` (k, k, sum of the tables'
    widths, features), ``bias``, initialised alike), so the layer replaces an embedded input's `nn.Conv` in
    a checkpoint. The input has as many channels as classes (3 + 11 for the two oracle maps) instead of the
    embeddings' 32, and the tables' gradient is a small contraction of the kernel's instead of a reduction
    over every cell of every map.

    classes int (N, H, W, C), tables C float32 (classes_c, width_c) -> (N, H', W', features) in `dtype`.
    """

    features: int
    kernel_size: int
    stride: int
    padding: str = "VALID"
    dtype: str = "float32"

    @nn.compact
    def __call__(self, classes: jnp.ndarray, tables: Sequence[jnp.ndarray]) -> jnp.ndarray:
        if classes.shape[-1] != len(tables):
            raise ConfigError(f"{classes.shape[-1]} map channel(s) for {len(tables)} embedding table(s)")
        k, widths = self.kernel_size, [int(t.shape[1]) for t in tables]
        # Declared in nn.Conv's order (kernel, then bias), so the same seed gives the same initial values.
        kernel = self.param("kernel", CONV_KERNEL_INIT, (k, k, sum(widths), self.features), jnp.float32)
        bias = self.param("bias", nn.initializers.zeros_init(), (self.features,), jnp.float32)
        starts = np.cumsum([0, *widths])
        folded = jnp.concatenate(
            [
                jnp.einsum("ce,hweo->hwco", t, kernel[:, :, a:b], precision=jax.lax.Precision.HIGHEST)
                for t, a, b in zip(tables, starts[:-1], starts[1:], strict=True)
            ],
            axis=2,
        )
        onehot = jnp.concatenate(
            [
                jax.nn.one_hot(classes[..., c].astype(jnp.int32), t.shape[0], dtype=self.dtype)
                for c, t in enumerate(tables)
            ],
            axis=-1,
        )
        conv = conv_for_backend() or jax.lax.conv_general_dilated
        y = conv(
            onehot,
            folded.astype(self.dtype),
            (self.stride, self.stride),
            self.padding,
            dimension_numbers=("NHWC", "HWIO", "NHWC"),
        )
        return y + bias.astype(self.dtype)


@jax.custom_vjp
def embedding_lookup(table: jnp.ndarray, idx: jnp.ndarray) -> jnp.ndarray:
    """float32 (..., F) rows of `table` (N, F) at int `idx` (...), with a scatter-free gradient.

    The forward pass is the gather `table[idx]`; the table's gradient is ``one_hot(idx)^T @ g``, a
    reduction, where autodiff of the gather would give a scatter-add. XLA:GPU runs a scatter-add whose many
    indices hit few rows as a retry loop of atomics: a 64 x 64 oracle map per sample sends about a billion
    indices of a PPO minibatch to three to eleven rows, and OracleMap trained at 11-19K env steps/s on an
    H200 with `nn.Embed`. The sum is exact up to float summation order.
    """
    return jnp.take(table, idx, axis=0)


def _lookup_fwd(table, idx):
    return jnp.take(table, idx, axis=0), (idx, table.shape[0])


def _lookup_bwd(res, g):
    idx, n = res
    onehot = jax.nn.one_hot(idx.reshape(-1), n, dtype=g.dtype)
    grad = jnp.einsum("bn,bf->nf", onehot, g.reshape(-1, g.shape[-1]), precision=jax.lax.Precision.HIGHEST)
    return grad, None


embedding_lookup.defvjp(_lookup_fwd, _lookup_bwd)


class Embedding(nn.Embed):
    """`nn.Embed` (its parameter ``embedding``, initialiser and forward values) whose table gradient is
    `embedding_lookup`'s reduction: int (...) -> float32 (..., features)."""

    def __call__(self, inputs: jnp.ndarray) -> jnp.ndarray:
        return embedding_lookup(self.embedding, inputs.astype(jnp.int32))

    def table(self) -> jnp.ndarray:
        """float32 (num_embeddings, features): the table itself (for `FoldedConv`)."""
        return self.embedding


class ScannedGRU(nn.Module):
    """A GRU over time (axis 0) whose carry is zeroed where ``resets`` is set (before the step)."""

    @functools.partial(
        nn.scan, variable_broadcast="params", in_axes=0, out_axes=0, split_rngs={"params": False}
    )
    @nn.compact
    def __call__(self, carry: jnp.ndarray, xs: tuple[jnp.ndarray, jnp.ndarray]):
        x, resets = xs
        carry = jnp.where(resets[:, None], jnp.zeros_like(carry), carry)
        carry, y = nn.GRUCell(features=carry.shape[-1])(carry, x)
        return carry, y


def rgbd_input(flat: Mapping[str, jnp.ndarray], config: NetworkConfig) -> jnp.ndarray:
    """float32 (N, R, R, 4): RGB / 255 and depth / max_depth of observations flattened to (N, ...)."""
    rgb = flat["rgb"].astype(jnp.float32) / 255.0
    depth = flat["depth"].astype(jnp.float32) / config.max_depth
    return jnp.concatenate([rgb, depth], axis=-1)


def visual_encoder(config: NetworkConfig, **kwargs) -> ConvEncoder:
    """The RGB-D CNN of every image-reading agent (kernels 8/4/3, strides 4/2/1, channels 32/64/32, Dense
    `visual_features`)."""
    return ConvEncoder(
        (8, 4, 3),
        (4, 2, 1),
        (32, 64, 32),
        config.visual_features,
        config.cnn_padding,
        config.compute_dtype,
        **kwargs,
    )
