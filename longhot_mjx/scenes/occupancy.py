"""Occupancy grids and geodesic distance fields of floor plans (host-only, NumPy/scikit-fmm).

A cell is *navigable* when its centre lies inside the apartment and an agent disc of radius
`AGENT_RADIUS` centred there touches no wall or furniture box (exact point-to-box distances, so the grid
agrees with the continuous collision test of the environment). Geodesic distances are fast-marching
solutions (scikit-fmm, second order) of the eikonal equation on the navigable cells.

Grid convention: ``mask[iy, ix]``; cell ``(iy, ix)`` has its centre at
``origin + ((ix + 0.5) * cell_size, (iy + 0.5) * cell_size)``.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.ndimage as ndi
import skfmm

from longhot_mjx.scenes.floorplan import AGENT_RADIUS, FloorPlan

UNREACHABLE = np.inf


def box_distances(points: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Euclidean distance from each point to the nearest box (0 inside a box).

    Args:
      points: float ``(..., 2)`` planar points.
      boxes: float ``(N, 4)`` footprints ``[xmin, ymin, xmax, ymax]``.
    Returns:
      float64 ``(...)`` distances (``inf`` when there are no boxes).
    """
    pts = np.asarray(points, np.float64)
    out = np.full(pts.shape[:-1], np.inf)
    for b in np.asarray(boxes, np.float64).reshape(-1, 4):
        dx = np.maximum(np.maximum(b[0] - pts[..., 0], pts[..., 0] - b[2]), 0.0)
        dy = np.maximum(np.maximum(b[1] - pts[..., 1], pts[..., 1] - b[3]), 0.0)
        np.minimum(out, np.hypot(dx, dy), out=out)
    return out


def grid_shape_of(width: float, depth: float, cell_size: float = 0.1, pad: float = 0.2) -> tuple[int, int]:
    """(H, W) of the grid over ``[-pad, width + pad] x [-pad, depth + pad]`` (`cell_centres`'s), without
    building it."""
    nx = int(np.ceil((width + 2 * pad) / cell_size - 1e-9))
    ny = int(np.ceil((depth + 2 * pad) / cell_size - 1e-9))
    return ny, nx


