"""Procedural apartments: a seed becomes a multi-room floor plan of axis-aligned boxes (host-only).

A plan is built by recursive partition of a rectangle. Every split adds one interior wall with one
doorway (sometimes two), so the rooms form a connected tree; box furniture is then placed in the rooms
and any piece that would cut the navigable space in two is left out. The result is checked once more
on the inflated occupancy grid and a plan that fails is regenerated from the next attempt's stream.

Coordinates are metres, x to the east and y to the north, the apartment spanning ``[0, width] x [0, depth]``
(outer-wall centre lines). Everything is a pure function of ``(GENERATOR_VERSION, family, seed)``: the
random stream is numpy's PCG64 and every coordinate is rounded to a millimetre, so plans are
byte-identical on any machine (see `FloorPlan.digest`).
"""

from __future__ import annotations

import dataclasses
import hashlib

import numpy as np

from longhot_mjx.errors import SceneGenerationError
from longhot_mjx.scenes.floorplan import (
    AGENT_RADIUS,
    GENERATOR_VERSION,
    MIN_DOOR_WIDTH,
    WALL_THICKNESS,
    FloorPlan,
    Generator,
)
from longhot_mjx.scenes.occupancy import OccupancyGrid, box_distances, cell_centres, count_components


@dataclasses.dataclass(frozen=True)
class ApartmentConfig:
    """Parameters of a family of apartments (all lengths in metres)."""

    family: str = "standard"
    side_range: tuple[float, float] = (12.0, 30.0)
    #: If set, one side (chosen at random) is drawn from this range instead (the large family).
    long_side_range: tuple[float, float] | None = None
    rooms_range: tuple[int, int] = (4, 12)
    min_room_side: float = 2.6
    door_width_range: tuple[float, float] = (1.0, 1.4)
    second_door_prob: float = 0.3
    furniture_per_room: tuple[int, int] = (1, 4)
    furniture_side_range: tuple[float, float] = (0.4, 1.8)
    furniture_height_range: tuple[float, float] = (0.4, 1.1)
    door_clearance: float = 1.0
    #: A furniture box either touches another obstacle or leaves at least this gap (no slivers of floor
    #: an agent could only pass in a perfectly straight line).
    min_passage: float = 0.9
    max_attempts: int = 20

    def __post_init__(self) -> None:
        if self.door_width_range[0] < MIN_DOOR_WIDTH:
            raise ValueError(
                f"door_width_range must start at >= {MIN_DOOR_WIDTH} m, got {self.door_width_range}"
            )
        if self.rooms_range[0] < 1 or self.rooms_range[0] > self.rooms_range[1]:
            raise ValueError(f"rooms_range must be 1 <= low <= high, got {self.rooms_range}")


STANDARD = ApartmentConfig()
LARGE = ApartmentConfig(
    family="large", side_range=(16.0, 36.0), long_side_range=(41.0, 60.0), rooms_range=(10, 24)
)
FAMILIES: dict[str, ApartmentConfig] = {"standard": STANDARD, "large": LARGE}


class TinyGenerator(Generator):
    """A fixed 8 m x 6 m two-room flat with one doorway and one table, for tests (ignores the seed)."""

    family = "tiny"

    def __call__(self, seed: int = 0) -> FloorPlan:
        t = WALL_THICKNESS / 2
        w, h = 8.0, 6.0
        walls = [
            [-t, -t, w + t, t],  # south
            [-t, h - t, w + t, h + t],  # north
            [-t, -t, t, h + t],  # west
            [w - t, -t, w + t, h + t],  # east
            [4.0 - t, 0.0, 4.0 + t, 2.5],  # partition, south of the door
            [4.0 - t, 3.7, 4.0 + t, h],  # partition, north of the door
        ]
        furniture = [[5.5, 4.2, 6.7, 5.2, 0.75]]
        rooms = [[0.0, 0.0, 4.0, h], [4.0, 0.0, w, h]]
        doors = [[4.0 - t, 2.5, 4.0 + t, 3.7]]
        return FloorPlan(
            scene_id=f"tiny-{int(seed):05d}",
            family="tiny",
            seed=int(seed),
            generator_version=GENERATOR_VERSION,
            width=w,
            depth=h,
            walls=np.asarray(walls, np.float64),
            furniture=np.asarray(furniture, np.float64),
            rooms=np.asarray(rooms, np.float64),
            doors=np.asarray(doors, np.float64),
        )


