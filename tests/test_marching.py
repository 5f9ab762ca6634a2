"""Fast-marching fields of scenes: their error against the exact geodesics, and their domain."""

from __future__ import annotations

import numpy as np
import pytest

from longhot_mjx.scenes.floorplan import FloorPlan
from longhot_mjx.scenes.geodesics import VisibilityGraph, scene_graph
from longhot_mjx.scenes.marching import marching_domain, marching_field
from longhot_mjx.scenes.occupancy import OccupancyGrid
from longhot_mjx.scenes.splits import load_grid


def _ratios(family: str, seed: int, field_of) -> np.ndarray:
    """field / exact over 4 sources x 300 navigable cell centres (pairs more than 0.5 m apart)."""
    g, grid = scene_graph(family, seed), load_grid(family, seed)
    cells = grid.navigable_cells()
    pts = grid.to_world(cells[np.random.default_rng(seed).choice(len(cells), 300, replace=False)])
    seen = g.visible(pts)
    out = []
    for p in pts[:4]:
        d = g.source(p).to(pts, seen)
        far = d > 0.5
        out.append(grid.lookup(field_of(grid, p), pts)[far] / d[far])
    return np.concatenate(out)


@pytest.mark.parametrize("seed", [2001, 2004])
def test_field_error_against_exact_geodesics(seed):
    """The pools' fields: within 2.5 % of the exact distance at p99, 5 % at most, 1 % at the median.

    (Fast marching on the navigable cells alone, `OccupancyGrid.geodesic_field`, runs 5 % long at p99 on
    these scenes and fails these bounds.)
    """
    r = _ratios("standard", seed, marching_field)
    assert len(r) > 1000
    assert r.min() >= 0.98 and np.percentile(r, 99) <= 1.025 and r.max() <= 1.05
    assert abs(np.median(r) - 1.0) <= 0.01


def test_the_old_field_fails_those_bounds():
    r = _ratios("standard", 2001, lambda grid, p: grid.geodesic_field(p))
    assert np.percentile(r, 99) > 1.025


def _plan(walls: list[list[float]], width: float = 6.0, depth: float = 4.0) -> FloorPlan:
    return FloorPlan(
        scene_id="test-00000",
        family="test",
        seed=0,
        generator_version="2",
        width=width,
        depth=depth,
        walls=np.asarray(walls, float),
        furniture=np.zeros((0, 5)),
        rooms=np.zeros((0, 4)),
        doors=np.zeros((0, 4)),
    )


OUTER = [
    [-0.05, -0.05, 6.05, 0.05],
    [-0.05, 3.95, 6.05, 4.05],
    [-0.05, -0.05, 0.05, 4.05],
    [5.95, -0.05, 6.05, 4.05],
]


def test_a_slot_narrower_than_the_agent_stays_shut():
    """A 0.35 m slot in a wall (the agent needs 0.4 m): the wider marching domain must not pass it, whether
    it joins two rooms or would shorten the way to a real door."""
    slot = [[2.95, 0.0, 3.05, 1.0], [2.95, 1.35, 3.05, 4.0]]  # x = 3, slot at 1.0 < y < 1.35
    shut = OccupancyGrid.from_plan(_plan(OUTER + slot))
    assert shut.num_components() == 2
    src = np.array([1.05, 1.15])
    assert np.isinf(shut.lookup(marching_field(shut, src), np.array([4.95, 1.15])))
    # The same slot beside a 1 m door at the top: the way goes through the door.
    door = [[2.95, 0.0, 3.05, 1.0], [2.95, 1.35, 3.05, 2.8]]
    grid = OccupancyGrid.from_plan(_plan(OUTER + door))
    dst = np.array([4.95, 1.15])
    exact = VisibilityGraph.from_plan(_plan(OUTER + door)).distance(src, dst)
    assert exact > 5.0  # up, through the door at 2.8 < y < 3.95, and down
    assert grid.lookup(marching_field(grid, src), dst) >= 0.99 * exact
    # The domain adds only cells next to navigable ones, none in the middle of the slot.
    dom = marching_domain(grid)
    assert (
        np.all(dom[grid.navigable])
        and not dom[grid.to_cell(np.array([3.0, 1.175]))[0], grid.to_cell(np.array([3.0, 1.175]))[1]]
    )
