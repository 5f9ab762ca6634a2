"""HTP's frontiers and the pieces of weighted frontier exploration (host-only, NumPy; paper §3.2.2).

Frontiers (`detect_frontiers`, after Yamauchi's frontier exploration) are found on a `mapping.MapWindow`,
positions in the odometry (map) frame:

* a *frontier cell* is a FREE cell with an UNKNOWN 4-neighbour; frontier cells form frontiers as
  8-connected clusters, and clusters shorter than ``min_size`` metres (fewer than
  ``ceil(min_size / cell_size)`` cells) are dropped, as are clusters with no traversable cell (with
  ``require_traversable``): those run along a wall, free cells that the wall's face only clips, next to
  the unknown space behind the wall, which no view can reveal (a gap in a wall wide enough to show a
  traversable cell is wide enough to pass);
* a frontier's *representative point* is a reachable cell: the frontier's own reachable cell nearest its
  centroid, or when none of its cells is reachable (frontier cells often lie in the inflated band along
  a wall) the reachable cell nearest its central cell, if within ``max_snap``; otherwise the frontier is
  unreachable (its point is then its central cell). Reachable: traversable (known free, not inflated) and,
  given the agent's position, 4-connected to the agent's cell (or the nearest traversable cell to it):
  4-connected, as the fast marching of `geodesic_distances` spreads, so that every reachable frontier has
  a finite distance (and A*, 8-connected, reaches it too).

Parent node-directions (`FrontierTracker`): a frontier none of whose cells was a frontier cell at the
previous update is *new* and gets the agent's current node ``i`` and the direction bin of the bearing
from the agent to its centroid, clamped to ``theta - 1 .. theta + 1`` around the agent's heading bin
``theta`` (the paper's rule for a 90-degree view: new frontiers appear in view). A frontier that shares
cells with frontiers of the previous update keeps their parent (the most common one among the shared
cells). Parents are flat node-direction indices ``i * D + k`` (`graph.TopologicalGraph.node_direction`).

Representative frontier of a node-direction (`node_direction_representatives`): among the reachable
frontiers with that parent, the one whose point is nearest the mean of their points (the paper's
``S^(i, theta) = argmin_k ||s_k - X_c||``).

Scores: a `FrontierScorer` maps a `FrontierSet` and the agent's position to one score per frontier
(higher is better, ``-inf`` never chosen); `select_frontier` takes the best. `NearestFrontier` scores by
minus the geodesic distance from the agent over traversable cells (fast marching, as the scene's geodesic
fields), i.e. the classic nearest frontier by path length on the explored map (a growing search radius
keeps it to a few milliseconds on large maps). Score-weighted exploration (the node-direction scores of
HTP-CNN and HTP-GCN) is `weighting`'s.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Protocol

import numpy as np
import scipy.ndimage as ndi

from longhot_mjx.agents.htp.graph import heading_to_direction
from longhot_mjx.agents.htp.mapping import FREE, UNKNOWN, MapWindow, label_components
from longhot_mjx.scenes.occupancy import UNREACHABLE, OccupancyGrid

_EIGHT = np.ones((3, 3), bool)
#: Global cells (iy, ix) are keyed as iy * _KEY + ix.
_KEY = 1 << 32


@dataclasses.dataclass(frozen=True)
class FrontierConfig:
    """Attributes: min_size (m of frontier), max_snap (m), require_traversable (see module docstring)."""

    min_size: float = 0.5
    max_snap: float = 1.0
    require_traversable: bool = True

    def __post_init__(self) -> None:
        if self.min_size < 0 or self.max_snap < 0:
            raise ValueError("min_size and max_snap must be >= 0")


@dataclasses.dataclass(frozen=True)
class FrontierSet:
    """The frontiers of one window (F of them, M frontier cells in all).

    Attributes:
      cells: int64 ``(M, 2)`` local ``(iy, ix)`` of every kept frontier cell.
      owner: int64 ``(M,)`` the frontier each cell belongs to.
      sizes: int64 ``(F,)`` cells per frontier.
      centroids: float64 ``(F, 2)`` map-frame mean of each frontier's cell centres.
      points: float64 ``(F, 2)`` map-frame representative points (reachable cell centres).
      point_cells: int64 ``(F, 2)`` local cells of `points`.
      reachable: bool ``(F,)`` the point is a reachable cell.
      parents: int64 ``(F,)`` flat parent node-directions, -1 until a `FrontierTracker` assigns them.
      window: the `MapWindow` they were found on.
      reach: bool ``(h, w)`` the window's cells reachable from the agent (`reachable_mask`), or None.
    """

    cells: np.ndarray
    owner: np.ndarray
    sizes: np.ndarray
    centroids: np.ndarray
    points: np.ndarray
    point_cells: np.ndarray
    reachable: np.ndarray
    parents: np.ndarray
    window: MapWindow
    reach: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.sizes)

    def members(self, k: int) -> np.ndarray:
        """int64 ``(sizes[k], 2)`` local cells of frontier `k`."""
        return self.cells[self.owner == k]


def frontier_cells(state: np.ndarray) -> np.ndarray:
    """bool ``(h, w)``: FREE cells with an UNKNOWN 4-neighbour (cells beyond the array are not unknown)."""
    unknown = np.pad(np.asarray(state) == UNKNOWN, 1, constant_values=False)
    near = unknown[:-2, 1:-1] | unknown[2:, 1:-1] | unknown[1:-1, :-2] | unknown[1:-1, 2:]
    return (np.asarray(state) == FREE) & near


def reachable_mask(window: MapWindow, agent_xy: np.ndarray | None = None) -> np.ndarray:
    """bool ``(h, w)``: traversable cells, 4-connected to the agent's cell if `agent_xy` is given.

    The agent's cell is replaced by the nearest traversable cell when it is not traversable itself.
    """
    trav = window.traversable
    if agent_xy is None or not trav.any():
        return trav
    start = _start_cell(window, trav, np.asarray(agent_xy, np.float64))
    labels = label_components(trav)
    return labels == labels[start[0], start[1]]


def _start_cell(window: MapWindow, trav: np.ndarray, xy: np.ndarray) -> np.ndarray:
    cell = window.to_cell(xy)
    if window.contains(cell) and trav[cell[0], cell[1]]:
        return cell
    cand = np.argwhere(trav)
    return cand[int(np.argmin(np.hypot(*(window.to_world(cand) - xy).T)))]


def detect_frontiers(
    window: MapWindow, agent_xy: np.ndarray | None = None, config: FrontierConfig | None = None
) -> FrontierSet:
    """The frontiers of `window` (see the module docstring); reachability from `agent_xy` if given."""
    config = config or FrontierConfig()
    cs = window.cell_size
    labels, n = ndi.label(frontier_cells(window.state), structure=_EIGHT)
    cells = np.argwhere(labels > 0)
    owner = labels[cells[:, 0], cells[:, 1]] - 1
    sizes = np.bincount(owner, minlength=n)
    keep = sizes >= max(1, math.ceil(config.min_size / cs - 1e-9))
    if config.require_traversable:
        keep &= np.bincount(owner, window.traversable[cells[:, 0], cells[:, 1]], minlength=n) > 0
    remap = np.cumsum(keep) - 1
    sel = keep[owner]
    cells, owner, sizes = cells[sel], remap[owner[sel]], sizes[keep]
    f = len(sizes)
    order = np.argsort(owner, kind="stable")
    cells, owner = cells[order], owner[order]

    centres = window.to_world(cells)
    centroids = np.zeros((f, 2))
    if f:
        centroids = (
            np.stack([np.bincount(owner, centres[:, j], minlength=f) for j in (0, 1)], -1) / sizes[:, None]
        )
    reach = reachable_mask(window, agent_xy)
    points, point_cells, reachable = _representative_points(
        window, cells, centres, centroids, sizes, reach, config
    )
    return FrontierSet(
        cells=cells.astype(np.int64),
        owner=owner.astype(np.int64),
        sizes=sizes.astype(np.int64),
        centroids=centroids,
        points=points,
        point_cells=point_cells,
        reachable=reachable,
        parents=np.full(f, -1, np.int64),
        window=window,
        reach=reach,
    )


def _representative_points(
    window: MapWindow,
    cells: np.ndarray,
    centres: np.ndarray,
    centroids: np.ndarray,
    sizes: np.ndarray,
    reach: np.ndarray,
    config: FrontierConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points (F, 2), point_cells (F, 2), reachable (F,)) of frontiers whose cells (sorted by frontier,
    `sizes` each) have map-frame `centres` (see the module docstring)."""
    f = len(sizes)
    cs = window.cell_size
    points = np.zeros((f, 2))
    point_cells = np.zeros((f, 2), np.int64)
    reachable = np.zeros(f, bool)
    starts = np.concatenate([[0], np.cumsum(sizes)])
    r = int(math.floor(config.max_snap / cs + 1e-9))
    for k in range(f):
        mem, pos = cells[starts[k] : starts[k + 1]], centres[starts[k] : starts[k + 1]]
        d = np.hypot(*(pos - centroids[k]).T)
        ok = reach[mem[:, 0], mem[:, 1]]
        if ok.any():
            i = int(np.argmin(np.where(ok, d, np.inf)))
            point_cells[k], reachable[k] = mem[i], True
            continue
        central = mem[int(np.argmin(d))]
        point_cells[k] = central
        y0, x0 = max(0, central[0] - r), max(0, central[1] - r)
        near = np.argwhere(reach[y0 : central[0] + r + 1, x0 : central[1] + r + 1]) + [y0, x0]
        if len(near):
            dn = np.hypot(*(near - central).T) * cs
            i = int(np.argmin(dn))
            if dn[i] <= config.max_snap + 1e-9:
                point_cells[k], reachable[k] = near[i], True
    if f:
        points = window.to_world(point_cells)
    return points, point_cells, reachable


