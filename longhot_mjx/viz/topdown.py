"""Top-down pictures of floor plans and episodes with OpenCV (host-only).

North (+y) is up and east (+x) is right. The map covers the apartment plus `MARGIN` metres on each side;
a legend strip with a scale bar sits below it. Colours are RGB.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from longhot_mjx.scenes import objects
from longhot_mjx.scenes.floorplan import FloorPlan
from longhot_mjx.scenes.occupancy import OccupancyGrid

#: Metres of empty border drawn around the apartment.
MARGIN = 0.5
LEGEND_HEIGHT = 28

BACKGROUND = (255, 255, 255)
FLOOR = (235, 232, 222)
#: Floor inside the apartment where the agent's centre cannot stand (too close to an obstacle).
FLOOR_BLOCKED = (210, 206, 196)
WALL = (45, 45, 50)
FURNITURE = (140, 95, 55)
PATH = (30, 110, 220)
AGENT_PATH = (230, 60, 30)
START = (20, 20, 20)
TEXT = (20, 20, 20)


def _u8(rgb: tuple[float, float, float] | np.ndarray) -> tuple[int, int, int]:
    """uint8 colour tuple of a float rgb in [0, 1]."""
    c = np.clip(np.round(np.asarray(rgb, np.float64) * 255), 0, 255).astype(int)
    return int(c[0]), int(c[1]), int(c[2])


def map_shape(plan: FloorPlan, pixels_per_metre: float = 20) -> tuple[int, int]:
    """``(rows, cols)`` of the map part of the picture (without the legend strip)."""
    cols = int(math.ceil((plan.width + 2 * MARGIN) * pixels_per_metre))
    rows = int(math.ceil((plan.depth + 2 * MARGIN) * pixels_per_metre))
    return rows, cols


def world_to_pixel(xy: np.ndarray, plan: FloorPlan, pixels_per_metre: float = 20) -> np.ndarray:
    """int64 ``(..., 2)`` pixel ``(col, row)`` of world points float ``(..., 2)`` ``(x, y)`` in metres.

    The pixel is the one whose square contains the point (row 0 at the top, the north edge).
    """
    xy = np.asarray(xy, np.float64)
    rows, _ = map_shape(plan, pixels_per_metre)
    col = np.floor((xy[..., 0] + MARGIN) * pixels_per_metre)
    row = rows - 1 - np.floor((xy[..., 1] + MARGIN) * pixels_per_metre)
    return np.stack([col, row], axis=-1).astype(np.int64)


def _fill_boxes(img: np.ndarray, boxes: np.ndarray, plan: FloorPlan, ppm: float, colour: tuple) -> None:
    """Fill footprints float ``(N, 4)`` ``[xmin, ymin, xmax, ymax]`` (in place)."""
    for b in np.asarray(boxes, np.float64).reshape(-1, 4):
        (c0, r1), (c1, r0) = world_to_pixel(np.array([[b[0], b[1]], [b[2], b[3]]]), plan, ppm)
        cv2.rectangle(img, (int(c0), int(r0)), (int(c1), int(r1)), colour, thickness=-1)


def _floor(img: np.ndarray, plan: FloorPlan, grid: OccupancyGrid | None, ppm: float) -> None:
    rows, cols = img.shape[:2]
    cs, rs = np.meshgrid(np.arange(cols) + 0.5, np.arange(rows) + 0.5)
    x = cs / ppm - MARGIN
    y = (rows - rs) / ppm - MARGIN
    inside = (x > 0) & (x < plan.width) & (y > 0) & (y < plan.depth)
    img[inside] = FLOOR
    if grid is not None:
        nav = grid.is_navigable(np.stack([x, y], axis=-1))
        img[inside & ~nav] = FLOOR_BLOCKED


def _polyline(img: np.ndarray, pts: np.ndarray, plan: FloorPlan, ppm: float, colour: tuple) -> None:
    pts = np.asarray(pts, np.float64).reshape(-1, 2)
    if len(pts) < 2:
        return
    px = world_to_pixel(pts, plan, ppm).astype(np.int32).reshape(-1, 1, 2)
    thickness = max(1, int(round(ppm / 10)))
    cv2.polylines(img, [px], isClosed=False, color=colour, thickness=thickness, lineType=cv2.LINE_AA)


def _disc(img: np.ndarray, xy: np.ndarray, plan: FloorPlan, ppm: float, colour: tuple) -> None:
    c, r = world_to_pixel(np.asarray(xy, np.float64), plan, ppm)
    radius = max(3, int(round(objects.OBJECT_RADIUS * ppm)))
    cv2.circle(img, (int(c), int(r)), radius + 1, (0, 0, 0), thickness=-1, lineType=cv2.LINE_8)
    cv2.circle(img, (int(c), int(r)), radius, colour, thickness=-1, lineType=cv2.LINE_8)


def _arrow(img: np.ndarray, pose: tuple[float, float, float], plan: FloorPlan, ppm: float) -> None:
    x, y, yaw = (float(v) for v in pose)
    length = max(0.6, 12 / ppm)
    tail, head = world_to_pixel(
        np.array([[x, y], [x + length * math.cos(yaw), y + length * math.sin(yaw)]]), plan, ppm
    )
    thickness = max(1, int(round(ppm / 8)))
    cv2.arrowedLine(
        img,
        tuple(int(v) for v in tail),
        tuple(int(v) for v in head),
        START,
        thickness,
        cv2.LINE_AA,
        tipLength=0.4,
    )


_FONT = cv2.FONT_HERSHEY_SIMPLEX
_FONT_SCALE = 0.35
_LINE = 16


def _scale_bar_metres(cols: int, ppm: float) -> int:
    """The largest of 1, 2, 5, 10, 20 m whose bar fits a quarter of the width (at least 1 m)."""
    bar_m = 1
    for m in (1, 2, 5, 10, 20):
        if m * ppm <= cols / 4:
            bar_m = m
    return bar_m


def _legend_layout(
    cols: int, ppm: float, entries: list[tuple[str, tuple]]
) -> list[tuple[int, int, str, tuple]]:
    """``(x, line, label, colour)`` of each legend swatch; line 0 starts after the scale bar."""
    bar_end = 6 + int(round(_scale_bar_metres(cols, ppm) * ppm)) + 40
    out, x, line = [], bar_end, 0
    for label, colour in entries:
        (tw, _), _ = cv2.getTextSize(label, _FONT, _FONT_SCALE, 1)
        if x + 14 + tw > cols and x > 6:
            x, line = 6, line + 1
        out.append((x, line, label, colour))
        x += 14 + tw + 12
    return out


def _legend_height(cols: int, ppm: float, entries: list[tuple[str, tuple]]) -> int:
    lines = 1 + max((line for _, line, _, _ in _legend_layout(cols, ppm, entries)), default=0)
    return LEGEND_HEIGHT + (lines - 1) * _LINE


def _legend(img: np.ndarray, top: int, ppm: float, entries: list[tuple[str, tuple]]) -> None:
    """Scale bar and legend swatches in the strip below the map, starting at row `top` (in place)."""
    cols = img.shape[1]
    y = top + LEGEND_HEIGHT // 2
    bar_m = _scale_bar_metres(cols, ppm)
    x0, x1 = 6, 6 + int(round(bar_m * ppm))
    cv2.line(img, (x0, y), (x1, y), TEXT, 2)
    cv2.line(img, (x0, y - 4), (x0, y + 4), TEXT, 1)
    cv2.line(img, (x1, y - 4), (x1, y + 4), TEXT, 1)
    cv2.putText(img, f"{bar_m} m", (x1 + 4, y + 4), _FONT, _FONT_SCALE, TEXT, 1, cv2.LINE_AA)
    for x, line, label, colour in _legend_layout(cols, ppm, entries):
        yy = y + line * _LINE
        cv2.rectangle(img, (x, yy - 5), (x + 10, yy + 5), colour, thickness=-1)
        cv2.rectangle(img, (x, yy - 5), (x + 10, yy + 5), (0, 0, 0), thickness=1)
        cv2.putText(img, label, (x + 14, yy + 4), _FONT, _FONT_SCALE, TEXT, 1, cv2.LINE_AA)


def draw_topdown(
    plan: FloorPlan,
    grid: OccupancyGrid | None = None,
    *,
    goal: np.ndarray | None = None,
    targets: np.ndarray | None = None,
    target_rgb: np.ndarray | None = None,
    container: np.ndarray | None = None,
    start: tuple[float, float, float] | None = None,
    path: np.ndarray | None = None,
    agent_path: np.ndarray | None = None,
    pixels_per_metre: float = 20,
) -> np.ndarray:
    """A top-down picture of `plan` and, optionally, an episode drawn on it.

    Args:
      plan: the floor plan (walls dark, furniture brown, floor light).
      grid: if given, floor cells where the agent cannot stand are shaded darker.
      goal, container: float ``(2,)`` centres, drawn as discs in the goal/container colours.
      targets: float ``(K, 2)`` centres; `target_rgb` float ``(K, 3)`` in [0, 1] (default: the palette
        in order).
      start: ``(x, y, yaw)`` start pose, drawn as an arrow along the heading.
      path: float ``(M, 2)`` polyline (e.g. the reference path), in blue.
      agent_path: float ``(M, 2)`` polyline of the agent's trajectory, in red.
      pixels_per_metre: map resolution.
    Returns:
      uint8 ``(rows + legend, cols, 3)`` RGB image: the map is the top ``(rows, cols) = map_shape(plan,
      ppm)`` part; the legend strip below is `LEGEND_HEIGHT` rows, plus 16 per extra line of entries.
    """
    if pixels_per_metre <= 0:
        raise ValueError(f"pixels_per_metre must be positive, got {pixels_per_metre}")
    ppm = float(pixels_per_metre)
    rows, cols = map_shape(plan, ppm)
    canvas = np.empty((rows, cols, 3), np.uint8)
    canvas[:] = BACKGROUND
    _floor(canvas, plan, grid, ppm)
    if len(plan.furniture):
        _fill_boxes(canvas, plan.furniture[:, :4], plan, ppm, FURNITURE)
    if len(plan.walls):
        _fill_boxes(canvas, plan.walls[:, :4], plan, ppm, WALL)
    entries: list[tuple[str, tuple]] = []
    if path is not None:
        _polyline(canvas, path, plan, ppm, PATH)
        entries.append(("path", PATH))
    if agent_path is not None:
        _polyline(canvas, agent_path, plan, ppm, AGENT_PATH)
        entries.append(("agent", AGENT_PATH))
    if targets is not None:
        targets = np.asarray(targets, np.float64).reshape(-1, 2)
        rgb = objects.TARGET_RGB[: len(targets)] if target_rgb is None else np.asarray(target_rgb, np.float64)
        if rgb.shape != (len(targets), 3):
            raise ValueError(f"target_rgb must have shape ({len(targets)}, 3), got {rgb.shape}")
        for xy, c in zip(targets, rgb, strict=True):
            _disc(canvas, xy, plan, ppm, _u8(c))
        if len(targets):
            entries.append(("targets", _u8(rgb[0])))
    if container is not None:
        _disc(canvas, container, plan, ppm, _u8(objects.CONTAINER_RGB))
        entries.append(("container", _u8(objects.CONTAINER_RGB)))
    if goal is not None:
        _disc(canvas, goal, plan, ppm, _u8(objects.GOAL_RGB))
        entries.append(("goal", _u8(objects.GOAL_RGB)))
    if start is not None:
        _arrow(canvas, start, plan, ppm)
        entries.append(("start", START))
    img = np.empty((rows + _legend_height(cols, ppm, entries), cols, 3), np.uint8)
    img[:] = BACKGROUND
    img[:rows] = canvas
    _legend(img, rows, ppm, entries)
    return img
