"""Where a picture of HTP's state looks: its frame, extent and resolution (host-only, NumPy).

Frames (`HTPView`): the agent's map lives in its odometry frame (`agents.htp.mapping`). A view without a
start pose draws that frame (the start heading to the right); a view given the episode's start pose draws
the world frame, north up, like `viz.topdown`, reading the agent's map cell by cell under every pixel.
Pixel ``(col, row)`` holds the points ``extent[0] + [col, col + 1) / ppm`` in x and, counted from the
bottom, likewise in y (row 0 at the top), the convention of `viz.topdown.world_to_pixel`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from longhot_mjx.agents.htp.mapping import map_to_world, world_to_map
from longhot_mjx.scenes.floorplan import FloorPlan
from longhot_mjx.viz.topdown import MARGIN

if TYPE_CHECKING:
    from longhot_mjx.agents.htp.agent import HTPAgent

#: The finest map resolution `HTPView.for_plan` picks.
MAX_PIXELS_PER_METRE = 40.0


class HTPView:
    """Where a picture of HTP's state looks: a rectangle of the display frame at a resolution.

    Args:
      extent: ``(xmin, ymin, xmax, ymax)`` metres of the display frame (the world frame when `start_pose`
        is given, else the odometry frame).
      pixels_per_metre: resolution.
      start_pose: the episode's world start pose ``(x, y, yaw)``; it ties the odometry frame to the world.

    Attributes:
      shape: ``(rows, cols)`` of the map part of a picture.
    """

    def __init__(
        self,
        extent: Sequence[float],
        pixels_per_metre: float = 20.0,
        start_pose: Sequence[float] | None = None,
    ):
        x0, y0, x1, y1 = (float(v) for v in extent)
        if not (math.isfinite(x0 + y0 + x1 + y1) and x1 > x0 and y1 > y0):
            raise ValueError(f"extent must be finite (xmin, ymin, xmax, ymax) with max > min, got {extent}")
        if not pixels_per_metre > 0:
            raise ValueError(f"pixels_per_metre must be positive, got {pixels_per_metre}")
        self.extent = (x0, y0, x1, y1)
        self.ppm = float(pixels_per_metre)
        self.start_pose = None if start_pose is None else np.asarray(start_pose, np.float64).reshape(3)
        self.shape = (
            int(math.ceil((y1 - y0) * self.ppm - 1e-9)),
            int(math.ceil((x1 - x0) * self.ppm - 1e-9)),
        )
        self._centres: np.ndarray | None = None

    @classmethod
    def for_plan(
        cls,
        plan: FloorPlan,
        start_pose: Sequence[float],
        box: tuple[int, int] = (440, 720),
        most: float = MAX_PIXELS_PER_METRE,
    ) -> HTPView:
        """The world-frame view of the whole apartment plus `viz.topdown.MARGIN`, at the finest resolution
        (at most `most`, two decimals) whose map part fits `box` ``(rows, cols)``."""
        w, h = plan.width + 2 * MARGIN, plan.depth + 2 * MARGIN
        if box[0] <= 0 or box[1] <= 0:
            raise ValueError(f"box must have positive rows and cols, got {box}")
        ppm = min(float(most), math.floor(min(box[0] / h, box[1] / w) * 100) / 100)
        return cls((-MARGIN, -MARGIN, plan.width + MARGIN, plan.depth + MARGIN), ppm, start_pose)

    @classmethod
    def around(
        cls,
        agent: HTPAgent,
        pose: Sequence[float],
        start_pose: Sequence[float] | None = None,
        margin: float = 1.0,
        pixels_per_metre: float = 20.0,
    ) -> HTPView:
        """A view of all the agent has seen, its nodes, frontiers and odometry `pose`, plus `margin` (m)."""
        pts = [np.asarray(pose, np.float64).reshape(-1)[:2][None, :], agent.graph.positions.reshape(-1, 2)]
        frontiers = getattr(agent, "info", {}).get("frontiers")
        if frontiers is not None:
            pts.append(np.asarray(frontiers, np.float64).reshape(-1, 2))
        bounds = agent.map.observed_bounds
        if bounds is not None:
            iy0, iy1, ix0, ix1 = bounds
            cs = agent.map.cell_size
            lo = agent.map.origin + cs * np.array([ix0, iy0], np.float64)
            hi = agent.map.origin + cs * np.array([ix1, iy1], np.float64)
            pts.append(np.array([[lo[0], lo[1]], [hi[0], lo[1]], [lo[0], hi[1]], [hi[0], hi[1]]]))
        xy = np.concatenate(pts)
        if start_pose is not None:
            xy = map_to_world(xy, np.asarray(start_pose, np.float64))
        lo, hi = xy.min(axis=0) - margin, xy.max(axis=0) + margin
        return cls((lo[0], lo[1], hi[0], hi[1]), pixels_per_metre, start_pose)

    # ------------------------------------------------------------------------------------- frames
    def display_of(self, odometry_xy: np.ndarray) -> np.ndarray:
        """float64 ``(..., 2)``: odometry-frame points in the display frame."""
        xy = np.asarray(odometry_xy, np.float64)
        return xy if self.start_pose is None else map_to_world(xy, self.start_pose)

    def pixel(self, display_xy: np.ndarray) -> np.ndarray:
        """int64 ``(..., 2)`` pixel ``(col, row)`` of display-frame points ``(..., 2)`` (unclipped)."""
        xy = np.asarray(display_xy, np.float64)
        x0, y0 = self.extent[:2]
        col = np.floor((xy[..., 0] - x0) * self.ppm)
        row = self.shape[0] - 1 - np.floor((xy[..., 1] - y0) * self.ppm)
        return np.stack([col, row], axis=-1).astype(np.int64)

    def to_pixel(self, odometry_xy: np.ndarray) -> np.ndarray:
        """int64 ``(..., 2)`` pixel ``(col, row)`` of odometry-frame points ``(..., 2)``."""
        return self.pixel(self.display_of(odometry_xy))

    def world_to_pixel(self, world_xy: np.ndarray) -> np.ndarray:
        """int64 ``(..., 2)`` pixel ``(col, row)`` of world points (needs the view's start pose)."""
        if self.start_pose is None:
            raise ValueError("world points need a view with the episode's start_pose")
        return self.pixel(world_xy)

    def heading(self, odometry_yaw: float) -> float:
        """The display-frame heading (rad) of an odometry-frame heading."""
        return float(odometry_yaw) + (0.0 if self.start_pose is None else float(self.start_pose[2]))

    def pixel_centres(self) -> np.ndarray:
        """float64 ``(rows, cols, 2)``: odometry-frame points under the pixel centres (cached)."""
        if self._centres is None:
            rows, cols = self.shape
            x0, y0 = self.extent[:2]
            cc, rr = np.meshgrid(np.arange(cols) + 0.5, np.arange(rows) + 0.5)
            xy = np.stack([x0 + cc / self.ppm, y0 + (rows - rr) / self.ppm], axis=-1)
            self._centres = xy if self.start_pose is None else world_to_map(xy, self.start_pose)
        return self._centres


__all__ = ["MAX_PIXELS_PER_METRE", "HTPView"]
