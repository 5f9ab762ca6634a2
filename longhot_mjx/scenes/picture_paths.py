"""Paths to draw: an episode's reference waypoints and a shortest cell path between two points.

Host-only (NumPy / scikit-fmm / SciPy), for pictures (`longhot show`, the notebooks): none of it enters
sampling, validation or the metrics, which use exact distances (`scenes.geodesics`, `scenes.reference`).
"""

from __future__ import annotations

import math

import numpy as np

from longhot_mjx.errors import EpisodeError
from longhot_mjx.scenes.occupancy import OccupancyGrid
from longhot_mjx.scenes.records import Episode


def reference_waypoints(ep: Episode) -> np.ndarray:
    """float64 ``(K + 3, 2)``: start, container, the targets in G_ref order, goal."""
    return np.vstack([ep.start_position, ep.container, ep.targets[list(ep.reference_order)], ep.goal])


def geodesic_path(grid: OccupancyGrid, start_xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
    """A shortest path for pictures: float64 ``(M, 2)`` from `start_xy` to `goal_xy`.

    Steepest descent over the 8 neighbours on the goal's geodesic field (largest decrease per metre);
    should it stall, the shortest path of the 8-connected cell graph (scipy Dijkstra) is used instead.

    Raises:
      EpisodeError: if either end is off the navigable cells or they are not connected.
    """
    start_xy, goal_xy = np.asarray(start_xy, np.float64), np.asarray(goal_xy, np.float64)
    for name, p in (("start", start_xy), ("goal", goal_xy)):
        if not bool(grid.is_navigable(p)):
            raise EpisodeError(f"geodesic_path: {name} {tuple(np.round(p, 3))} is not navigable")
    field = grid.geodesic_field(goal_xy).astype(np.float64)
    src, dst = tuple(grid.to_cell(start_xy)), tuple(grid.to_cell(goal_xy))
    if not np.isfinite(field[src]):
        raise EpisodeError("geodesic_path: start and goal are not connected")
    h, w = field.shape
    steps = [(dy, dx) for dy in (-1, 0, 1) for dx in (-1, 0, 1) if dy or dx]
    cells = [src]
    cur = src
    while cur != dst:
        best, best_rate = None, 0.0
        for dy, dx in steps:
            n = (cur[0] + dy, cur[1] + dx)
            if 0 <= n[0] < h and 0 <= n[1] < w and np.isfinite(field[n]):
                rate = (field[cur] - field[n]) / math.hypot(dy, dx)
                if rate > best_rate:
                    best, best_rate = n, rate
        if best is None or len(cells) > h * w:
            cells = _graph_path(grid, src, dst)
            break
        cells.append(best)
        cur = best
    pts = grid.to_world(np.asarray(cells))
    return np.vstack([start_xy, pts[1:-1], goal_xy]) if len(pts) > 1 else np.vstack([start_xy, goal_xy])


def _graph_path(grid: OccupancyGrid, src: tuple[int, int], dst: tuple[int, int]) -> list[tuple[int, int]]:
    """Cells of a shortest 8-connected path (scipy Dijkstra with predecessors)."""
    from scipy.sparse.csgraph import dijkstra

    idx, cells, graph = grid.cell_graph()
    _, pred = dijkstra(graph, directed=False, indices=int(idx[dst]), return_predecessors=True)
    path, node = [], int(idx[src])
    while node >= 0:
        path.append(tuple(int(c) for c in cells[node]))
        node = int(pred[node])
    return path
