"""One depth frame of HTP's camera projected onto the floor plane (host-only, NumPy; paper §3.1.4).

`FrameProjector.project` turns a depth image and the agent's pose into map-frame points: obstacle *hits*
and points *seen free*; `mapping.ExploredMap.update` folds them into its cells as evidence. Depth is planar
(metres along the optical axis, clipped to ``max_depth``; a pixel reading ``max_depth`` hit nothing within
range), the camera is ``camera_height`` above the floor looking horizontally with horizontal field of view
``hfov_deg``; pixel ``(row, col)`` has the slopes of `render.raycast.pixel_slopes`, so a pixel of depth
``d`` sees the point ``d`` ahead, ``u d`` to the right and ``camera_height + v d`` above the floor. Then:

* points with a height in ``obstacle_heights`` (above the floor, below the ceiling) are obstacle hits;
  the blocking points of neighbouring columns (each column's nearest hit) closer than ``max_gap`` are
  joined by a segment of hits: far from the camera columns sample a wall more sparsely than the cells,
  and a gap narrower than the agent (``max_gap`` = its diameter) is no passage anyway;
* free space is tested on a fixed lattice of floor points in the camera frame (spacing ``0.7 cell_size``,
  so every cell inside the view holds one; planar distance up to ``max_depth``): a point at planar
  distance ``p`` in the pixel column ``c`` is seen free when the lowest row whose ray meets the floor at
  or beyond ``p`` saw the floor (its depth is its floor distance, or ``max_depth`` when that is farther),
  or hit something at least a cell beyond ``p``, and ``p`` is not within a cell of the column's nearest
  hit (a cell holding part of a surface is left to the hits). That ray passes over the point, and the row
  below met the floor (or something) before it, so nothing as tall as the gap between the two rays stands
  there (under 0.25 m within 5 m at 64 rows; furniture is at least 0.4 m high). Points nearer than the
  bottom row's floor distance (0.88 m) are below the view: they are free when short, by a cell, of the
  column's nearest hit. This sees the floor behind low furniture as densely as in front of it.

The lattice and the rows' floor distances depend only on the image size, so they are computed once per
size (`RayTable`).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from longhot_mjx.render.raycast import pixel_slopes
from longhot_mjx.scenes.camera import CameraConfig

#: A depth at least this close to ``max_depth`` reads as "nothing hit within range" (metres).
_NO_HIT_EPS = 1e-3
#: Depths of vertically neighbouring pixels closer than this (metres) give one obstacle point.
_SAME_DEPTH = 1e-3
#: Relative tolerance of "this pixel saw the floor" (depth buffers are not exact).
_FLOOR_TOL = 2e-3


@dataclasses.dataclass(frozen=True)
class RayTable:
    """Per-image-size constants of the projection."""

    u: np.ndarray  # float64 (W,) rightward slope of each column
    v: np.ndarray  # float64 (H,) upward slope of each row
    fwd: np.ndarray  # float64 (S,) planar distance of each floor sample (camera frame, ahead)
    right: np.ndarray  # float64 (S,) its offset to the right (m)
    col: np.ndarray  # int64 (S,) the pixel column it lies in
    row: np.ndarray  # int64 (S,) the lowest row whose ray meets the floor at or beyond it (-1: below view)
    floor: np.ndarray  # float64 (S,) that row's floor distance, capped at max_depth


class FrameProjector:
    """Projects depth frames of one camera onto the floor plane (see the module docstring).

    Args (lengths in metres; `mapping.MapConfig` holds the defaults): camera_height, hfov_deg, max_depth:
      the camera. obstacle_heights: (low, high) heights of points that are obstacle hits. max_gap: blocking
      points of neighbouring columns closer than this are joined by hits. cell_size: the map's cell edge,
      which sets the floor lattice's spacing and the margins around hits.
    """

    def __init__(
        self,
        camera_height: float,
        hfov_deg: float,
        max_depth: float,
        obstacle_heights: tuple[float, float],
        max_gap: float,
        cell_size: float,
    ):
        self.camera_height = camera_height
        self.hfov_deg = hfov_deg
        self.max_depth = max_depth
        self.obstacle_heights = obstacle_heights
        self.max_gap = max_gap
        self.cell_size = cell_size
        self._tables: dict[tuple[int, int], RayTable] = {}

    def table(self, hw: tuple[int, int]) -> RayTable:
        """The `RayTable` of images of `hw` = (H, W) pixels (built once per size)."""
        if hw not in self._tables:
            cfg = self
            u, v = pixel_slopes(
                CameraConfig(
                    height_px=hw[0],
                    width_px=hw[1],
                    camera_height=cfg.camera_height,
                    hfov_deg=cfg.hfov_deg,
                    max_depth=cfg.max_depth,
                )
            )
            u, v = u.astype(np.float64), v.astype(np.float64)
            w = hw[1]
            tan_h = math.tan(math.radians(cfg.hfov_deg) / 2)
            # A square lattice of step 0.7 cells: its covering radius (0.49 cells) is below the inscribed
            # radius of a cell, so every cell inside the view holds a sample, whatever the heading.
            step = 0.7 * self.cell_size
            fwd = np.arange(step / 2, cfg.max_depth + 1e-9, step)
            side = np.arange(-cfg.max_depth * tan_h, cfg.max_depth * tan_h + step, step)
            ff, rr = (a.ravel() for a in np.meshgrid(fwd, side, indexing="ij"))
            col = np.floor((rr / ff / tan_h + 1) * w / 2).astype(np.int64)
            floor_rows = np.nonzero(v < 0)[0]  # top to bottom: floor distances decrease
            dist = cfg.camera_height / -v[floor_rows]
            # The lowest row with a floor distance >= the sample's: count the rows that reach that far.
            n_reach = np.searchsorted(-dist, -ff, side="right")
            near = ff < dist[-1]
            # Keep samples inside the view: within the image columns, and not beyond every row's reach
            # (only in images of a few rows).
            keep = (col >= 0) & (col < w) & (near | (n_reach > 0))
            ff, rr, col, n_reach, near = ff[keep], rr[keep], col[keep], n_reach[keep], near[keep]
            row = np.where(near, -1, floor_rows[0] + n_reach - 1)
            floor = np.where(near, 0.0, np.minimum(dist[np.maximum(n_reach - 1, 0)], cfg.max_depth))
            self._tables[hw] = RayTable(
                u=u,
                v=v,
                fwd=ff,
                right=rr,
                col=col,
                row=row.astype(np.int64),
                floor=floor,
            )
        return self._tables[hw]

    def project(
        self, d: np.ndarray, x: float, y: float, yaw: float
    ) -> tuple[list[np.ndarray], list[np.ndarray], list[np.ndarray], list[np.ndarray]]:
        """The hits and free points of one frame, in the frame of the pose.

        Args:
          d: float64 ``(H, W)`` planar depth in metres, finite, in ``[0, max_depth]``.
          x, y, yaw: the camera's pose (m, m, rad).
        Returns:
          ``(hit_x, hit_y, free_x, free_y)``: lists of float64 arrays of point coordinates (hits: the
          obstacle points, then the joins between columns; free: the floor points seen free).
        """
        cfg = self
        tab = self.table(d.shape)
        c, s = math.cos(yaw), math.sin(yaw)
        dir_x = c + tab.u * s  # (W,) horizontal displacement per planar metre of each column
        dir_y = s - tab.u * c

        hit = d < cfg.max_depth - _NO_HIT_EPS
        z = cfg.camera_height + tab.v[:, None] * d
        lo, hi = cfg.obstacle_heights
        obstacle = hit & (z >= lo) & (z <= hi)
        # A vertical surface gives every row of a column the same depth and so the same point: keep one.
        repeat = np.zeros_like(obstacle)
        repeat[1:] = obstacle[1:] & obstacle[:-1] & (np.abs(d[1:] - d[:-1]) <= _SAME_DEPTH)
        rows, cols = np.nonzero(obstacle & ~repeat)
        hit_x = [x + d[rows, cols] * dir_x[cols]]
        hit_y = [y + d[rows, cols] * dir_y[cols]]
        # Each column's nearest hit blocks its horizontal ray.
        d_block = np.where(obstacle, d, np.inf).min(axis=0)  # (W,)
        blocked = np.isfinite(d_block)

        # Floor samples: seen over by the lowest ray reaching beyond them, or short of the column's hit.
        margin = self.cell_size
        near = tab.row < 0
        ray_depth = d[np.maximum(tab.row, 0), tab.col]
        seen = (ray_depth >= tab.floor - _FLOOR_TOL * (1 + tab.floor)) | (tab.fwd < ray_depth - margin)
        # Not within a cell of the column's nearest hit: a cell holding part of it is left to the hits.
        first = d_block[tab.col]
        free = np.where(near, tab.fwd < first - margin, seen & (np.abs(tab.fwd - first) > margin))
        fx, fr = tab.fwd[free], tab.right[free]
        miss_x = [x + fx * c + fr * s]
        miss_y = [y + fx * s - fr * c]

        # Join the blocking points of neighbouring columns that lie closer than max_gap.
        bx = x + np.where(blocked, d_block, 0.0) * dir_x
        by = y + np.where(blocked, d_block, 0.0) * dir_y
        join = blocked[:-1] & blocked[1:] & (np.hypot(np.diff(bx), np.diff(by)) <= cfg.max_gap)
        if join.any():
            g = int(math.ceil(cfg.max_gap / (self.cell_size / 2)))
            f = (np.arange(1, g + 1) / (g + 1))[None, :]
            j = np.nonzero(join)[0][:, None]
            hit_x.append((bx[j] + f * (bx[j + 1] - bx[j])).ravel())
            hit_y.append((by[j] + f * (by[j + 1] - by[j])).ravel())
        return hit_x, hit_y, miss_x, miss_y


__all__ = ["FrameProjector", "RayTable"]
