"""Scene splits: disjoint seed sets per split, and cached access to plans and grids (host-only)."""

from __future__ import annotations

import functools

from longhot_mjx.scenes.apartments import ApartmentGenerator, TinyGenerator
from longhot_mjx.scenes.floorplan import FloorPlan
from longhot_mjx.scenes.occupancy import OccupancyGrid

#: split -> (scene family, seeds). Standard seeds are disjoint ranges; large scenes are a family of their own.
SPLITS: dict[str, tuple[str, tuple[int, ...]]] = {
    "train": ("standard", tuple(range(0, 61))),
    "val": ("standard", tuple(range(1000, 1014))),
    "test": ("standard", tuple(range(2000, 2015))),
    "large": ("large", tuple(range(0, 26))),
}


def scene_seeds(split: str) -> tuple[str, tuple[int, ...]]:
    """Family and seeds of `split` (one of `SPLITS`)."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; known: {sorted(SPLITS)}")
    return SPLITS[split]


def scene_id(family: str, seed: int) -> str:
    """The id ``"{family}-{seed:05d}"`` used in episode files."""
    return f"{family}-{int(seed):05d}"


def parse_scene_id(sid: str) -> tuple[str, int]:
    """Inverse of `scene_id`; raises ValueError on a malformed id."""
    family, sep, seed = sid.rpartition("-")
    if not sep or not family or not seed.isdigit():
        raise ValueError(f"malformed scene id {sid!r} (expected 'family-00042')")
    return family, int(seed)


@functools.lru_cache(maxsize=128)
def load_plan(family: str, seed: int) -> FloorPlan:
    """The plan of (family, seed), generated once per process."""
    if family == "tiny":
        return TinyGenerator()(seed)
    return ApartmentGenerator(family)(seed)


@functools.lru_cache(maxsize=128)
def load_grid(family: str, seed: int, cell_size: float = 0.1) -> OccupancyGrid:
    """The occupancy grid of (family, seed), built once per process."""
    return OccupancyGrid.from_plan(load_plan(family, seed), cell_size=cell_size)
