"""`lax.conv_general_dilated` with an explicit kernel gradient, for `flax.linen.Conv` on XLA:CPU (jittable).

Inside a whole PPO update, XLA:CPU lowers the kernel gradient of a strided convolution (a convolution with a
dilated right-hand side and the batch as contracted dimension) to a slow generic loop: on a 2-core CPU the
first RGB-D layer's kernel gradient of a 512-sample minibatch took 3.6 s, against 0.2 s for the same
computation compiled on its own. `conv_general_dilated` computes that gradient as a plain convolution of
transposed operands (the input's channels as batch, the samples as contracted features), which XLA:CPU runs
at full speed; forward values and the input gradient are XLA's own.

It has `lax.conv_general_dilated`'s signature, so it goes into ``nn.Conv(..., conv_general_dilated=...)``:
the layer, its parameters and its checkpoints stay flax's. `conv_for_backend()` gives it on the CPU backend
and None (flax's default, `lax.conv_general_dilated`) elsewhere: GPUs run the gradient fast already.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from typing import Any

import jax
import jax.numpy as jnp
from jax import lax

_DIMS = ("NHWC", "HWIO", "NHWC")
Pads = tuple[tuple[int, int], tuple[int, int]]


def conv_general_dilated(
    lhs: jax.Array,
    rhs: jax.Array,
    window_strides: Sequence[int],
    padding: str | Sequence[tuple[int, int]],
    lhs_dilation: Sequence[int] | None = None,
    rhs_dilation: Sequence[int] | None = None,
    dimension_numbers: Any = None,
    feature_group_count: int = 1,
    batch_group_count: int = 1,
    precision: Any = None,
    preferred_element_type: Any = None,
) -> jax.Array:
    """`lax.conv_general_dilated`; a 2-D NHWC x HWIO convolution without dilation, groups or negative
    padding takes the explicit kernel gradient, anything else is passed through unchanged."""
    plain = lambda: lax.conv_general_dilated(  # noqa: E731
        lhs,
        rhs,
        window_strides,
        padding,
        lhs_dilation,
        rhs_dilation,
        dimension_numbers,
        feature_group_count,
        batch_group_count,
        precision,
        preferred_element_type,
    )
    if lhs.ndim != 4 or rhs.ndim != 4:
        return plain()
    dims = lax.conv_dimension_numbers(lhs.shape, rhs.shape, dimension_numbers)
    dilated = any(d != 1 for d in (*(lhs_dilation or ()), *(rhs_dilation or ())))
    if (
        dims != lax.conv_dimension_numbers(lhs.shape, rhs.shape, _DIMS)
        or dilated
        or feature_group_count != 1
        or batch_group_count != 1
        or preferred_element_type is not None
    ):
        return plain()
    strides = tuple(int(s) for s in window_strides)
    if isinstance(padding, str):
        pads = lax.padtype_to_pads(lhs.shape[1:3], rhs.shape[:2], strides, padding)
    else:
        pads = padding
    pads = tuple((int(lo), int(hi)) for lo, hi in pads)
    if any(p < 0 for pair in pads for p in pair):
        return plain()
    return _conv2d(lhs, rhs, strides, pads, precision)


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3, 4))
def _conv2d(x: jax.Array, w: jax.Array, strides: tuple[int, int], pads: Pads, precision: Any) -> jax.Array:
    """(N, H, W, C_in) * (kh, kw, C_in, C_out) -> (N, H', W', C_out) with explicit padding."""
    return lax.conv_general_dilated(x, w, strides, pads, dimension_numbers=_DIMS, precision=precision)


def _conv2d_fwd(x, w, strides, pads, precision):
    return _conv2d(x, w, strides, pads, precision), (x, w)


def _conv2d_bwd(strides, pads, precision, res, g):
    x, w = res
    # The convolution is linear in x: its transpose is XLA's input gradient, without recomputing the output.
    (dx,) = jax.linear_transpose(
        lambda x: lax.conv_general_dilated(x, w, strides, pads, dimension_numbers=_DIMS, precision=precision),
        jax.ShapeDtypeStruct(x.shape, x.dtype),
    )(g)
    kh, kw = w.shape[:2]
    # dW[i, j, c, o] = sum over n, h, w of xp[n, sh*h + i, sw*w + j, c] * g[n, h, w, o] (xp: x padded): a
    # convolution of xp as (C_in, H, W, N) with g as an (h, w, N, C_out) kernel dilated by the strides.
    dw = lax.conv_general_dilated(
        jnp.transpose(jnp.pad(x, ((0, 0), *pads, (0, 0))), (3, 1, 2, 0)),
        jnp.transpose(g, (1, 2, 0, 3)),
        (1, 1),
        "VALID",
        rhs_dilation=strides,
        dimension_numbers=_DIMS,
        precision=precision,
    )
    return dx, jnp.transpose(dw[:, :kh, :kw, :], (1, 2, 0, 3)).astype(w.dtype)


_conv2d.defvjp(_conv2d_fwd, _conv2d_bwd)


def conv_for_backend() -> Callable[..., jax.Array] | None:
    """`conv_general_dilated` on the CPU backend, else None (flax's default); for ``nn.Conv``'s
    ``conv_general_dilated`` argument (host; called while tracing)."""
    return conv_general_dilated if jax.default_backend() == "cpu" else None
