"""Procedural apartments, occupancy and geodesics, Long-HOT episodes and the MJCF template."""

from longhot_mjx.scenes.apartments import ApartmentConfig, ApartmentGenerator, TinyGenerator
from longhot_mjx.scenes.floorplan import GENERATOR_VERSION, FloorPlan, Generator
from longhot_mjx.scenes.occupancy import OccupancyGrid
from longhot_mjx.scenes.splits import SPLITS, load_grid, load_plan, scene_seeds

__all__ = [
    "GENERATOR_VERSION",
    "SPLITS",
    "ApartmentConfig",
    "ApartmentGenerator",
    "FloorPlan",
    "Generator",
    "OccupancyGrid",
    "TinyGenerator",
    "load_grid",
    "load_plan",
    "scene_seeds",
]
