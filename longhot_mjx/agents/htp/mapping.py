"""HTP's explored occupancy map, built from depth and odometry
(host-only, NumPy; paper §3.1.4, docs/task.md §7).

Frame: the map lives in the episode's *odometry frame*, the frame of the env's ``odometry`` observation
(`env.observations.odometry`): the start pose is the origin, x points along the start heading, y to the
start's left, yaw is counter-clockwise from x in radians (a TURN_LEFT adds 30 degrees). `world_to_map`
and `map_to_world` convert ground-truth world coordinates for tests and pictures; the agent needs neither.

Grid: ``state[iy, ix]``, row ``iy`` along y and column ``ix`` along x (as `scenes.occupancy.OccupancyGrid`),
holds `UNKNOWN`, `FREE` or `OCCUPIED` (int8). Cell ``(iy, ix)`` covers ``origin + [ix, ix + 1) * cell_size``
in x and likewise in y. A side has an odd number of cells, so the start is the centre of the middle cell,
and the grid covers at least ``[-half_extent, half_extent]`` in both axes (default 64 m: a start anywhere in
a scene with sides up to 64 m stays on the map).

Update from one frame (`ExploredMap.update`): `agents.htp.projection.FrameProjector` projects the depth
image onto the floor plane, giving obstacle *hits* and points *seen free* in the odometry frame (its
docstring says how); the cells lying wholly inside the agent's own disc (``agent_radius``) are seen free
too. Then:

* per cell an integer evidence is kept: a frame that hits the cell adds ``hit_evidence``, a frame that
  sees it free without hitting it subtracts ``miss_evidence``, clipped to ``evidence_range``. A cell is
  OCCUPIED while its evidence is positive, FREE once seen with evidence <= 0, UNKNOWN until first seen.
  With the defaults (+3, -1, [-2, 9]) one hit makes a cell occupied even after long free views, while a
  cell hit often needs up to nine frames of free views to clear (a wall is not eroded by rays grazing it,
  a picked object's cells clear once seen empty).

Collisions (`ExploredMap.mark_obstacle`): a FORWARD that was blocked proves a wall or furniture box there
(objects do not block motion), whatever the depth showed, so cells marked this way stay OCCUPIED for the
rest of the episode.

Objects: the task's cylinders (radius 0.2 m, height 0.8 m) reach into the obstacle band, so the map marks
them occupied like furniture, although they do not block motion (depth alone cannot tell them apart). A
planner therefore goes around them, and a goal on an object is snapped to the nearest reachable free cell
(`planning.plan_path`); once an object is picked up its cells clear as above.

Navigability (`inflate`, `MapWindow.traversable`): a cell is traversable when it is FREE and its centre is
farther than ``agent_radius + cell_size / 2`` from every occupied cell centre (an occupied cell only says
that an obstacle lies somewhere in it). For a wall face on a cell edge this blocks exactly the cells that
the ground-truth grid of `OccupancyGrid` blocks. Planning works on a `MapWindow`, the crop of the map
around the observed cells, cached per map version.

Speed (this project's shared 2-core CPU; medians over rendered frames of the tiny flat, printed by
tests/test_htp_map.py): an update costs 0.5-0.6 ms at 64x64 and 0.6-1.0 ms at 128x128 with 0.1 m cells,
0.5-0.8 ms and 0.9-1.4 ms with 0.05 m cells. A window (crop + inflation) of a 35 m x 35 m explored
area takes about 0.15 ms.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np

from longhot_mjx.agents.htp.projection import FrameProjector
from longhot_mjx.scenes.camera import CAMERA_HEIGHT, CEILING_HEIGHT, HFOV_DEG, MAX_DEPTH
from longhot_mjx.scenes.floorplan import AGENT_RADIUS

#: Cell states.
UNKNOWN, FREE, OCCUPIED = 0, 1, 2


@dataclasses.dataclass(frozen=True)
class MapConfig:
    """Geometry of the explored map and of the camera it reads (lengths in metres).

    Attributes:
      cell_size: edge of a square cell, 0.05 to 0.1 m.
      half_extent: the grid covers at least ``[-half_extent, half_extent]`` around the start in x and y.
      agent_radius: radius of the agent disc (footprint seen free; inflation of obstacles).
      camera_height, hfov_deg, max_depth: the camera (docs/task.md §3 defaults, `scenes.camera`).
      obstacle_heights: (low, high) heights of points that are obstacle hits; high stays below the
        ceiling (`scenes.camera.CEILING_HEIGHT`).
      max_gap: blocking points of neighbouring columns closer than this are joined by hits.
      hit_evidence, miss_evidence, evidence_range: the per-cell evidence (see the module docstring).
    """

    cell_size: float = 0.1
    half_extent: float = 64.0
    agent_radius: float = AGENT_RADIUS
    camera_height: float = CAMERA_HEIGHT
    hfov_deg: float = HFOV_DEG
    max_depth: float = MAX_DEPTH
    obstacle_heights: tuple[float, float] = (0.1, 2.2)
    max_gap: float = 2 * AGENT_RADIUS
    hit_evidence: int = 3
    miss_evidence: int = 1
    evidence_range: tuple[int, int] = (-2, 9)

    def __post_init__(self) -> None:
        if not 0.05 - 1e-9 <= self.cell_size <= 0.1 + 1e-9:
            raise ValueError(f"cell_size must be in [0.05, 0.1] m, got {self.cell_size}")
        if self.half_extent <= self.max_depth:
            raise ValueError(f"half_extent ({self.half_extent} m) must exceed max_depth ({self.max_depth} m)")
        if self.agent_radius <= 0 or self.max_depth <= 0 or self.camera_height <= 0:
            raise ValueError("agent_radius, max_depth and camera_height must be positive")
        if not 0 < self.hfov_deg < 180:
            raise ValueError(f"hfov_deg must be in (0, 180), got {self.hfov_deg}")
        lo, hi = self.obstacle_heights
        if not 0 < lo < hi < CEILING_HEIGHT:
            raise ValueError(
                f"need 0 < obstacle_heights[0] < obstacle_heights[1] < ceiling ({CEILING_HEIGHT} m), "
                f"got {self.obstacle_heights}"
            )
        emin, emax = self.evidence_range
        if not (emin <= 0 < emax <= 127 and emin >= -128):
            raise ValueError(
                f"evidence_range must satisfy -128 <= low <= 0 < high <= 127, got {(emin, emax)}"
            )
        if self.hit_evidence <= 0 or self.miss_evidence <= 0:
            raise ValueError("hit_evidence and miss_evidence must be positive")
        if emin + self.hit_evidence <= 0:
            raise ValueError("one hit must make any cell occupied: need evidence_range[0] + hit_evidence > 0")

    @property
    def cells_per_side(self) -> int:
        """Cells along each side of the grid (odd)."""
        return 2 * math.ceil(self.half_extent / self.cell_size - 1e-9) + 1


def world_to_map(xy: np.ndarray, start_pose: np.ndarray) -> np.ndarray:
    """float64 ``(..., 2)``: world points ``(..., 2)`` in the odometry frame of `start_pose` (x, y, yaw)."""
    xy = np.asarray(xy, np.float64)
    sx, sy, syaw = (float(a) for a in np.asarray(start_pose, np.float64)[:3])
    c, s = math.cos(syaw), math.sin(syaw)
    dx, dy = xy[..., 0] - sx, xy[..., 1] - sy
    return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=-1)


def map_to_world(xy: np.ndarray, start_pose: np.ndarray) -> np.ndarray:
    """float64 ``(..., 2)``: odometry-frame points ``(..., 2)`` in the world frame (undoes `world_to_map`)."""
    xy = np.asarray(xy, np.float64)
    sx, sy, syaw = (float(a) for a in np.asarray(start_pose, np.float64)[:3])
    c, s = math.cos(syaw), math.sin(syaw)
    return np.stack([sx + c * xy[..., 0] - s * xy[..., 1], sy + s * xy[..., 0] + c * xy[..., 1]], axis=-1)


def inflate(occupied: np.ndarray, cell_size: float, radius: float) -> np.ndarray:
    """bool ``(h, w)``: cells with a centre within ``radius + cell_size / 2`` of an occupied cell's centre."""
    occupied = np.asarray(occupied, bool)
    k = int(math.floor(radius / cell_size + 0.5 + 1e-9))
    offs = np.arange(-k, k + 1)
    reach = np.hypot(offs[:, None], offs[None, :]) * cell_size
    kernel = (reach <= radius + cell_size / 2 + 1e-9).astype(np.uint8)
    out = cv2.dilate(occupied.view(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
    return out.astype(bool)


def label_components(mask: np.ndarray, diagonal: bool = False) -> np.ndarray:
    """int32 ``(h, w)``: a label per connected component of True cells (1, 2, ...; 0 on False cells), as
    `scipy.ndimage.label` with the cross (or, with `diagonal`, the full 3 x 3) structure gives the same
    components, numbered perhaps in another order: for tests of which cells share a component."""
    _, labels = cv2.connectedComponents(np.asarray(mask, np.uint8), connectivity=8 if diagonal else 4)
    return labels.astype(np.int32, copy=False)


@dataclasses.dataclass(frozen=True)
class MapWindow:
    """A rectangular crop of an explored map, with its navigability (what planners and frontiers read).

    Attributes:
      state: int8 ``(h, w)`` `UNKNOWN` / `FREE` / `OCCUPIED`.
      inflated: bool ``(h, w)`` within the agent's reach of an occupied cell (see `inflate`).
      offset: ``(iy0, ix0)``, where local cell ``(0, 0)`` sits in the full map (``(0, 0)`` if stand-alone).
      corner: float64 ``(2,)`` map-frame ``(x, y)`` of the lower-left corner of local cell ``(0, 0)``.
      cell_size: metres.

    Local cells are int ``(iy, ix)`` pairs into these arrays; `to_global` adds `offset`.
    """

    state: np.ndarray
    inflated: np.ndarray
    offset: tuple[int, int]
    corner: np.ndarray
    cell_size: float

    @classmethod
    def from_state(
        cls,
        state: np.ndarray,
        cell_size: float = 0.1,
        agent_radius: float = AGENT_RADIUS,
        corner: tuple[float, float] | np.ndarray = (0.0, 0.0),
        offset: tuple[int, int] = (0, 0),
    ) -> MapWindow:
        """A stand-alone window over a hand-made int ``(h, w)`` state array (inflation computed here)."""
        state = np.asarray(state)
        if state.ndim != 2:
            raise ValueError(f"state must be 2-D (h, w), got shape {state.shape}")
        if not np.isin(state, (UNKNOWN, FREE, OCCUPIED)).all():
            raise ValueError("state values must be UNKNOWN (0), FREE (1) or OCCUPIED (2)")
        state = state.astype(np.int8)
        return cls(
            state=state,
            inflated=inflate(state == OCCUPIED, cell_size, agent_radius),
            offset=(int(offset[0]), int(offset[1])),
            corner=np.asarray(corner, np.float64).reshape(2),
            cell_size=float(cell_size),
        )

    @property
    def shape(self) -> tuple[int, int]:
        return self.state.shape  # type: ignore[return-value]

    @property
    def traversable(self) -> np.ndarray:
        """bool ``(h, w)``: FREE and not inflated (where the agent centre may go on known ground)."""
        return (self.state == FREE) & ~self.inflated

    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        """int64 ``(..., 2)`` local ``(iy, ix)`` of map-frame points ``(..., 2)`` (see `contains`)."""
        ij = np.floor((np.asarray(xy, np.float64) - self.corner) / self.cell_size).astype(np.int64)
        return ij[..., ::-1]

    def to_world(self, cells: np.ndarray) -> np.ndarray:
        """float64 ``(..., 2)`` map-frame centres of local cells ``(..., 2)`` given as ``(iy, ix)``."""
        cells = np.asarray(cells)
        return self.corner + (cells[..., ::-1].astype(np.float64) + 0.5) * self.cell_size

    def contains(self, cells: np.ndarray) -> np.ndarray:
        """bool ``(...)``: local cells ``(..., 2)`` inside the window."""
        cells = np.asarray(cells)
        h, w = self.shape
        return (cells[..., 0] >= 0) & (cells[..., 0] < h) & (cells[..., 1] >= 0) & (cells[..., 1] < w)

    def to_global(self, cells: np.ndarray) -> np.ndarray:
        """int64 ``(..., 2)``: local cells as cells of the full map."""
        return np.asarray(cells, np.int64) + np.asarray(self.offset, np.int64)

    def to_local(self, cells: np.ndarray) -> np.ndarray:
        """int64 ``(..., 2)``: full-map cells as local cells."""
        return np.asarray(cells, np.int64) - np.asarray(self.offset, np.int64)


class ExploredMap:
    """The occupancy map of one episode, in the odometry frame (host-only, NumPy).

    Args:
      config: grid and camera geometry (`MapConfig`).

    Attributes:
      config: the `MapConfig`.
      shape: ``(n, n)`` cells.
      origin: float64 ``(2,)`` map-frame ``(x, y)`` of the lower-left corner of cell ``(0, 0)``.
      version: incremented by every change (keys the `window` cache).
    """

    def __init__(self, config: MapConfig | None = None):
        self.config = config or MapConfig()
        n = self.config.cells_per_side
        self.shape = (n, n)
        self.cell_size = float(self.config.cell_size)
        self.origin = np.full(2, -n * self.cell_size / 2)
        self._state = np.zeros(self.shape, np.int8)
        self._evidence = np.zeros(self.shape, np.int8)
        self._felt = np.zeros(self.shape, bool)
        self._bounds: list[int] | None = None
        self._projector = FrameProjector(
            camera_height=self.config.camera_height,
            hfov_deg=self.config.hfov_deg,
            max_depth=self.config.max_depth,
            obstacle_heights=self.config.obstacle_heights,
            max_gap=self.config.max_gap,
            cell_size=self.cell_size,
        )
        self._window_cache: tuple[tuple[int, int], MapWindow] | None = None
        self.version = 0
        r = self.config.agent_radius
        k = int(math.ceil(r / self.cell_size)) + 1
        offs = np.arange(-k, k + 1, dtype=np.float64) * self.cell_size
        self._disc = np.stack(np.meshgrid(offs, offs, indexing="xy"), axis=-1).reshape(-1, 2)

    # ----------------------------------------------------------------------------------------- queries
    @property
    def state(self) -> np.ndarray:
        """int8 ``(n, n)`` read-only view of the cell states."""
        view = self._state.view()
        view.flags.writeable = False
        return view

    @property
    def observed_bounds(self) -> tuple[int, int, int, int] | None:
        """``(iy0, iy1, ix0, ix1)`` half-open bounds of every cell seen so far, or None before the first."""
        return None if self._bounds is None else tuple(self._bounds)  # type: ignore[return-value]

    def to_cell(self, xy: np.ndarray) -> np.ndarray:
        """int64 ``(..., 2)`` cells ``(iy, ix)`` of map-frame points ``(..., 2)`` (unclipped: `in_bounds`)."""
        ij = np.floor((np.asarray(xy, np.float64) - self.origin) / self.cell_size).astype(np.int64)
        return ij[..., ::-1]

    def to_world(self, cells: np.ndarray) -> np.ndarray:
        """float64 ``(..., 2)`` map-frame centres of cells ``(..., 2)`` given as ``(iy, ix)``."""
        cells = np.asarray(cells)
        return self.origin + (cells[..., ::-1].astype(np.float64) + 0.5) * self.cell_size

    def in_bounds(self, cells: np.ndarray) -> np.ndarray:
        """bool ``(...)``: cells ``(..., 2)`` on the grid."""
        cells = np.asarray(cells)
        n = self.shape[0]
        return (cells[..., 0] >= 0) & (cells[..., 0] < n) & (cells[..., 1] >= 0) & (cells[..., 1] < n)

    def state_at(self, xy: np.ndarray) -> np.ndarray:
        """int8 ``(...)``: state of the cells under map-frame points ``(..., 2)`` (UNKNOWN off the grid)."""
        cells = self.to_cell(xy)
        ok = self.in_bounds(cells)
        out = np.full(cells.shape[:-1], UNKNOWN, np.int8)
        out[ok] = self._state[cells[ok][:, 0], cells[ok][:, 1]]
        return out

    def window(self, margin: float = 1.0) -> MapWindow:
        """The crop of the observed cells plus `margin` metres (at least one cell) on every side.

        Cached until the map changes. Before the first update it is the margin around the start.
        """
        m = max(1, int(math.ceil(margin / self.cell_size - 1e-9)))
        key = (self.version, m)
        if self._window_cache is not None and self._window_cache[0] == key:
            return self._window_cache[1]
        n = self.shape[0]
        c = n // 2
        y0, y1, x0, x1 = self._bounds if self._bounds is not None else (c, c + 1, c, c + 1)
        y0, x0 = max(0, y0 - m), max(0, x0 - m)
        y1, x1 = min(n, y1 + m), min(n, x1 + m)
        state = self._state[y0:y1, x0:x1].copy()
        win = MapWindow(
            state=state,
            inflated=inflate(state == OCCUPIED, self.cell_size, self.config.agent_radius),
            offset=(y0, x0),
            corner=self.origin + np.array([x0, y0], np.float64) * self.cell_size,
            cell_size=self.cell_size,
        )
        self._window_cache = (key, win)
        return win

    # ----------------------------------------------------------------------------------------- updates
    def reset(self) -> None:
        """Forget everything (a new episode)."""
        self._state[:] = UNKNOWN
        self._evidence[:] = 0
        self._felt[:] = False
        self._bounds = None
        self._window_cache = None
        self.version += 1

    def update(self, depth: np.ndarray, odometry: np.ndarray) -> None:
        """Fold one frame into the map.

        Args:
          depth: float ``(H, W)`` or ``(H, W, 1)`` planar depth in metres, in ``[0, max_depth]``.
          odometry: float ``(3,)`` the agent's ``(x, y, yaw)`` in the odometry frame (m, m, rad).
        Raises:
          ValueError: a malformed depth image or pose.
        """
        cfg = self.config
        d = np.asarray(depth)
        if d.ndim == 3 and d.shape[-1] == 1:
            d = d[..., 0]
        if d.ndim != 2 or d.shape[0] == 0 or d.shape[1] == 0:
            raise ValueError(f"depth must have shape (H, W) or (H, W, 1), got {np.shape(depth)}")
        d = d.astype(np.float64)
        if not np.isfinite(d).all() or d.min() < 0:
            raise ValueError("depth must be finite and non-negative")
        x, y, yaw = _pose(odometry)
        hit_x, hit_y, miss_x, miss_y = self._projector.project(d, x, y, yaw)

        # The agent's own footprint: the cells lying wholly inside its disc, which touches no obstacle.
        foot = self.to_world(self.to_cell(np.array([x, y])))[None, :] + self._disc
        inner = cfg.agent_radius - self.cell_size * math.sqrt(0.5)
        foot = foot[np.hypot(foot[:, 0] - x, foot[:, 1] - y) <= max(inner, 0.0)]
        miss_x.append(foot[:, 0])
        miss_y.append(foot[:, 1])

        self._fold(
            self._points_to_cells(np.concatenate(hit_x), np.concatenate(hit_y)),
            self._points_to_cells(np.concatenate(miss_x), np.concatenate(miss_y)),
        )

    def mark_obstacle(self, xy: np.ndarray) -> None:
        """Make the cells under map-frame points ``(..., 2)`` occupied for good (a collision felt there)."""
        pts = np.asarray(xy, np.float64).reshape(-1, 2)
        if not np.isfinite(pts).all():
            raise ValueError("obstacle points must be finite")
        iy, ix = self._points_to_cells(pts[:, 0], pts[:, 1])
        self._felt[iy, ix] = True
        empty = np.zeros(0, np.int64)
        self._fold((iy, ix), (empty, empty))

    # ----------------------------------------------------------------------------------------- internals
    def _points_to_cells(self, px: np.ndarray, py: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """int64 ``(iy, ix)`` of the points on the grid (points off the grid are dropped)."""
        ix = np.floor((px - self.origin[0]) / self.cell_size).astype(np.int64)
        iy = np.floor((py - self.origin[1]) / self.cell_size).astype(np.int64)
        n = self.shape[0]
        ok = (ix >= 0) & (ix < n) & (iy >= 0) & (iy < n)
        if ok.all():
            return iy, ix
        return iy[ok], ix[ok]

    def _fold(self, hits: tuple[np.ndarray, np.ndarray], misses: tuple[np.ndarray, np.ndarray]) -> None:
        """Apply one frame's hit and miss cells (``(iy, ix)`` int64 arrays) to the evidence and states."""
        ys = [a for a in (hits[0], misses[0]) if len(a)]
        xs = [a for a in (hits[1], misses[1]) if len(a)]
        if not ys:
            return
        y0, y1 = min(int(a.min()) for a in ys), max(int(a.max()) for a in ys) + 1
        x0, x1 = min(int(a.min()) for a in xs), max(int(a.max()) for a in xs) + 1
        hit = np.zeros((y1 - y0, x1 - x0), bool)
        miss = np.zeros_like(hit)
        hit[hits[0] - y0, hits[1] - x0] = True
        miss[misses[0] - y0, misses[1] - x0] = True
        cfg = self.config
        ev = self._evidence[y0:y1, x0:x1].astype(np.int16)
        ev += cfg.hit_evidence * hit
        ev -= cfg.miss_evidence * (miss & ~hit)
        np.clip(ev, *cfg.evidence_range, out=ev)
        self._evidence[y0:y1, x0:x1] = ev
        st = self._state[y0:y1, x0:x1]
        seen = (st != UNKNOWN) | hit | miss
        occupied = (ev > 0) | self._felt[y0:y1, x0:x1]
        st[...] = np.where(seen, np.where(occupied, OCCUPIED, FREE), UNKNOWN)
        if self._bounds is None:
            self._bounds = [y0, y1, x0, x1]
        else:
            b = self._bounds
            self._bounds = [min(b[0], y0), max(b[1], y1), min(b[2], x0), max(b[3], x1)]
        self.version += 1


def _pose(odometry: np.ndarray) -> tuple[float, float, float]:
    pose = np.asarray(odometry, np.float64).reshape(-1)
    if pose.shape != (3,) or not np.isfinite(pose).all():
        raise ValueError(
            f"odometry must be 3 finite numbers (x, y, yaw), got {np.asarray(odometry).tolist()}"
        )
    return float(pose[0]), float(pose[1]), float(pose[2])


__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "ExploredMap",
    "MapConfig",
    "MapWindow",
    "inflate",
    "label_components",
    "map_to_world",
    "world_to_map",
]