class FrontierTracker:
    """Gives frontiers their parent node-directions and keeps them across updates (see module docstring).

    Args:
      num_directions: D, as the graph's.
      clamp_to_view: clamp a new frontier's direction to within one bin of the agent's heading bin.
      segments: parents per frontier *cell* instead of per frontier: a cell that was a frontier cell at
        the previous update keeps its parent, a new one gets the current node and the direction bin of
        its own bearing (clamped as above), and each frontier is split into *segments*, one per parent
        among its cells, which `update` returns as the frontiers (each with its own centroid and
        representative point). The boundary of the explored area is mostly one growing curve, so with
        per-frontier parents nearly every frontier soon has the parent of the first update; segments
        keep the node-direction from which each part of the boundary was first seen (what
        score-weighted exploration reads).
      config: the `FrontierConfig` of the representative points of segments (its ``max_snap``).
    """

    def __init__(
        self,
        num_directions: int = 12,
        clamp_to_view: bool = True,
        segments: bool = False,
        config: FrontierConfig | None = None,
    ):
        self.num_directions = int(num_directions)
        self.clamp_to_view = bool(clamp_to_view)
        self.segments = bool(segments)
        self.config = config or FrontierConfig()
        self.reset()

    def reset(self) -> None:
        """Forget every frontier (a new episode)."""
        self._keys = np.zeros(0, np.int64)
        self._parents = np.zeros(0, np.int64)

    def _clamp(self, direction: np.ndarray, theta: int) -> np.ndarray:
        d = self.num_directions
        if not self.clamp_to_view:
            return direction
        offset = (direction - theta + d // 2) % d - d // 2
        return (theta + np.clip(offset, -1, 1)) % d

    def update(
        self, frontiers: FrontierSet, node: int, agent_xy: np.ndarray, agent_yaw: float
    ) -> FrontierSet:
        """`frontiers` with ``parents`` filled (split into segments with ``segments``).

        Args:
          frontiers: this step's `detect_frontiers` result.
          node: the agent's current graph node; agent_xy: its map-frame ``(2,)`` position;
          agent_yaw: its heading (rad).
        """
        d = self.num_directions
        keys = _keys(frontiers.window.to_global(frontiers.cells))
        theta = heading_to_direction(float(agent_yaw), d)
        xy = np.asarray(agent_xy, np.float64)
        pos = np.searchsorted(self._keys, keys)
        pos = np.minimum(pos, max(len(self._keys) - 1, 0))
        matched = (self._keys[pos] == keys) if len(self._keys) else np.zeros(len(keys), bool)
        if self.segments:
            return self._update_cells(frontiers, keys, pos, matched, int(node), xy, theta)
        parents = np.full(len(frontiers), -1, np.int64)
        for k in range(len(frontiers)):
            mine = frontiers.owner == k
            old = self._parents[pos[mine & matched]] if len(self._keys) else np.zeros(0, np.int64)
            if len(old):
                values, counts = np.unique(old, return_counts=True)
                parents[k] = values[int(np.argmax(counts))]
                continue
            bearing = math.atan2(frontiers.centroids[k, 1] - xy[1], frontiers.centroids[k, 0] - xy[0])
            direction = heading_to_direction(bearing, d)
            if self.clamp_to_view:
                offset = (direction - theta + d // 2) % d - d // 2
                direction = (theta + int(np.clip(offset, -1, 1))) % d
            parents[k] = int(node) * d + direction
        order = np.argsort(keys)
        self._keys = keys[order]
        self._parents = parents[frontiers.owner][order]
        return dataclasses.replace(frontiers, parents=parents)

    def _update_cells(
        self,
        fs: FrontierSet,
        keys: np.ndarray,
        pos: np.ndarray,
        matched: np.ndarray,
        node: int,
        xy: np.ndarray,
        theta: int,
    ) -> FrontierSet:
        """The segments of `fs` (``segments`` mode): per-cell parents, one frontier per (frontier, parent)."""
        d = self.num_directions
        cell_parent = np.full(len(keys), -1, np.int64)
        cell_parent[matched] = self._parents[pos[matched]]
        new = ~matched
        if new.any():
            centres = fs.window.to_world(fs.cells[new])
            bearing = np.arctan2(centres[:, 1] - xy[1], centres[:, 0] - xy[0])
            cell_parent[new] = node * d + self._clamp(heading_to_direction(bearing, d), theta)
        order = np.argsort(keys)
        self._keys = keys[order]
        self._parents = cell_parent[order]
        if len(keys) == 0:
            return fs
        # Segments in the order (frontier, parent); cells sorted by segment.
        stride = int(cell_parent.max()) + 1
        seg_of, owner = np.unique(fs.owner * stride + cell_parent, return_inverse=True)
        owner = owner.reshape(-1)
        order = np.argsort(owner, kind="stable")
        cells, owner = fs.cells[order], owner[order]
        f = len(seg_of)
        sizes = np.bincount(owner, minlength=f)
        centres = fs.window.to_world(cells)
        centroids = np.stack([np.bincount(owner, centres[:, j], minlength=f) for j in (0, 1)], -1)
        centroids = centroids / sizes[:, None]
        reach = fs.reach if fs.reach is not None else reachable_mask(fs.window, xy)
        points, point_cells, reachable = _representative_points(
            fs.window, cells, centres, centroids, sizes, reach, self.config
        )
        return FrontierSet(
            cells=cells.astype(np.int64),
            owner=owner.astype(np.int64),
            sizes=sizes.astype(np.int64),
            centroids=centroids,
            points=points,
            point_cells=point_cells,
            reachable=reachable,
            parents=(seg_of % stride).astype(np.int64),
            window=fs.window,
            reach=reach,
        )


def _keys(global_cells: np.ndarray) -> np.ndarray:
    return global_cells[:, 0].astype(np.int64) * _KEY + global_cells[:, 1].astype(np.int64)


def node_direction_representatives(frontiers: FrontierSet) -> dict[int, int]:
    """Flat node-direction -> index of its representative frontier, over reachable frontiers with a parent."""
    out: dict[int, int] = {}
    ok = frontiers.reachable & (frontiers.parents >= 0)
    for parent in np.unique(frontiers.parents[ok]):
        idx = np.nonzero(ok & (frontiers.parents == parent))[0]
        centre = frontiers.points[idx].mean(axis=0)
        out[int(parent)] = int(idx[int(np.argmin(np.hypot(*(frontiers.points[idx] - centre).T)))])
    return out


def geodesic_distances(
    window: MapWindow, source_xy: np.ndarray, max_distance: float | None = None
) -> np.ndarray:
    """float32 ``(h, w)`` metres from map-frame `source_xy` over traversable cells (inf: unreachable).

    Fast marching on the traversable cells (`scenes.occupancy.OccupancyGrid.geodesic_field`) from the
    source's cell, or from the nearest traversable cell when the source's is not traversable (the
    distance then starts there). With `max_distance`, only a square of that half-size around the source
    is marched, and only out to that distance: distances up to `max_distance` are the same (a path that
    short never leaves the square), larger ones read inf.
    """
    trav = window.traversable
    out = np.full(window.shape, np.inf, np.float32)
    if not trav.any():
        return out
    xy = np.asarray(source_xy, np.float64)
    start = _start_cell(window, trav, xy)
    if not (window.contains(window.to_cell(xy)) and trav[tuple(window.to_cell(xy))]):
        xy = window.to_world(start)
    y0, y1, x0, x1 = 0, trav.shape[0], 0, trav.shape[1]
    if max_distance is not None:
        r = int(math.ceil(max_distance / window.cell_size)) + 2
        y0, y1 = max(0, start[0] - r), min(y1, start[0] + r + 1)
        x0, x1 = max(0, start[1] - r), min(x1, start[1] + r + 1)
    sub = trav[y0:y1, x0:x1]
    corner = np.asarray(window.corner, np.float64) + np.array([x0, y0]) * window.cell_size
    labels = label_components(sub)
    comp = labels == labels[start[0] - y0, start[1] - x0]
    if comp.sum() < 2:
        field = np.full(sub.shape, np.inf, np.float32)
        field[start[0] - y0, start[1] - x0] = 0.0
    else:
        grid = OccupancyGrid(
            navigable=sub,
            origin=corner,
            cell_size=window.cell_size,
            clearance=np.zeros(sub.shape, np.float32),
            labels=labels,
        )
        try:
            # Marched only out to max_distance (a narrow band): the values within it are the same.
            field = grid.geodesic_field(xy, max_distance)
            field[field == UNREACHABLE] = np.inf
        except ValueError:  # a component too small for the marching front: straight lines are exact there
            cells = np.argwhere(comp)
            field = np.full(sub.shape, np.inf, np.float32)
            field[cells[:, 0], cells[:, 1]] = np.hypot(*(grid.to_world(cells) - xy).T)
    if max_distance is not None:
        field[field > max_distance] = np.inf
    out[y0:y1, x0:x1] = field
    return out


class FrontierScorer(Protocol):
    """Scores frontiers: float64 ``(F,)`` per frontier, higher is better, ``-inf`` never chosen."""

    def __call__(self, frontiers: FrontierSet, agent_xy: np.ndarray) -> np.ndarray: ...


class NearestFrontier:
    """HTP-NearestFrontier: minus the geodesic distance (m) from the agent to each frontier's point.

    Args:
      search_radius: distances are marched out to this many metres, doubled until a reachable frontier
        is within reach (or the whole window is covered); frontiers beyond the final radius score
        ``-inf`` for this step, since a nearer one exists. None marches the whole window every time
        (every score exact; slower on large maps).
    """

    def __init__(self, search_radius: float | None = 4.0):
        if search_radius is not None and not search_radius > 0:
            raise ValueError(f"search_radius must be positive or None, got {search_radius}")
        self.search_radius = search_radius

    def __call__(self, frontiers: FrontierSet, agent_xy: np.ndarray) -> np.ndarray:
        out = np.full(len(frontiers), -np.inf)
        if len(frontiers) == 0 or not frontiers.reachable.any():
            return out
        win = frontiers.window
        whole = float(np.hypot(*win.shape)) * win.cell_size
        radius = self.search_radius
        while True:
            full = radius is None or radius >= whole
            dist = geodesic_distances(win, agent_xy, None if full else radius)
            d = dist[frontiers.point_cells[:, 0], frontiers.point_cells[:, 1]].astype(np.float64)
            d = np.where(frontiers.reachable, d, np.inf)
            if full or np.isfinite(d).any():
                return np.where(np.isfinite(d), -d, -np.inf)
            radius *= 2


def select_frontier(scores: np.ndarray) -> int | None:
    """Index of the best score (the lowest index on a tie), or None when every score is ``-inf``."""
    scores = np.asarray(scores, np.float64)
    if scores.size == 0 or not np.isfinite(scores).any():
        return None
    return int(np.argmax(np.where(np.isfinite(scores), scores, -np.inf)))


__all__ = [
    "FrontierConfig",
    "FrontierScorer",
    "FrontierSet",
    "FrontierTracker",
    "NearestFrontier",
    "detect_frontiers",
    "frontier_cells",
    "geodesic_distances",
    "node_direction_representatives",
    "reachable_mask",
    "select_frontier",
]
