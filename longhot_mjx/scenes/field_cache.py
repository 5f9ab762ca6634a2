"""Fast-marching distance fields of one scene, narrowed to a band and cached, for episode sampling.

Host-only (NumPy / scikit-fmm). Sampling draws its candidate cells from a superset that a field bounds
(`scenes.episodes`): the goal's distance at every navigable cell. A field from a source is computed only
on the window of the grid that a path of the band's length can reach (`windowed_field`), and kept per
scene in a small LRU (`GeodesicCache`, one per scene, kind and process through `scene_cache`), so that the
goals tried in one scene share their fields.

Two kinds of field (`FIELD_KINDS`): ``"marching"``, `marching.marching_field` (the episode pool's fields,
within about 1 % of the exact distances, docs/geodesics.md), which the Long-HOT sampler uses; and
``"navigable"``, `OccupancyGrid.geodesic_field` (fast marching on the navigable cells alone, up to 10 %
long), on which MultiON's episodes of its version 1 are sampled and checked (`scenes.multion_episodes`).
"""

from __future__ import annotations

import collections
import functools
import math

import numpy as np

from longhot_mjx.scenes.marching import marching_domain, marching_field
from longhot_mjx.scenes.occupancy import OccupancyGrid
from longhot_mjx.scenes.records import POSITION_DECIMALS
from longhot_mjx.scenes.splits import load_grid

#: Cells of margin around a narrow-band field's window.
WINDOW_MARGIN = 3
#: Cache size (fields) of one scene's `GeodesicCache`.
FIELDS_PER_SCENE = 16
#: The kinds of field a `GeodesicCache` computes (module docstring).
FIELD_KINDS = ("marching", "navigable")


def windowed_field(
    grid: OccupancyGrid,
    cell: np.ndarray,
    band: float | None,
    domain: np.ndarray | None = None,
    kind: str = "marching",
) -> np.ndarray:
    """The field of `kind` (`FIELD_KINDS`) from the centre of `cell`, narrowed to `band` metres.

    A path no longer than `band` stays within `band` of its source, so the fast march runs on the square
    window of half-side ``band + WINDOW_MARGIN`` around the source only (much faster than the whole grid
    for a narrow band). Values agree with the whole-grid field to the marching scheme's accuracy (mm).
    `domain`: the grid's `marching.marching_domain`, when known (``"marching"`` only).

    Returns:
      float32 ``(H, W)``, inf beyond `band`, off the window, or not navigable.
    Raises:
      ValueError: for a `kind` not in `FIELD_KINDS`.
    """
    if kind not in FIELD_KINDS:
        raise ValueError(f"field kind {kind!r} is not one of {', '.join(FIELD_KINDS)}")
    cy, cx = int(cell[0]), int(cell[1])
    if kind == "marching" and domain is None:
        domain = marching_domain(grid)
    src = grid.to_world(np.array([cy, cx]))

    def march(g: OccupancyGrid, dom: np.ndarray | None, max_distance: float | None) -> np.ndarray:
        if kind == "navigable":
            return g.geodesic_field(src, max_distance=max_distance)
        return marching_field(g, src, max_distance=max_distance, domain=dom)

    if band is None:
        return march(grid, domain, None)
    r = int(math.ceil(band / grid.cell_size)) + WINDOW_MARGIN
    h, w = grid.shape
    y0, y1, x0, x1 = max(cy - r, 0), min(cy + r + 1, h), max(cx - r, 0), min(cx + r + 1, w)
    if (y0, x0, y1, x1) == (0, 0, h, w):
        return march(grid, domain, band)
    sub = OccupancyGrid(
        navigable=grid.navigable[y0:y1, x0:x1],
        origin=grid.origin + np.array([x0, y0]) * grid.cell_size,
        cell_size=grid.cell_size,
        clearance=grid.clearance[y0:y1, x0:x1],
        labels=grid.labels[y0:y1, x0:x1],
    )
    out = np.full((h, w), np.inf, np.float32)
    out[y0:y1, x0:x1] = march(sub, None if domain is None else domain[y0:y1, x0:x1], band)
    return out


class GeodesicCache:
    """Geodesic fields of one grid, cached by (source cell, band); an LRU of at most `max_fields` fields.

    Sources are snapped to cell centres, so two points in one cell share a field. The band (the fields'
    `max_distance`) is part of the key: a narrow field is never served for a wider band.

    Attributes:
      grid: the scene's `OccupancyGrid`.
      kind: the fields' kind (`FIELD_KINDS`).
      cells: int64 ``(M, 2)`` navigable cells ``(iy, ix)``; centres: float64 ``(M, 2)`` their world centres.
    """

    def __init__(self, grid: OccupancyGrid, max_fields: int = FIELDS_PER_SCENE, kind: str = "marching"):
        if kind not in FIELD_KINDS:
            raise ValueError(f"field kind {kind!r} is not one of {', '.join(FIELD_KINDS)}")
        self.kind = kind
        self.grid = grid
        self.cells = grid.navigable_cells()
        self.centres = np.round(grid.to_world(self.cells), POSITION_DECIMALS)
        self.flat_cells = self.cells[:, 0] * grid.shape[1] + self.cells[:, 1]
        self._fields: collections.OrderedDict[tuple[int, int, float | None], np.ndarray] = (
            collections.OrderedDict()
        )
        self.max_fields = max_fields
        self.computed = 0
        self.domain = marching_domain(grid) if kind == "marching" else None

    def field(self, xy: np.ndarray, band: float | None = None) -> np.ndarray:
        """float32 ``(H, W)`` distances from the centre of the cell under `xy` (inf beyond `band`)."""
        cell = self.grid.to_cell(np.asarray(xy, np.float64))
        key = (int(cell[0]), int(cell[1]), None if band is None else float(band))
        f = self._fields.get(key)
        if f is not None:
            self._fields.move_to_end(key)
            return f
        f = windowed_field(self.grid, cell, band, self.domain, self.kind)
        f.setflags(write=False)
        self._fields[key] = f
        self.computed += 1
        if len(self._fields) > self.max_fields:
            self._fields.popitem(last=False)
        return f

    def at_cells(self, xy: np.ndarray, band: float | None = None) -> np.ndarray:
        """float32 ``(M,)`` distances from `xy` to every navigable cell (the order of `cells`)."""
        return self.field(xy, band).ravel()[self.flat_cells]

    def distance(self, src: np.ndarray, dst: np.ndarray, band: float | None = None) -> np.ndarray:
        """float64 ``(...)`` distances from the point `src` to points `dst` ``(..., 2)``."""
        return self.grid.lookup(self.field(src, band), np.asarray(dst, np.float64)).astype(np.float64)


@functools.lru_cache(maxsize=4)
def scene_cache(family: str, seed: int, kind: str = "marching") -> GeodesicCache:
    """The `GeodesicCache` of one scene and field kind, built once per process (a few are kept)."""
    return GeodesicCache(load_grid(family, int(seed)), kind=kind)