def cell_centres(
    width: float, depth: float, cell_size: float = 0.1, pad: float = 0.2
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The grid over ``[-pad, width + pad] x [-pad, depth + pad]``.

    Returns:
      origin float64 ``(2,)``, centres float64 ``(H, W, 2)``, and bool ``(H, W)`` for centres strictly
      inside the apartment.
    """
    origin = np.array([-pad, -pad])
    ny, nx = grid_shape_of(width, depth, cell_size, pad)
    xs = origin[0] + (np.arange(nx) + 0.5) * cell_size
    ys = origin[1] + (np.arange(ny) + 0.5) * cell_size
    pts = np.stack(np.meshgrid(xs, ys, indexing="xy"), axis=-1)
    inside = (pts[..., 0] > 0) & (pts[..., 0] < width) & (pts[..., 1] > 0) & (pts[..., 1] < depth)
    return origin, pts, inside


def count_components(navigable: np.ndarray) -> int:
    """Number of 4-connected components of True cells."""
    return int(ndi.label(navigable)[1])


@dataclasses.dataclass(frozen=True)
class OccupancyGrid:
    """The navigable cells of one plan.

    Attributes:
      navigable: bool ``(H, W)``, True where an agent centre may stand.
      origin: float ``(2,)`` world position of the grid's lower-left corner.
      cell_size: edge of a square cell in metres.
      clearance: float32 ``(H, W)`` distance from each cell centre to the nearest obstacle box.
      labels: int32 ``(H, W)`` 4-connected component label of each navigable cell (0 elsewhere).
    """

    navigable: np.ndarray
    origin: np.ndarray
    cell_size: float
    clearance: np.ndarray
    labels: np.ndarray

    @classmethod
    def from_plan(
        cls, plan: FloorPlan, cell_size: float = 0.1, agent_radius: float = AGENT_RADIUS, pad: float = 0.2
    ) -> OccupancyGrid:
        """Rasterise `plan`, inflating every box by `agent_radius`."""
        origin, pts, inside = cell_centres(plan.width, plan.depth, cell_size, pad)
        clearance = box_distances(pts, plan.obstacle_boxes)
        navigable = inside & (clearance > agent_radius)
        labels = ndi.label(navigable)[0].astype(np.int32)
        return cls(
            navigable=navigable,
            origin=origin,
            cell_size=float(cell_size),
            clearance=clearance.astype(np.float32),
            labels=labels,
        )

    @property
    def shape(self) -> tuple[int, int]:
        return self.navigable.shape  # type: ignore[return-value]

    def num_components(self) -> int:
        """Number of 4-connected components of navigable cells."""
        return int(self.labels.max())

    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        """int64 ``(..., 2)`` cell indices ``(iy, ix)`` of world points ``(..., 2)`` (clipped to the grid)."""
        xy = np.asarray(xy, np.float64)
        ij = np.floor((xy - self.origin) / self.cell_size).astype(np.int64)
        ix = np.clip(ij[..., 0], 0, self.shape[1] - 1)
        iy = np.clip(ij[..., 1], 0, self.shape[0] - 1)
        return np.stack([iy, ix], axis=-1)

    def to_world(self, cell: np.ndarray) -> np.ndarray:
        """float64 ``(..., 2)`` world centres of cells ``(..., 2)`` given as ``(iy, ix)``."""
        cell = np.asarray(cell)
        return self.origin + (cell[..., ::-1].astype(np.float64) + 0.5) * self.cell_size

    def is_navigable(self, xy: np.ndarray) -> np.ndarray:
        """bool ``(...)``: whether the cell under each world point is navigable."""
        c = self.to_cell(xy)
        return self.navigable[c[..., 0], c[..., 1]]

    def navigable_cells(self) -> np.ndarray:
        """int64 ``(M, 2)`` ``(iy, ix)`` of every navigable cell, in row-major order."""
        return np.argwhere(self.navigable)

    def geodesic_field(self, source_xy: np.ndarray, max_distance: float | None = None) -> np.ndarray:
        """Geodesic distance (m) from `source_xy` to every cell centre.

        The source is a world point (it need not be a cell centre). Cells not navigable, not reachable,
        or farther than `max_distance` hold `UNREACHABLE`.

        Returns:
          float32 ``(H, W)``.
        """
        src = np.asarray(source_xy, np.float64)
        cell = self.to_cell(src)
        if not self.navigable[cell[0], cell[1]]:
            raise ValueError(f"geodesic source {tuple(np.round(src, 3))} is not on a navigable cell")
        h, w = self.shape
        # A small disc around the source as the zero level set: the FMM measures distance to the disc,
        # and the disc's radius is added back (exact in free space, second order elsewhere). A radius of
        # two cells: with one, a source on a cell centre puts its four neighbours exactly on the level set
        # and the FMM starts about 0.07 m long. Inside the disc Euclid is exact: two points closer than the
        # agent radius that both clear every box by more than it are joined by a segment that misses them.
        r0 = min(2 * self.cell_size, AGENT_RADIUS)
        ys = self.origin[1] + (np.arange(h) + 0.5) * self.cell_size
        xs = self.origin[0] + (np.arange(w) + 0.5) * self.cell_size
        euclid = np.hypot(xs[None, :] - src[0], ys[:, None] - src[1])
        phi = np.ma.MaskedArray(euclid - r0, mask=~self.navigable)
        kwargs = {"narrow": float(max_distance)} if max_distance else {}
        dist = skfmm.distance(phi, dx=self.cell_size, order=2, **kwargs)
        out = np.asarray(np.ma.filled(dist.astype(np.float64), np.nan)) + r0
        inside = euclid <= r0
        out[inside] = euclid[inside]
        out[~np.isfinite(out)] = UNREACHABLE
        if max_distance:
            out[out > max_distance] = UNREACHABLE
        # Keep only the source's component (the FMM also fills disconnected pockets from nothing).
        out[self.labels != self.labels[cell[0], cell[1]]] = UNREACHABLE
        return out.astype(np.float32)

    def lookup(self, field: np.ndarray, xy: np.ndarray) -> np.ndarray:
        """Value of a field at the cells under world points ``(..., 2)``."""
        c = self.to_cell(xy)
        return field[c[..., 0], c[..., 1]]

    def cell_graph(self):
        """The 8-connected graph of navigable cells, edges weighted by their length in metres.

        Returns:
          idx int64 (H, W) node index of each cell (-1 where not navigable), cells int64 (M, 2) the node
          cells, and graph a scipy CSR matrix (M, M).
        """
        import scipy.sparse as sp

        h, w = self.shape
        idx = -np.ones((h, w), np.int64)
        cells = self.navigable_cells()
        idx[cells[:, 0], cells[:, 1]] = np.arange(len(cells))
        rows, cols, vals = [], [], []
        for dy, dx in [(0, 1), (1, 0), (1, 1), (1, -1)]:
            xa, xb = (slice(0, w - dx), slice(dx, w)) if dx >= 0 else (slice(-dx, w), slice(0, w + dx))
            a, b = idx[0 : h - dy, xa], idx[dy:h, xb]
            ok = (a >= 0) & (b >= 0)
            rows.append(a[ok])
            cols.append(b[ok])
            vals.append(np.full(ok.sum(), np.hypot(dx, dy) * self.cell_size))
        graph = sp.coo_matrix(
            (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
            shape=(len(cells), len(cells)),
        ).tocsr()
        return idx, cells, graph

    def dijkstra_field(self, source_xy: np.ndarray) -> np.ndarray:
        """Reference geodesic field by Dijkstra on the 8-connected cell graph (scipy.sparse.csgraph).

        Slower and octile-biased (up to ~8% long); used to cross-check `geodesic_field`.
        """
        from scipy.sparse.csgraph import dijkstra

        h, w = self.shape
        idx, cells, graph = self.cell_graph()
        src = self.to_cell(np.asarray(source_xy, np.float64))
        if idx[src[0], src[1]] < 0:
            raise ValueError(f"dijkstra source {tuple(np.round(source_xy, 3))} is not on a navigable cell")
        d = dijkstra(graph, directed=False, indices=int(idx[src[0], src[1]]))
        out = np.full((h, w), UNREACHABLE, np.float64)
        out[cells[:, 0], cells[:, 1]] = d
        return out.astype(np.float32)
