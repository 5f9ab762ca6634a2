"""A* on HTP's explored map: cell weights, paths to a point goal, straight-line clearance
(host-only, NumPy + pyastar2d; paper §3.1.4, docs/task.md §7).

Planning (`plan_path`) runs on a `mapping.MapWindow` (the crop of the explored map around the seen cells),
all positions in the odometry (map) frame:

* Costs (`cost_map`): pyastar2d's A* charges the weight of the cell a move enters, the same for straight
  and diagonal moves (8-connected by default), so a path costs the sum of the weights of the cells it
  enters. Traversable cells (known free and not inflated, see `mapping`) weigh 1, plus up to
  ``clearance_cost`` on cells closer than ``clearance_range`` to an inflated cell, falling linearly with
  the distance, which keeps paths off walls where there is room. Occupied and inflated cells are blocked.
  *Unknown cells are blocked by default*: HTP's controller reaches goals "from within the explored
  regions" (frontier points, graph nodes), and the agent sees where it goes since it walks where it looks;
  with ``unknown_cost`` set they are passable at that weight instead (optimistic planning).
* Start: the agent's cell, or the nearest passable cell when the agent stands in a blocked one (nearer to a
  wall than the inflated map allows, which the 0.1 m cells can make happen).
* Goal: its cell if it is reachable from the start; otherwise (blocked, unknown, on an object, outside the
  window) the nearest reachable cell by Euclidean distance, and the plan says it was *snapped*.
* Ties: straight and diagonal moves costing the same, many cell paths are equally cheap and pyastar2d
  returns an arbitrary, often zig-zagging one; a small ``straightness`` weight per metre off the straight
  start-goal segment makes it return the straightest.

`astar.PointNavController` follows these plans with discrete actions.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pyastar2d

from longhot_mjx.agents.htp.mapping import FREE, UNKNOWN, MapWindow, label_components


@dataclasses.dataclass(frozen=True)
class PlannerConfig:
    """How `plan_path` weighs cells (lengths in metres).

    Attributes:
      allow_diagonal: 8-connected moves (else 4-connected).
      unknown_cost: weight of an unknown cell, or None (default) for unknown cells blocked.
      clearance_cost: the most weight added to a cell next to an inflated cell.
      clearance_range: cells farther than this from every inflated cell get no added weight.
      max_snap: a goal farther than this from every reachable cell is unreachable (None: no limit).
      straightness: weight added per metre a cell lies off the straight segment from start to goal, to
        break pyastar2d's ties between equally cheap cell paths in favour of the straightest (a path
        then costs at most this much per cell and metre of deviation more than the cheapest).
    """

    allow_diagonal: bool = True
    unknown_cost: float | None = None
    clearance_cost: float = 2.0
    clearance_range: float = 0.4
    max_snap: float | None = None
    straightness: float = 0.01

    def __post_init__(self) -> None:
        if self.unknown_cost is not None and not self.unknown_cost >= 1:
            raise ValueError(f"unknown_cost must be >= 1 (or None), got {self.unknown_cost}")
        if self.clearance_cost < 0 or self.clearance_range < 0:
            raise ValueError("clearance_cost and clearance_range must be >= 0")
        if self.max_snap is not None and self.max_snap < 0:
            raise ValueError(f"max_snap must be >= 0 (or None), got {self.max_snap}")
        if self.straightness < 0:
            raise ValueError(f"straightness must be >= 0, got {self.straightness}")


@dataclasses.dataclass(frozen=True)
class Plan:
    """A planned path.

    Attributes:
      cells: int64 ``(P, 2)`` local ``(iy, ix)`` cells of `window`, start first, goal last (P >= 1).
      points: float64 ``(P, 2)`` map-frame centres of `cells`.
      goal_xy: float64 ``(2,)`` where the path leads: the goal itself, or the snapped cell's centre.
      snapped: the goal was not reachable and was moved to the nearest reachable cell.
      start_snapped: the agent's cell was blocked and the path starts at the nearest passable cell.
      cost: sum of the weights of the cells entered (pyastar2d's path cost).
      length: metres along the cell centres.
      window: the `MapWindow` it was planned on.
    """

    cells: np.ndarray
    points: np.ndarray
    goal_xy: np.ndarray
    snapped: bool
    start_snapped: bool
    cost: float
    length: float
    window: MapWindow


def _free_and_passable(window: MapWindow, config: PlannerConfig) -> tuple[np.ndarray, np.ndarray]:
    free = ~window.inflated & (window.state == FREE)
    if config.unknown_cost is None:
        return free, free
    return free, free | (~window.inflated & (window.state == UNKNOWN))


def passable_cells(window: MapWindow, config: PlannerConfig | None = None) -> np.ndarray:
    """bool ``(h, w)``: the cells `cost_map` leaves finite, without its clearance costs (cheaper)."""
    return _free_and_passable(window, config or PlannerConfig())[1]


def cost_map(window: MapWindow, config: PlannerConfig | None = None) -> np.ndarray:
    """float32 ``(h, w)`` cell weights (>= 1) for pyastar2d, ``inf`` where blocked (see module docstring)."""
    config = config or PlannerConfig()
    free, passable = _free_and_passable(window, config)
    weights = np.full(window.shape, np.inf, np.float32)
    weights[free] = 1.0
    if config.unknown_cost is not None:
        weights[passable & ~free] = config.unknown_cost
    if config.clearance_cost > 0 and config.clearance_range > 0 and window.inflated.any():
        dist = cv2.distanceTransform((~window.inflated).view(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)
        dist = dist * window.cell_size
        extra = config.clearance_cost * np.clip(1.0 - dist / config.clearance_range, 0.0, 1.0)
        weights[passable] += extra[passable].astype(np.float32)
    return weights


def astar(weights: np.ndarray, start: tuple[int, int], goal: tuple[int, int], allow_diagonal: bool = True):
    """pyastar2d's A*: int64 ``(P, 2)`` cells from `start` to `goal` (both ``(iy, ix)``), or None.

    Args:
      weights: float32 ``(h, w)`` >= 1, ``inf`` for blocked cells; entering a cell costs its weight.
    """
    weights = np.ascontiguousarray(weights, np.float32)
    for name, c in (("start", start), ("goal", goal)):
        if not (0 <= c[0] < weights.shape[0] and 0 <= c[1] < weights.shape[1]):
            raise ValueError(f"{name} cell {tuple(c)} lies outside the {weights.shape} grid")
        if not np.isfinite(weights[c[0], c[1]]):
            raise ValueError(f"{name} cell {tuple(c)} is blocked")
    path = pyastar2d.astar_path(
        weights, (int(start[0]), int(start[1])), (int(goal[0]), int(goal[1])), allow_diagonal
    )
    return None if path is None else np.asarray(path, np.int64).reshape(-1, 2)


def path_cost(weights: np.ndarray, cells: np.ndarray) -> float:
    """Sum of the weights of the cells a path enters (every cell but the first)."""
    cells = np.asarray(cells)
    return float(np.sum(weights[cells[1:, 0], cells[1:, 1]], dtype=np.float64))


def _nearest(cells: np.ndarray, window: MapWindow, xy: np.ndarray) -> tuple[np.ndarray, float]:
    d = np.hypot(*(window.to_world(cells) - xy).T)
    i = int(np.argmin(d))
    return cells[i], float(d[i])


def _segment_distance(window: MapWindow, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """float32 ``(h, w)`` metres from each cell centre to the segment between cells `a` and `b`."""
    h, w = window.shape
    ys = (np.arange(h, dtype=np.float64) - a[0])[:, None]
    xs = (np.arange(w, dtype=np.float64) - a[1])[None, :]
    dy, dx = float(b[0] - a[0]), float(b[1] - a[1])
    length2 = dy * dy + dx * dx
    t = np.clip((ys * dy + xs * dx) / length2, 0.0, 1.0) if length2 > 0 else np.zeros((h, w))
    return (np.hypot(ys - t * dy, xs - t * dx) * window.cell_size).astype(np.float32)


def plan_path(
    window: MapWindow,
    start_xy: np.ndarray,
    goal_xy: np.ndarray,
    config: PlannerConfig | None = None,
    weights: np.ndarray | None = None,
) -> Plan | None:
    """A* from map-frame `start_xy` to `goal_xy` (both ``(2,)``) on `window`; None if nothing is passable
    around the start or the goal is farther than ``max_snap`` from every reachable cell.

    `weights`: ``cost_map(window, config)`` if already computed (it is not checked)."""
    config = config or PlannerConfig()
    start_xy = np.asarray(start_xy, np.float64).reshape(2)
    goal_xy = np.asarray(goal_xy, np.float64).reshape(2)
    if not (np.isfinite(start_xy).all() and np.isfinite(goal_xy).all()):
        raise ValueError("start and goal must be finite")
    if weights is None:
        weights = cost_map(window, config)
    passable = np.isfinite(weights)
    if not passable.any():
        return None
    start = window.to_cell(start_xy)
    start_snapped = not (window.contains(start) and passable[start[0], start[1]])
    if start_snapped:
        start, _ = _nearest(np.argwhere(passable), window, start_xy)
    labels = label_components(passable, diagonal=config.allow_diagonal)
    goal = window.to_cell(goal_xy)
    snapped = not (window.contains(goal) and labels[goal[0], goal[1]] == labels[start[0], start[1]])
    end_xy = goal_xy
    if snapped:
        goal, dist = _nearest(np.argwhere(labels == labels[start[0], start[1]]), window, goal_xy)
        if config.max_snap is not None and dist > config.max_snap:
            return None
        end_xy = window.to_world(goal)
    search = weights
    if config.straightness > 0:
        search = weights + np.float32(config.straightness) * _segment_distance(window, start, goal)
    cells = astar(search, tuple(start), tuple(goal), config.allow_diagonal)
    if cells is None:  # cannot happen within one component; kept as a guard against a library change
        return None
    steps = np.abs(np.diff(cells, axis=0))
    return Plan(
        cells=cells,
        points=window.to_world(cells),
        goal_xy=np.asarray(end_xy, np.float64),
        snapped=bool(snapped),
        start_snapped=bool(start_snapped),
        cost=path_cost(weights, cells),
        length=float(np.hypot(steps[:, 0], steps[:, 1]).sum() * window.cell_size),
        window=window,
    )


def segment_clear(
    passable: np.ndarray, window: MapWindow, a_xy: np.ndarray, b_xy: np.ndarray, free_start: float = 0.0
) -> bool:
    """Whether the straight segment from `a_xy` to `b_xy` (map frame) crosses passable cells only.

    Samples every half cell. Blocked samples within `free_start` metres of `a_xy` are allowed when they
    come before every passable one (leaving a blocked cell the agent stands in).
    """
    a, b = np.asarray(a_xy, np.float64), np.asarray(b_xy, np.float64)
    length = float(np.hypot(*(b - a)))
    n = max(2, int(math.ceil(length / (window.cell_size / 2))) + 1)
    s = np.linspace(0.0, 1.0, n)
    pts = a + s[:, None] * (b - a)
    cells = window.to_cell(pts)
    inside = window.contains(cells)
    ok = np.zeros(n, bool)
    ok[inside] = passable[cells[inside, 0], cells[inside, 1]]
    if ok.all():
        return True
    first = int(np.argmax(ok)) if ok.any() else n
    lead_ok = s[first - 1] * length <= free_start if first > 0 else True
    return bool(ok[first:].all() and first < n and lead_ok)


__all__ = [
    "Plan",
    "PlannerConfig",
    "astar",
    "cost_map",
    "passable_cells",
    "path_cost",
    "plan_path",
    "segment_clear",
]
