"""A 2-D convolution layer whose weight gradient is an explicit convolution, for XLA:CPU (jittable).

Inside a whole PPO update, XLA:CPU lowers the kernel gradient of a strided convolution (a convolution with a
dilated right-hand side and the batch as contracted dimension) to a slow generic loop: on a 2-core CPU the
first RGB-D layer's kernel gradient of a 512-sample minibatch took 3.6 s, against 0.2 s for the same
computation compiled on its own. `conv2d` computes that gradient as a plain convolution over transposed
operands (the channels of the input as batch, the samples as the contracted features), which XLA:CPU runs
at full speed; forward values and the input gradient are XLA's own.

`Conv` has `flax.linen.Conv`'s parameters (``kernel`` (k, k, C_in, C_out), ``bias`` (C_out,)), initialiser
calls and values, so checkpoints do not depend on which of the two built a network. `conv_layer()` picks it
on the CPU backend and `flax.linen.Conv` elsewhere (GPUs run the gradient fast already).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp
from jax import lax

_DIMS = ("NHWC", "HWIO", "NHWC")


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3))
def conv2d(x: jnp.ndarray, w: jnp.ndarray, stride: int, padding: str) -> jnp.ndarray:
    """(N, H, W, C_in) * (k, k, C_in, C_out) -> (N, H', W', C_out), `padding` "VALID" or "SAME"."""
    return lax.conv_general_dilated(x, w, (stride, stride), padding, dimension_numbers=_DIMS)


def _conv2d_fwd(x, w, stride, padding):
    return conv2d(x, w, stride, padding), (x, w)


def _conv2d_bwd(stride, padding, res, g):
    x, w = res
    _, input_vjp = jax.vjp(
        lambda x: lax.conv_general_dilated(x, w, (stride, stride), padding, dimension_numbers=_DIMS), x
    )
    (dx,) = input_vjp(g)
    k = w.shape[0]
    if padding == "SAME":
        pads = lax.padtype_to_pads(x.shape[1:3], w.shape[:2], (stride, stride), "SAME")
        x = jnp.pad(x, ((0, 0), *pads, (0, 0)))
    # dW[i, j, c, o] = sum over n, h, w of x[n, s*h + i, s*w + j, c] * g[n, h, w, o]: a convolution of
    # x as (C_in, H, W, N) with g as an (h, w, N, C_out) kernel dilated by the stride.
    dw = lax.conv_general_dilated(
        jnp.transpose(x, (3, 1, 2, 0)),
        jnp.transpose(g, (1, 2, 0, 3)),
        (1, 1),
        "VALID",
        rhs_dilation=(stride, stride),
        dimension_numbers=_DIMS,
    )
    return dx, jnp.transpose(dw[:, :k, :k, :], (1, 2, 0, 3)).astype(w.dtype)


conv2d.defvjp(_conv2d_fwd, _conv2d_bwd)


class Conv(nn.Module):
    """`flax.linen.Conv` (square kernel, equal strides, "SAME" or "VALID", float32 parameters) on `conv2d`:
    (N, H, W, C_in) -> (N, H', W', features) in `dtype`."""

    features: int
    kernel_size: tuple[int, int]
    strides: tuple[int, int] = (1, 1)
    padding: str = "SAME"
    kernel_init: Callable[..., Any] = nn.initializers.lecun_normal()
    bias_init: Callable[..., Any] = nn.initializers.zeros
    dtype: Any = None

    @nn.compact
    def __call__(self, x: jnp.ndarray) -> jnp.ndarray:
        (kh, kw), (sh, sw) = self.kernel_size, self.strides
        if kh != kw or sh != sw:
            raise ValueError(
                f"Conv takes square kernels and equal strides, got {self.kernel_size} and {self.strides}"
            )
        if self.padding not in ("VALID", "SAME"):
            raise ValueError(f"padding must be VALID or SAME, got {self.padding!r}")
        kernel = self.param("kernel", self.kernel_init, (kh, kw, x.shape[-1], self.features), jnp.float32)
        bias = self.param("bias", self.bias_init, (self.features,), jnp.float32)
        x, kernel, bias = nn.dtypes.promote_dtype(x, kernel, bias, dtype=self.dtype)
        return conv2d(x, kernel, sh, self.padding) + bias


def conv_layer() -> type[nn.Module]:
    """`Conv` on the CPU backend, `flax.linen.Conv` on others (host; called while tracing)."""
    return Conv if jax.default_backend() == "cpu" else nn.Conv
