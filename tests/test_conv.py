"""`agents.conv.Conv`: flax's Conv parameters, values and gradients with an explicit weight gradient."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from longhot_mjx.agents.conv import Conv, conv_layer
from longhot_mjx.agents.networks import ConvEncoder

# (kernel, stride, padding, input size, channels in, channels out): the RGB-D and map encoders' layers and
# SAME cases whose padding is uneven.
CASES = [
    (8, 4, "VALID", 64, 4, 32),
    (4, 2, "VALID", 15, 32, 64),
    (3, 1, "VALID", 6, 64, 32),
    (4, 3, "VALID", 32, 32, 8),
    (2, 1, "VALID", 9, 8, 4),
    (3, 1, "SAME", 7, 5, 6),
    (8, 4, "SAME", 21, 4, 8),
    (4, 3, "SAME", 10, 3, 5),
]


@pytest.mark.parametrize("k,s,padding,size,cin,cout", CASES)
def test_conv_equals_flax_conv_in_parameters_values_and_gradients(k, s, padding, size, cin, cout):
    x = jax.random.normal(jax.random.PRNGKey(0), (3, size, size, cin))
    init = nn.initializers.orthogonal(2**0.5)
    ref = nn.Conv(cout, (k, k), (s, s), padding=padding, kernel_init=init)
    ours = Conv(cout, (k, k), (s, s), padding=padding, kernel_init=init)
    params = ref.init(jax.random.PRNGKey(1), x)
    mine = ours.init(jax.random.PRNGKey(1), x)
    assert jax.tree.map(np.shape, mine) == jax.tree.map(np.shape, params)
    for a, b in zip(jax.tree.leaves(mine), jax.tree.leaves(params), strict=True):
        np.testing.assert_array_equal(a, b)
    y = ref.apply(params, x)
    np.testing.assert_allclose(ours.apply(params, x), y, rtol=1e-5, atol=1e-5)
    w = jax.random.normal(jax.random.PRNGKey(2), y.shape)

    def loss(module):
        return lambda p, x: jnp.sum(jnp.sin(module.apply(p, x)) * w)

    g_ref = jax.grad(loss(ref), argnums=(0, 1))(params, x)
    g_ours = jax.jit(jax.grad(loss(ours), argnums=(0, 1)))(params, x)
    for a, b in zip(jax.tree.leaves(g_ours), jax.tree.leaves(g_ref), strict=True):
        assert a.shape == b.shape and a.dtype == b.dtype
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4 * float(jnp.max(jnp.abs(b))))


def test_bfloat16_conv_follows_flax_and_keeps_float32_gradients():
    x = jax.random.normal(jax.random.PRNGKey(0), (4, 64, 64, 4))
    ref = nn.Conv(16, (8, 8), (4, 4), dtype=jnp.bfloat16)
    ours = Conv(16, (8, 8), (4, 4), dtype=jnp.bfloat16)
    params = ref.init(jax.random.PRNGKey(1), x)
    assert ours.apply(params, x).dtype == jnp.bfloat16
    loss = lambda m: lambda p: jnp.sum(m.apply(p, x).astype(jnp.float32) ** 2)  # noqa: E731
    g_ref, g_ours = jax.grad(loss(ref))(params), jax.grad(loss(ours))(params)
    for a, b in zip(jax.tree.leaves(g_ours), jax.tree.leaves(g_ref), strict=True):
        assert a.dtype == jnp.float32
        cosine = float(jnp.vdot(a, b) / (jnp.linalg.norm(a) * jnp.linalg.norm(b)))
        assert cosine > 0.99


def test_encoders_use_it_on_the_cpu_and_bad_layers_raise():
    assert jax.default_backend() == "cpu" and conv_layer() is Conv
    enc = ConvEncoder((8, 4, 3), (4, 2, 1), (8, 8, 8), 16)
    x = jnp.zeros((2, 40, 40, 4))
    params = enc.init(jax.random.PRNGKey(0), x)
    assert sorted(params["params"]) == ["Conv_0", "Conv_1", "Conv_2", "Dense_0"]  # flax's names
    jaxpr = str(jax.make_jaxpr(jax.grad(lambda p: jnp.sum(enc.apply(p, x))))(params))
    assert jaxpr.count("custom_vjp_call") == 3
    with pytest.raises(ValueError, match="square"):
        Conv(4, (3, 2)).init(jax.random.PRNGKey(0), x)
    with pytest.raises(ValueError, match="padding"):
        Conv(4, (3, 3), padding="CIRCULAR").init(jax.random.PRNGKey(0), x)
