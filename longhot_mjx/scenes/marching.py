"""Geodesic distance fields of scenes by fast marching (host-only, scikit-fmm), at a measured accuracy.

These fields feed the shaping rewards, the energy metric and the oracle agents through the episode pool,
and bound the candidate cells of episode sampling; exact point-to-point distances come from
`scenes.geodesics`. Three choices keep second-order marching on 0.1 m cells close to the exact distances
(measured in ``docs/geodesics.md`` and bounded by a test):

1. *Domain.* Marching runs on the cells whose centre is farther than ``r - h/√2`` from every box (``r``
   the agent radius, ``h`` the cell size), i.e. whose square may reach the free space, and that touch a
   navigable cell (8-neighbours). A mask of navigable centres alone puts the marching boundary up to
   half a cell inside the free space, so a front bending round a corner went round a larger one and ran
   long (up to 8.5 % on 0.1 m cells). Keeping to the cells next to navigable ones, and dropping the added
   cells of any marching component that would join two navigable components, means the wider domain
   never opens a passage the agent cannot take.
2. *Start.* Inside the disc around the source of radius ``max(min(2h, r), c - r)``, ``c`` the source's
   clearance, distances are Euclidean (every point of the disc sees the source when the radius is at most
   ``c - r``); the front starts on that circle, so it marches less far and from an exact start.
3. *Floor.* A geodesic is never shorter than the straight line, so the field is raised to the Euclidean
   distance where second-order marching undershoots it.

Values are defined at the navigable cells of the source's 4-connected component (`UNREACHABLE` elsewhere).
"""

from __future__ import annotations

import math

import numpy as np
import scipy.ndimage as ndi
import skfmm

from longhot_mjx.scenes.floorplan import AGENT_RADIUS
from longhot_mjx.scenes.occupancy import UNREACHABLE, OccupancyGrid

_EIGHT = np.ones((3, 3), bool)


def marching_domain(grid: OccupancyGrid, agent_radius: float = AGENT_RADIUS) -> np.ndarray:
    """bool ``(H, W)``: the cells fast marching runs on (item 1 of the module docstring)."""
    nav = grid.navigable
    near = ndi.binary_dilation(nav, structure=_EIGHT)
    domain = nav | (near & (grid.clearance > agent_radius - grid.cell_size / math.sqrt(2)))
    labels, n = ndi.label(domain)
    if n:
        # A marching component holding cells of two navigable components would let fronts through a gap
        # narrower than the agent: drop its added cells.
        m = int(grid.labels.max()) + 1
        pairs = np.unique(labels[nav].astype(np.int64) * m + grid.labels[nav])
        joined = (np.bincount(pairs // m, minlength=n + 1) > 1)[labels]
        domain &= ~joined | nav
    return domain


def marching_field(
    grid: OccupancyGrid,
    source_xy: np.ndarray,
    max_distance: float | None = None,
    agent_radius: float = AGENT_RADIUS,
    domain: np.ndarray | None = None,
) -> np.ndarray:
    """Geodesic distance (m) from `source_xy` to every cell centre, by second-order fast marching.

    Args:
      grid: the scene's grid (its `clearance` must be the true distance to the boxes).
      source_xy: a world point on a navigable cell (not necessarily its centre).
      max_distance: if set, march only that far (narrow band); farther cells are `UNREACHABLE`.
      domain: `marching_domain` of `grid`, when already known.
    Returns:
      float32 ``(H, W)``, `UNREACHABLE` off the source's navigable component or beyond `max_distance`.
    Raises:
      ValueError: if the source is not on a navigable cell.
    """
    src = np.asarray(source_xy, np.float64).reshape(2)
    cell = grid.to_cell(src)
    if not grid.navigable[cell[0], cell[1]]:
        raise ValueError(f"geodesic source {tuple(np.round(src, 3))} is not on a navigable cell")
    h, w = grid.shape
    ys = grid.origin[1] + (np.arange(h) + 0.5) * grid.cell_size
    xs = grid.origin[0] + (np.arange(w) + 0.5) * grid.cell_size
    euclid = np.hypot(xs[None, :] - src[0], ys[:, None] - src[1])
    # The source's clearance is at least its cell centre's minus the distance to that centre (1-Lipschitz).
    c = float(grid.clearance[cell[0], cell[1]]) - float(euclid[cell[0], cell[1]])
    r0 = max(min(2 * grid.cell_size, agent_radius), c - agent_radius)
    if max_distance:
        r0 = min(r0, float(max_distance))
    domain = marching_domain(grid, agent_radius) if domain is None else domain
    phi = np.ma.MaskedArray(euclid - r0, mask=~domain)
    kwargs = {"narrow": float(max_distance)} if max_distance else {}
    dist = skfmm.distance(phi, dx=grid.cell_size, order=2, **kwargs)
    out = np.asarray(np.ma.filled(dist.astype(np.float64), np.nan)) + r0
    inside = euclid <= r0
    out[inside] = euclid[inside]
    out = np.maximum(out, euclid)  # nan stays nan
    out[~np.isfinite(out) | ~grid.navigable] = UNREACHABLE
    if max_distance:
        out[out > max_distance] = UNREACHABLE
    out[grid.labels != grid.labels[cell[0], cell[1]]] = UNREACHABLE
    return out.astype(np.float32)
