"""`agents.conv.conv_general_dilated`: lax's values and gradients, with an explicit kernel gradient."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax import lax

from longhot_mjx.agents.conv import conv_for_backend, conv_general_dilated
from longhot_mjx.agents.layers import ConvEncoder

# (kernel, strides, padding, input size, channels in, channels out): the RGB-D and map encoders' layers,
# SAME with uneven padding, a non-square kernel with unequal strides, explicit padding.
CASES = [
    ((8, 8), (4, 4), "VALID", 64, 4, 32),
    ((4, 4), (2, 2), "VALID", 15, 32, 64),
    ((3, 3), (1, 1), "VALID", 6, 64, 32),
    ((4, 4), (3, 3), "VALID", 32, 32, 8),
    ((2, 2), (1, 1), "VALID", 9, 8, 4),
    ((3, 3), (1, 1), "SAME", 7, 5, 6),
    ((8, 8), (4, 4), "SAME", 21, 4, 8),
    ((4, 4), (3, 3), "SAME", 10, 3, 5),
    ((3, 5), (2, 3), "SAME", 13, 3, 4),
    ((3, 3), (2, 2), ((1, 2), (0, 3)), 11, 2, 3),
]


def _grads(conv, params, x, w):
    def loss(p, x):
        return jnp.sum(jnp.sin(conv.apply(p, x)) * w)

    return jax.jit(jax.grad(loss, argnums=(0, 1)))(params, x)


@pytest.mark.parametrize("kernel,strides,padding,size,cin,cout", CASES)
def test_flax_conv_on_it_has_lax_values_and_gradients(kernel, strides, padding, size, cin, cout):
    x = jax.random.normal(jax.random.PRNGKey(0), (3, size, size, cin))
    init = nn.initializers.orthogonal(2**0.5)
    ref = nn.Conv(cout, kernel, strides, padding=padding, kernel_init=init)
    ours = nn.Conv(
        cout, kernel, strides, padding=padding, kernel_init=init, conv_general_dilated=conv_general_dilated
    )
    params = ref.init(jax.random.PRNGKey(1), x)
    jax.tree.map(np.testing.assert_array_equal, ours.init(jax.random.PRNGKey(1), x), params)
    y = ref.apply(params, x)
    np.testing.assert_allclose(ours.apply(params, x), y, rtol=1e-5, atol=1e-5)
    w = jax.random.normal(jax.random.PRNGKey(2), y.shape)
    g_ref, g_ours = _grads(ref, params, x, w), _grads(ours, params, x, w)
    for a, b in zip(jax.tree.leaves(g_ours), jax.tree.leaves(g_ref), strict=True):
        assert a.shape == b.shape and a.dtype == b.dtype
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4 * float(jnp.max(jnp.abs(b))))
    # The explicit gradient really ran (a custom VJP in the program).
    jaxpr = str(jax.make_jaxpr(jax.grad(lambda p: jnp.sum(ours.apply(p, x))))(params))
    assert "custom_vjp_call" in jaxpr


def test_bfloat16_layer_follows_flax_and_keeps_float32_gradients():
    x = jax.random.normal(jax.random.PRNGKey(0), (4, 64, 64, 4))
    ref = nn.Conv(16, (8, 8), (4, 4), dtype=jnp.bfloat16)
    ours = nn.Conv(16, (8, 8), (4, 4), dtype=jnp.bfloat16, conv_general_dilated=conv_general_dilated)
    params = ref.init(jax.random.PRNGKey(1), x)
    assert ours.apply(params, x).dtype == jnp.bfloat16
    loss = lambda m: lambda p: jnp.sum(m.apply(p, x).astype(jnp.float32) ** 2)  # noqa: E731
    g_ref, g_ours = jax.grad(loss(ref))(params), jax.grad(loss(ours))(params)
    for a, b in zip(jax.tree.leaves(g_ours), jax.tree.leaves(g_ref), strict=True):
        assert a.dtype == jnp.float32
        cosine = float(jnp.vdot(a, b) / (jnp.linalg.norm(a) * jnp.linalg.norm(b)))
        assert cosine > 0.99


NHWC = ("NHWC", "HWIO", "NHWC")


@pytest.mark.parametrize(
    "w_shape,kwargs",
    [
        ((3, 3, 4, 6), {"rhs_dilation": (2, 2)}),
        ((3, 3, 4, 6), {"lhs_dilation": (2, 1), "padding": ((1, 1), (1, 1))}),
        ((3, 3, 2, 6), {"feature_group_count": 2}),
        ((6, 12, 3, 3), {"dimension_numbers": ("NCHW", "OIHW", "NCHW")}),
        ((3, 3, 4, 6), {"padding": ((-1, 0), (0, 0))}),
    ],
)
def test_other_convolutions_pass_through_to_lax(w_shape, kwargs):
    x = jax.random.normal(jax.random.PRNGKey(0), (2, 12, 12, 4))
    w = jax.random.normal(jax.random.PRNGKey(1), w_shape)
    args = {"window_strides": (1, 1), "padding": "SAME", "dimension_numbers": NHWC, **kwargs}
    fn = lambda f: lambda x, w: jnp.sum(jnp.sin(f(x, w, **args)))  # noqa: E731
    jaxpr = str(jax.make_jaxpr(jax.grad(fn(conv_general_dilated), argnums=(0, 1)))(x, w))
    assert "custom_vjp_call" not in jaxpr
    np.testing.assert_array_equal(conv_general_dilated(x, w, **args), lax.conv_general_dilated(x, w, **args))


def test_encoders_take_it_on_the_cpu():
    assert jax.default_backend() == "cpu" and conv_for_backend() is conv_general_dilated
    enc = ConvEncoder((8, 4, 3), (4, 2, 1), (8, 8, 8), 16)
    x = jnp.zeros((2, 40, 40, 4))
    params = enc.init(jax.random.PRNGKey(0), x)
    assert sorted(params["params"]) == ["Conv_0", "Conv_1", "Conv_2", "Dense_0"]
    jaxpr = str(jax.make_jaxpr(jax.grad(lambda p: jnp.sum(enc.apply(p, x))))(params))
    assert jaxpr.count("custom_vjp_call") == 3
