"""Pooled field look-ups: one gather per (episode, cell), bilinear between cell centres."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from longhot_mjx.env.fields import pooled_field_interp, pooled_grid_at


def bilinear(field: np.ndarray, origin: np.ndarray, cell: float, xy: np.ndarray) -> float:
    g = (xy - origin) / cell - 0.5
    x0, y0 = int(np.floor(g[0])), int(np.floor(g[1]))
    tx, ty = g[0] - x0, g[1] - y0
    f = field
    return float(
        f[y0, x0] * (1 - tx) * (1 - ty)
        + f[y0, x0 + 1] * tx * (1 - ty)
        + f[y0 + 1, x0] * (1 - tx) * ty
        + f[y0 + 1, x0 + 1] * tx * ty
    )


@pytest.mark.parametrize("k", [1, 2, 3])
def test_pooled_interp_matches_a_reference(k):
    rng = np.random.default_rng(k)
    fields = rng.random((4, k, 30, 40)).astype(np.float32)
    origin, cell = np.array([-0.2, -0.2]), 0.1
    for ep in range(4):
        xy = rng.uniform([0.5, 0.5], [3.5, 2.5])
        got = np.asarray(pooled_field_interp(fields, ep, origin, cell, xy))
        want = [bilinear(fields[ep, j], origin, cell, xy) for j in range(k)]
        np.testing.assert_allclose(got, want, rtol=1e-5)
        np.testing.assert_allclose(
            float(pooled_field_interp(fields[:, 0], ep, origin, cell, xy)), want[0], rtol=1e-5
        )


def test_pooled_lookups_under_vmap():
    rng = np.random.default_rng(0)
    grid = rng.random((5, 20, 20)).astype(np.float32)
    eps = np.array([4, 0, 2])
    pts = np.array([[0.31, 0.52], [1.05, 1.05], [1.7, 0.2]])
    got = jax.vmap(lambda e, p: pooled_grid_at(jax.numpy.asarray(grid), e, np.zeros(2), 0.1, p))(eps, pts)
    want = [grid[e, int(p[1] / 0.1), int(p[0] / 0.1)] for e, p in zip(eps, pts, strict=True)]
    np.testing.assert_allclose(np.asarray(got), want)
