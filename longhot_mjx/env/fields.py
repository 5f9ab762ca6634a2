"""Look-ups into the pooled geodesic fields (jittable)."""

from __future__ import annotations

import jax.numpy as jnp


def cell_of(xy: jnp.ndarray, origin: jnp.ndarray, cell_size: float, shape: tuple[int, int]) -> jnp.ndarray:
    """int32 (..., 2) cell (iy, ix) under world points (..., 2), clipped to the grid."""
    ij = jnp.floor((xy - origin) / cell_size).astype(jnp.int32)
    ix = jnp.clip(ij[..., 0], 0, shape[1] - 1)
    iy = jnp.clip(ij[..., 1], 0, shape[0] - 1)
    return jnp.stack([iy, ix], axis=-1)


def field_at(field: jnp.ndarray, origin: jnp.ndarray, cell_size: float, xy: jnp.ndarray) -> jnp.ndarray:
    """Value of a field (..., H, W) at the cell under one world point (2,), or (H, W) at points (..., 2)."""
    c = cell_of(xy, origin, cell_size, field.shape[-2:])
    if field.ndim > 2:
        return field[..., c[0], c[1]]
    return field[c[..., 0], c[..., 1]]


# Pooled look-ups: index the pool's (P, ..., H, W) arrays with the episode and the cells in ONE gather.
# Slicing ``fields[ep]`` first would, under vmap over many worlds, copy a whole field per world.


def pooled_grid_at(
    grid: jnp.ndarray, ep: jnp.ndarray, origin: jnp.ndarray, cell_size: float, xy: jnp.ndarray
):
    """Values of episode `ep`'s (P, H, W) grid at the cells under points (..., 2)."""
    c = cell_of(xy, origin, cell_size, grid.shape[-2:])
    return grid[ep, c[..., 0], c[..., 1]]


def pooled_field_interp(
    fields: jnp.ndarray, ep: jnp.ndarray, origin: jnp.ndarray, cell_size: float, xy: jnp.ndarray
) -> jnp.ndarray:
    """Bilinear value of episode `ep`'s field (P, H, W) or (P, K, H, W) at one point (2,)."""
    h, w = fields.shape[-2:]
    g = (xy - origin) / cell_size - 0.5
    g0 = jnp.floor(g)
    t = g - g0
    ix0 = jnp.clip(g0[0].astype(jnp.int32), 0, w - 1)
    iy0 = jnp.clip(g0[1].astype(jnp.int32), 0, h - 1)
    ix = jnp.stack([ix0, jnp.clip(ix0 + 1, 0, w - 1)])
    iy = jnp.stack([iy0, jnp.clip(iy0 + 1, 0, h - 1)])
    if fields.ndim == 4:
        # Advanced indices split by a slice: NumPy rules put the (2, 2) index dims first, K last.
        f = jnp.moveaxis(fields[ep, :, iy[:, None], ix[None, :]], -1, 0)  # (K, 2, 2)
    else:
        f = fields[ep, iy[:, None], ix[None, :]]  # (2, 2)
    wx = jnp.stack([1 - t[0], t[0]])
    wy = jnp.stack([1 - t[1], t[1]])
    return jnp.einsum("...yx,y,x->...", f, wy, wx)
