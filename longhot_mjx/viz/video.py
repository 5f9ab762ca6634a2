"""Frames of episode videos and their MPEG-4 files (host-only, NumPy + OpenCV).

A frame is uint8 RGB: a text header across the top; below it, on the left, the egocentric RGB above the
depth (a colour map from dark purple at 0 m to yellow at the clip distance); on the right, a top-down map
of the apartment (`viz.topdown`) with the agent's path so far (red), the agent (a white disc ringed in
red, with a black heading line), the start pose (black arrow), the objects standing in the scene (targets
in their palette colours, the container yellow, the goal green), the objects in hand as small discs
around the agent, the delivered targets as small discs around the goal, and a legend with a scale bar.

Videos are MPEG-4 Part 2 (OpenCV's ``mp4v`` codec), written to a temporary file beside the destination
and renamed into place once complete.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from longhot_mjx.errors import LongHotError
from longhot_mjx.files import remove_stale_temporaries, temp_file
from longhot_mjx.scenes import objects
from longhot_mjx.scenes.floorplan import AGENT_RADIUS, FloorPlan
from longhot_mjx.scenes.occupancy import OccupancyGrid
from longhot_mjx.viz.topdown import (
    _LINE,
    AGENT_PATH,
    BACKGROUND,
    LEGEND_HEIGHT,
    MARGIN,
    START,
    TEXT,
    _arrow,
    _disc,
    _legend,
    _legend_height,
    _polyline,
    _u8,
    draw_topdown,
    map_shape,
    world_to_pixel,
)

#: Colour (RGB) of the agent's ring on the map.
AGENT_RGB = AGENT_PATH
#: Most rows (legend included) and columns of the map panel, and the finest map resolution.
MAP_BOX = (480, 720)
MAX_PIXELS_PER_METRE = 20.0
#: White pixels between the panels of a frame.
GAP = 4
#: Header text: rows per line and margin around the lines.
HEADER_LINE = 18
HEADER_PAD = 5
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_FONT_SCALE = 0.45

#: A header line: text (str) and colour swatches (RGB uint8 triples), left to right.
HeaderLine = Sequence[str | tuple[int, int, int]]


def depth_picture(depth: np.ndarray, max_depth: float) -> np.ndarray:
    """uint8 ``(H, W, 3)`` RGB colour map of depth float ``(H, W)`` or ``(H, W, 1)`` in [0, max_depth] m."""
    if max_depth <= 0:
        raise ValueError(f"max_depth must be positive, got {max_depth}")
    d = np.asarray(depth, np.float64)
    if d.ndim == 3 and d.shape[-1] == 1:
        d = d[..., 0]
    if d.ndim != 2:
        raise ValueError(f"depth must have shape (H, W) or (H, W, 1), got {np.shape(depth)}")
    grey = np.round(np.clip(d / max_depth, 0.0, 1.0) * 255).astype(np.uint8)
    return cv2.cvtColor(cv2.applyColorMap(grey, cv2.COLORMAP_VIRIDIS), cv2.COLOR_BGR2RGB)


def fit_pixels_per_metre(
    plan: FloorPlan, box: tuple[int, int] = MAP_BOX, most: float = MAX_PIXELS_PER_METRE
) -> float:
    """The map resolution (at most `most`) at which the map and a 2-line legend fit `box` (rows, cols)."""
    rows = box[0] - LEGEND_HEIGHT - _LINE
    if rows <= 0 or box[1] <= 0:
        raise ValueError(f"map box {box} leaves no room for the map")
    fit = min(rows / (plan.depth + 2 * MARGIN), box[1] / (plan.width + 2 * MARGIN))
    # Two decimals, rounded down, so the ceil in `map_shape` stays inside the box.
    return min(float(most), math.floor(fit * 100) / 100)


def _ring_offsets(n: int, centre_angle: float, spread: float) -> np.ndarray:
    """Angles (rad) of `n` slots spread `spread` apart around `centre_angle`."""
    return centre_angle + (np.arange(n) - (n - 1) / 2) * spread


class EpisodeMap:
    """The top-down panel of one episode: the apartment and legend drawn once, the moving parts per frame.

    Args:
      plan, grid: the episode's floor plan and occupancy grid (cells the agent cannot stand on shaded).
      start_pose: ``(x, y, yaw)`` of the start, drawn as an arrow.
      target_rgb: float ``(K, 3)`` target colours in [0, 1].
      pixels_per_metre: map resolution; by default the finest that fits `MAP_BOX`.
    """

    def __init__(
        self,
        plan: FloorPlan,
        grid: OccupancyGrid | None,
        start_pose: Sequence[float],
        target_rgb: np.ndarray,
        pixels_per_metre: float | None = None,
    ):
        ppm = fit_pixels_per_metre(plan) if pixels_per_metre is None else float(pixels_per_metre)
        if ppm <= 0:
            raise ValueError(f"pixels_per_metre must be positive, got {ppm}")
        self.plan = plan
        self.ppm = ppm
        self.start = tuple(float(v) for v in start_pose)
        self.target_rgb = [_u8(c) for c in np.asarray(target_rgb, np.float64).reshape(-1, 3)]
        rows, cols = map_shape(plan, ppm)
        entries: list[tuple[str, tuple]] = [("agent path", AGENT_PATH)]
        if self.target_rgb:
            entries.append(("targets", self.target_rgb[0]))
        entries += [
            ("container", _u8(objects.CONTAINER_RGB)),
            ("goal", _u8(objects.GOAL_RGB)),
            ("start", START),
        ]
        legend = np.empty((_legend_height(cols, ppm, entries), cols, 3), np.uint8)
        legend[:] = BACKGROUND
        _legend(legend, 0, ppm, entries)
        self._base = np.concatenate([draw_topdown(plan, grid, pixels_per_metre=ppm)[:rows], legend], axis=0)
        small = max(2, int(round(0.12 * ppm)))
        self._small = small
        self._agent_px = max(5, int(round(AGENT_RADIUS * ppm)))
        self._object_px = max(3, int(round(objects.OBJECT_RADIUS * ppm)))

    @property
    def shape(self) -> tuple[int, int]:
        """``(rows, cols)`` of the panel (map and legend)."""
        return int(self._base.shape[0]), int(self._base.shape[1])

    def _pixel(self, xy: np.ndarray) -> tuple[int, int]:
        c, r = world_to_pixel(np.asarray(xy, np.float64), self.plan, self.ppm)
        return int(c), int(r)

    def _small_discs(self, img: np.ndarray, centre: tuple[int, int], ring: int, angles, colours) -> None:
        for a, colour in zip(angles, colours, strict=True):
            c = (int(round(centre[0] + ring * math.cos(a))), int(round(centre[1] - ring * math.sin(a))))
            cv2.circle(img, c, self._small + 1, (0, 0, 0), thickness=-1, lineType=cv2.LINE_AA)
            cv2.circle(img, c, self._small, colour, thickness=-1, lineType=cv2.LINE_AA)

    def draw(
        self,
        path: np.ndarray,
        pose: Sequence[float],
        target_pos: np.ndarray,
        held: np.ndarray,
        delivered: np.ndarray,
        container_pos: np.ndarray,
        container_held: bool,
        goal: np.ndarray,
    ) -> np.ndarray:
        """uint8 ``shape + (3,)`` RGB panel of one moment of the episode.

        Args:
          path: float ``(M, 2)`` the agent's positions so far.
          pose: ``(x, y, yaw)`` now.
          target_pos: float ``(K, 2)``; held / delivered: bool ``(K,)`` (neither: standing in the scene).
          container_pos: float ``(2,)``; container_held: whether the agent carries it.
          goal: float ``(2,)``.
        """
        img = self._base.copy()
        ppm, plan = self.ppm, self.plan
        target_pos = np.asarray(target_pos, np.float64).reshape(-1, 2)
        held = np.asarray(held, bool).reshape(-1)
        delivered = np.asarray(delivered, bool).reshape(-1)
        k = len(self.target_rgb)
        if target_pos.shape[0] != k or held.shape != (k,) or delivered.shape != (k,):
            raise ValueError(
                f"expected {k} targets, got positions {target_pos.shape}, held {held.shape}, "
                f"delivered {delivered.shape}"
            )
        _polyline(img, path, plan, ppm, AGENT_PATH)
        _arrow(img, self.start, plan, ppm)
        _disc(img, goal, plan, ppm, _u8(objects.GOAL_RGB))
        if not container_held:
            _disc(img, container_pos, plan, ppm, _u8(objects.CONTAINER_RGB))
        for i in np.flatnonzero(~held & ~delivered):
            _disc(img, target_pos[i], plan, ppm, self.target_rgb[i])
        # Delivered targets: fixed slots (by target index) on a ring around the goal.
        ring = max(8, self._object_px + self._small + 3)
        done = np.flatnonzero(delivered)
        slots = math.pi / 2 + 2 * math.pi * done / max(k, 1)
        self._small_discs(img, self._pixel(goal), ring, slots, [self.target_rgb[i] for i in done])
        # The agent, and what it carries on a ring behind it.
        x, y, yaw = (float(v) for v in pose)
        centre = self._pixel(np.array([x, y]))
        r = self._agent_px
        tip = (int(round(centre[0] + 2 * r * math.cos(yaw))), int(round(centre[1] - 2 * r * math.sin(yaw))))
        cv2.circle(img, centre, r, (255, 255, 255), thickness=-1, lineType=cv2.LINE_AA)
        cv2.circle(img, centre, r, AGENT_RGB, thickness=2, lineType=cv2.LINE_AA)
        cv2.line(img, centre, tip, (0, 0, 0), 2, lineType=cv2.LINE_AA)
        carried = [self.target_rgb[i] for i in np.flatnonzero(held)]
        if container_held:
            carried.append(_u8(objects.CONTAINER_RGB))
        ring = max(8, self._agent_px + self._small + 3)
        self._small_discs(img, centre, ring, _ring_offsets(len(carried), yaw + math.pi, 0.8), carried)
        return img


def header_height(lines: int) -> int:
    """Rows of a header of `lines` lines."""
    return 2 * HEADER_PAD + HEADER_LINE * lines


def draw_header(img: np.ndarray, lines: Sequence[HeaderLine]) -> None:
    """Write `lines` (text and colour swatches) into the top `header_height(len(lines))` rows (in place)."""
    for n, items in enumerate(lines):
        baseline = HEADER_PAD + HEADER_LINE * n + HEADER_LINE - 5
        x = 6
        for item in items:
            if isinstance(item, str):
                cv2.putText(img, item, (x, baseline), _FONT, _FONT_SCALE, TEXT, 1, cv2.LINE_AA)
                (w, _), _ = cv2.getTextSize(item, _FONT, _FONT_SCALE, 1)
                x += w + 4
            else:
                top = baseline - 10
                cv2.rectangle(img, (x, top), (x + 11, top + 11), tuple(int(v) for v in item), thickness=-1)
                cv2.rectangle(img, (x, top), (x + 11, top + 11), (0, 0, 0), thickness=1)
                x += 15


def compose_frame(
    lines: Sequence[HeaderLine], rgb: np.ndarray, depth_rgb: np.ndarray, panel: np.ndarray
) -> np.ndarray:
    """uint8 ``(H, W, 3)`` RGB frame: the header, then [rgb above depth_rgb | panel].

    ``W = S + GAP + panel cols`` and ``H = header + max(2 S + GAP, panel rows)`` for views of ``S x S``,
    each rounded up to an even number (white padding), as video codecs want.
    """
    rgb, depth_rgb, panel = (np.asarray(a, np.uint8) for a in (rgb, depth_rgb, panel))
    if rgb.ndim != 3 or rgb.shape != depth_rgb.shape or rgb.shape[-1] != 3:
        raise ValueError(
            f"rgb and depth pictures must both be (S, S, 3), got {rgb.shape} and {depth_rgb.shape}"
        )
    s = rgb.shape[0]
    top = header_height(len(lines))
    body = max(2 * s + GAP, panel.shape[0])
    h, w = top + body, s + GAP + panel.shape[1]
    frame = np.full((h + h % 2, w + w % 2, 3), 255, np.uint8)
    draw_header(frame, lines)
    frame[top : top + s, :s] = rgb
    frame[top + s + GAP : top + 2 * s + GAP, :s] = depth_rgb
    frame[top : top + panel.shape[0], s + GAP : s + GAP + panel.shape[1]] = panel
    return frame


class Mp4Writer:
    """Writes RGB frames of one size into an MPEG-4 file (``mp4v``), atomically.

    Frames go to a temporary ``.mp4`` beside `path`, renamed to `path` by a clean `close()` (or the end of
    a ``with`` block); on an error inside the block the temporary file is removed and `path` untouched.
    """

    def __init__(self, path: str | os.PathLike, fps: float = 10.0):
        if not fps > 0:
            raise ValueError(f"fps must be positive, got {fps}")
        self.path = Path(path)
        self.fps = float(fps)
        self.frames = 0
        self._size: tuple[int, int] | None = None
        self._writer: cv2.VideoWriter | None = None
        self.path.parent.mkdir(parents=True, exist_ok=True)
        remove_stale_temporaries(self.path.parent, self.path.name)
        fd, self._tmp = temp_file(self.path, extension=".mp4")  # OpenCV picks the format by extension
        os.close(fd)

    def write(self, frame: np.ndarray) -> None:
        """Append one uint8 ``(H, W, 3)`` RGB frame (every frame of a file has the first one's size)."""
        frame = np.asarray(frame)
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
            raise ValueError(f"a frame is uint8 (H, W, 3), got {frame.dtype} {frame.shape}")
        size = (frame.shape[1], frame.shape[0])
        if self._writer is None:
            if self._tmp is None:
                raise LongHotError(f"{self.path}: the video is already closed")
            writer = cv2.VideoWriter(str(self._tmp), cv2.VideoWriter_fourcc(*"mp4v"), self.fps, size)
            if not writer.isOpened():
                raise LongHotError(
                    f"{self.path}: OpenCV cannot write MPEG-4 video (mp4v) here; opencv-python-headless "
                    "ships the encoder"
                )
            self._writer, self._size = writer, size
        elif size != self._size:
            raise ValueError(f"frame size {size} differs from the video's {self._size} (width, height)")
        self._writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))
        self.frames += 1

    def close(self) -> Path:
        """Finish the file and move it into place; returns `path`."""
        if self._tmp is None:
            return self.path
        if self._writer is None:
            self.abort()
            raise LongHotError(f"{self.path}: a video needs at least one frame")
        self._writer.release()
        self._writer = None
        os.replace(self._tmp, self.path)
        self._tmp = None
        return self.path

    def abort(self) -> None:
        """Drop the unfinished file (idempotent)."""
        if self._writer is not None:
            self._writer.release()
            self._writer = None
        if self._tmp is not None:
            self._tmp.unlink(missing_ok=True)
            self._tmp = None

    def __enter__(self) -> Mp4Writer:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


__all__ = [
    "AGENT_RGB",
    "EpisodeMap",
    "Mp4Writer",
    "compose_frame",
    "depth_picture",
    "draw_header",
    "fit_pixels_per_metre",
    "header_height",
]