@dataclasses.dataclass
class _Wall:
    """A wall on the line ``axis == coord`` (axis 0: x = coord) from `lo` to `hi`, with door gaps."""

    axis: int
    coord: float
    lo: float
    hi: float
    doors: list[tuple[float, float]] = dataclasses.field(default_factory=list)


class ApartmentGenerator(Generator):
    """Random apartments of one family (`STANDARD`, `LARGE`, or a custom `ApartmentConfig`)."""

    def __init__(self, config: ApartmentConfig | str = STANDARD, cell_size: float = 0.1):
        if isinstance(config, str):
            if config not in FAMILIES:
                raise ValueError(f"unknown scene family {config!r}; known: {sorted(FAMILIES)}")
            config = FAMILIES[config]
        self.config = config
        self.family = config.family
        self.cell_size = cell_size

    def __call__(self, seed: int) -> FloorPlan:
        cfg = self.config
        failures: list[str] = []
        for attempt in range(cfg.max_attempts):
            rng = np.random.Generator(
                np.random.PCG64([int(GENERATOR_VERSION), _family_key(cfg.family), seed, attempt])
            )
            try:
                plan = self._build(seed, rng)
            except _Retry as why:
                failures.append(str(why))
                continue
            grid = OccupancyGrid.from_plan(plan, cell_size=self.cell_size)
            n = grid.num_components()
            if n == 1:
                return plan
            failures.append(f"navigable space has {n} connected components")
        raise SceneGenerationError(
            f"{cfg.family} scene seed {seed}: no valid plan in {cfg.max_attempts} attempts "
            f"(last failure: {failures[-1] if failures else 'none'})"
        )

    # -- construction ---------------------------------------------------------------------------

    def _build(self, seed: int, rng: np.random.Generator) -> FloorPlan:
        cfg = self.config
        sides = [_q(rng.uniform(*cfg.side_range)), _q(rng.uniform(*cfg.side_range))]
        if cfg.long_side_range is not None:
            sides[int(rng.integers(2))] = _q(rng.uniform(*cfg.long_side_range))
        width, depth = sides
        max_rooms = int((width // cfg.min_room_side) * (depth // cfg.min_room_side))
        n_rooms = int(min(rng.integers(cfg.rooms_range[0], cfg.rooms_range[1] + 1), max_rooms))
        if n_rooms < cfg.rooms_range[0]:
            raise _Retry(f"{width} x {depth} m cannot hold {cfg.rooms_range[0]} rooms")

        walls = [
            _Wall(1, 0.0, 0.0, width),
            _Wall(1, depth, 0.0, width),
            _Wall(0, 0.0, 0.0, depth),
            _Wall(0, width, 0.0, depth),
        ]
        rooms = [(0.0, 0.0, width, depth)]
        stalls = 0
        while len(rooms) < n_rooms:
            areas = np.array([(r[2] - r[0]) * (r[3] - r[1]) for r in rooms])
            i = int(rng.choice(len(rooms), p=areas / areas.sum()))
            split = self._split_room(rooms[i], walls, rng)
            if split is None:
                stalls += 1
                if stalls > 50:
                    raise _Retry(f"could only partition into {len(rooms)} of {n_rooms} rooms")
                continue
            wall, a, b = split
            walls.append(wall)
            rooms[i : i + 1] = [a, b]

        furniture = self._place_furniture(rooms, walls, width, depth, rng)
        wall_boxes, door_boxes = _wall_boxes(walls, width, depth)
        return FloorPlan(
            scene_id=f"{cfg.family}-{seed:05d}",
            family=cfg.family,
            seed=int(seed),
            generator_version=GENERATOR_VERSION,
            width=width,
            depth=depth,
            walls=np.round(np.asarray(wall_boxes, np.float64), 3),
            furniture=np.round(np.asarray(furniture, np.float64).reshape(-1, 5), 3),
            rooms=np.round(np.asarray(rooms, np.float64), 3),
            doors=np.round(np.asarray(door_boxes, np.float64).reshape(-1, 4), 3),
        )

    def _split_room(
        self, room: tuple[float, float, float, float], walls: list[_Wall], rng: np.random.Generator
    ) -> tuple[_Wall, tuple, tuple] | None:
        """Split `room` by a new wall with a door; None if no admissible split line exists."""
        cfg = self.config
        x0, y0, x1, y1 = room
        lx, ly = x1 - x0, y1 - y0
        if max(lx, ly) < 2 * cfg.min_room_side:
            return None
        # Split across the longer side (vertical wall when the room is wide), at random when nearly square.
        if abs(lx - ly) < 1.0:
            vertical = bool(rng.integers(2))
        else:
            vertical = lx > ly
        if vertical and lx < 2 * cfg.min_room_side:
            vertical = False
        if not vertical and ly < 2 * cfg.min_room_side:
            vertical = True
        lo, hi = (x0, x1) if vertical else (y0, y1)
        span_lo, span_hi = (y0, y1) if vertical else (x0, x1)
        candidates = np.round(np.arange(lo + cfg.min_room_side, hi - cfg.min_room_side + 1e-9, 0.05), 3)
        # The new wall ends on the two walls at span_lo and span_hi: keep clear of their doors.
        end_axis = 1 if vertical else 0
        blocked = [
            (d0, d1)
            for w in walls
            if w.axis == end_axis and w.coord in (span_lo, span_hi)
            for d0, d1 in w.doors
        ]
        margin = WALL_THICKNESS / 2 + 0.35
        ok = np.ones(len(candidates), bool)
        for d0, d1 in blocked:
            ok &= (candidates < d0 - margin) | (candidates > d1 + margin)
        candidates = candidates[ok]
        if len(candidates) == 0:
            return None
        c = float(candidates[int(rng.integers(len(candidates)))])
        wall = _Wall(0 if vertical else 1, c, span_lo, span_hi)
        n_doors = 2 if (rng.random() < cfg.second_door_prob and span_hi - span_lo > 6.0) else 1
        segments = (
            [(span_lo, span_hi)]
            if n_doors == 1
            else [(span_lo, (span_lo + span_hi) / 2), ((span_lo + span_hi) / 2, span_hi)]
        )
        for s0, s1 in segments:
            width = _q(rng.uniform(*cfg.door_width_range))
            end_gap = WALL_THICKNESS / 2 + 0.3
            lo_d, hi_d = s0 + end_gap, s1 - end_gap - width
            if hi_d < lo_d:
                return None
            d0 = _q(rng.uniform(lo_d, hi_d))
            wall.doors.append((d0, round(d0 + width, 3)))
        if vertical:
            return wall, (x0, y0, c, y1), (c, y0, x1, y1)
        return wall, (x0, y0, x1, c), (x0, c, x1, y1)

    def _place_furniture(
        self,
        rooms: list[tuple[float, float, float, float]],
        walls: list[_Wall],
        width: float,
        depth: float,
        rng: np.random.Generator,
    ) -> list[list[float]]:
        """Box furniture inside rooms, clear of doorways, never disconnecting the navigable space."""
        cfg = self.config
        t = WALL_THICKNESS / 2
        _, pts, inside = cell_centres(width, depth, self.cell_size)
        wall_rects, door_rects = _wall_boxes(walls, width, depth)
        clearance = box_distances(pts, np.asarray(wall_rects))
        door_rects_np = np.asarray(door_rects, np.float64).reshape(-1, 4)
        placed: list[list[float]] = []
        for x0, y0, x1, y1 in rooms:
            n = int(rng.integers(cfg.furniture_per_room[0], cfg.furniture_per_room[1] + 1))
            for _ in range(n):
                sx, sy = (_q(rng.uniform(*cfg.furniture_side_range)) for _ in range(2))
                height = _q(rng.uniform(*cfg.furniture_height_range))
                inner = (x0 + t, y0 + t, x1 - t, y1 - t)
                if inner[2] - inner[0] < sx + 0.9 or inner[3] - inner[1] < sy + 0.9:
                    continue
                # Against a wall half of the time, else free-standing with room to walk around it.
                roomy = (
                    inner[2] - inner[0] >= sx + 2 * cfg.min_passage
                    and inner[3] - inner[1] >= sy + 2 * cfg.min_passage
                )
                if rng.random() < 0.5 or not roomy:
                    side = int(rng.integers(4))
                    fx = _q(rng.uniform(inner[0], inner[2] - sx))
                    fy = _q(rng.uniform(inner[1], inner[3] - sy))
                    if side == 0:
                        fx = inner[0]
                    elif side == 1:
                        fx = inner[2] - sx
                    elif side == 2:
                        fy = inner[1]
                    else:
                        fy = inner[3] - sy
                else:
                    m = cfg.min_passage
                    fx = _q(rng.uniform(inner[0] + m, inner[2] - sx - m))
                    fy = _q(rng.uniform(inner[1] + m, inner[3] - sy - m))
                box = [round(fx, 3), round(fy, 3), round(fx + sx, 3), round(fy + sy, 3), height]
                grown = (
                    np.array([box[0], box[1], box[2], box[3]]) + np.array([-1, -1, 1, 1]) * cfg.door_clearance
                )
                if len(door_rects_np) and np.any(_overlaps(grown, door_rects_np)):
                    continue
                others = np.asarray(wall_rects + [p[:4] for p in placed], np.float64)
                gaps = _box_gaps(np.asarray(box[:4]), others)
                if np.any((gaps > 1e-6) & (gaps < cfg.min_passage)):
                    continue
                trial = np.minimum(clearance, box_distances(pts, np.asarray([box[:4]])))
                if count_components(inside & (trial > AGENT_RADIUS)) != 1:
                    continue
                clearance = trial
                placed.append(box)
        return placed


class _Retry(Exception):
    """Internal: this attempt failed a constraint; try the next random stream."""


def _family_key(family: str) -> int:
    return int.from_bytes(hashlib.sha256(family.encode()).digest()[:4], "little")


def _q(v: float, step: float = 0.05) -> float:
    """Round to a multiple of `step` (5 cm) and then to a millimetre, for byte-stable plans."""
    return round(round(float(v) / step) * step, 3)


def _is_outer(w: _Wall, width: float, depth: float) -> bool:
    return (w.axis == 0 and w.coord in (0.0, width)) or (w.axis == 1 and w.coord in (0.0, depth))


def _line_box(axis: int, coord: float, a: float, b: float, t: float) -> list[float]:
    if axis == 0:
        return [coord - t, a, coord + t, b]
    return [a, coord - t, b, coord + t]


def _box_gaps(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """Euclidean gap between rectangle `box` (4,) and each of `boxes` (N, 4); 0 where they touch/overlap."""
    dx = np.maximum(np.maximum(boxes[:, 0] - box[2], box[0] - boxes[:, 2]), 0.0)
    dy = np.maximum(np.maximum(boxes[:, 1] - box[3], box[1] - boxes[:, 3]), 0.0)
    return np.hypot(dx, dy)


def _overlaps(box: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    return (box[0] < boxes[:, 2]) & (boxes[:, 0] < box[2]) & (box[1] < boxes[:, 3]) & (boxes[:, 1] < box[3])


def _wall_boxes(
    walls: list[_Wall], width: float, depth: float
) -> tuple[list[list[float]], list[list[float]]]:
    """Wall footprints with the door gaps cut out, and the door openings themselves."""
    t = WALL_THICKNESS / 2
    wall_boxes: list[list[float]] = []
    door_boxes: list[list[float]] = []
    for w in walls:
        # Outer walls run past the corners so the shell is closed; inner walls end on the wall centre lines.
        lo, hi = (w.lo - t, w.hi + t) if _is_outer(w, width, depth) else (w.lo, w.hi)
        start = lo
        for d0, d1 in sorted(w.doors):
            wall_boxes.append(_line_box(w.axis, w.coord, start, d0, t))
            door_boxes.append(_line_box(w.axis, w.coord, d0, d1, t))
            start = d1
        wall_boxes.append(_line_box(w.axis, w.coord, start, hi, t))
    return wall_boxes, door_boxes
