"""Occupancy grids and geodesic fields: hand-computed cases, a second method, clearance and cell maths."""

from __future__ import annotations

import numpy as np
import pytest

from longhot_mjx.scenes.apartments import TinyGenerator
from longhot_mjx.scenes.floorplan import AGENT_RADIUS, GENERATOR_VERSION, FloorPlan
from longhot_mjx.scenes.occupancy import OccupancyGrid, box_distances
from longhot_mjx.scenes.splits import load_grid, load_plan

CELL = 0.1
T = 0.05  # half the wall thickness
R = AGENT_RADIUS


def hand_plan(width: float, depth: float, walls: list, furniture: list | None = None) -> FloorPlan:
    """A FloorPlan from hand-written wall boxes (rooms and doors are not used by the grid)."""
    return FloorPlan(
        scene_id="hand-00000",
        family="hand",
        seed=0,
        generator_version=GENERATOR_VERSION,
        width=width,
        depth=depth,
        walls=np.asarray(walls, np.float64),
        furniture=np.asarray(furniture or [], np.float64).reshape(-1, 5),
        rooms=np.asarray([[0.0, 0.0, width, depth]]),
        doors=np.zeros((0, 4)),
    )


def shell(width: float, depth: float) -> list[list[float]]:
    """The four outer walls, 0.1 m thick, centred on the apartment's edges."""
    return [
        [-T, -T, width + T, T],
        [-T, depth - T, width + T, depth + T],
        [-T, -T, T, depth + T],
        [width - T, -T, width + T, depth + T],
    ]


def taut_length(a, b, corners, r: float = R) -> float:
    """Shortest path from `a` to `b` that turns left around discs of radius `r` at `corners`, in order.

    The path is a taut string: the tangent from `a` to the first disc, arcs on the discs joined by their
    common outer tangents (parallel to the centre lines, as the radii are equal), and the tangent to `b`.
    """
    a, b = np.asarray(a, float), np.asarray(b, float)
    cs = [np.asarray(c, float) for c in corners]

    def heading(v: np.ndarray) -> float:
        return float(np.arctan2(v[1], v[0]))

    d0, dn = np.linalg.norm(cs[0] - a), np.linalg.norm(b - cs[-1])
    headings = [heading(cs[0] - a) - np.arcsin(r / d0)]
    length = np.sqrt(d0**2 - r**2) + np.sqrt(dn**2 - r**2)
    for c0, c1 in zip(cs, cs[1:], strict=False):
        headings.append(heading(c1 - c0))
        length += np.linalg.norm(c1 - c0)
    headings.append(heading(b - cs[-1]) + np.arcsin(r / dn))
    turns = np.mod(np.diff(headings), 2 * np.pi)
    assert np.all((turns > 0) & (turns < np.pi)), "the path does not wrap the corners to its left"
    return float(length + r * turns.sum())


def field_at(grid: OccupancyGrid, field: np.ndarray, xy) -> float:
    return float(grid.lookup(field, np.asarray(xy, float)))


# -- hand-computed geodesics ---------------------------------------------------------------------


def test_straight_line_in_an_empty_room():
    grid = OccupancyGrid.from_plan(hand_plan(8.0, 6.0, shell(8.0, 6.0)), cell_size=CELL)
    for src in ([1.05, 1.05], [3.33, 2.71]):  # a cell centre and an arbitrary point
        field = grid.geodesic_field(np.array(src))
        cells = grid.navigable_cells()
        euclid = np.linalg.norm(grid.to_world(cells) - np.array(src), axis=1)
        err = np.abs(field[cells[:, 0], cells[:, 1]] - euclid)
        assert err.max() <= CELL, err.max()
        assert np.isfinite(field[grid.navigable]).all() and np.isinf(field[~grid.navigable]).all()


# The grid samples the inflated obstacles at cell centres, so the navigable cells hold every point that clears
# the boxes by more than R + half a cell diagonal, and no point that clears them by R or less. The geodesic on
# those cells therefore lies between the true one for radius R and the true one for radius R + H, and the
# fast-marching solution must be within one cell of that bracket. (Against the radius-R truth alone, paths
# that bend around corners measure 0.08-0.17 m long at 0.1 m cells: about half from this sampling.)
H = CELL / np.sqrt(2)


def assert_within_bracket(grid: OccupancyGrid, a, b, corners) -> None:
    """FMM distance a -> b within one cell of the taut-string bracket [truth(R), truth(R + H)]."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    lo, hi = taut_length(a, b, corners, R), taut_length(a, b, corners, R + H)
    assert lo - np.linalg.norm(b - a) > 0.5  # the bend really matters
    for src, dst in ((a, b), (b, a)):
        d = field_at(grid, grid.geodesic_field(src), dst)
        assert lo - CELL <= d <= hi + CELL, (tuple(src), tuple(dst), d, lo, hi)


def l_corridor() -> OccupancyGrid:
    """An L of 1 m wide corridors (wall centre lines): east along y in [0, 1], north along x in [5, 6]."""
    walls = [
        [-T, -T, 6 + T, T],  # south
        [6 - T, -T, 6 + T, 6 + T],  # east
        [5 - T, 6 - T, 6 + T, 6 + T],  # north end
        [-T, -T, T, 1 + T],  # west end
        [-T, 1 - T, 5 + T, 1 + T],  # inner wall of the east-west leg
        [5 - T, 1 - T, 5 + T, 6 + T],  # inner wall of the north-south leg
    ]
    # The inside of the L's bend is solid.
    return OccupancyGrid.from_plan(hand_plan(6.0, 6.0, walls, [[0.0, 1.0, 5.0, 6.0, 1.0]]), cell_size=CELL)


def test_l_shaped_corridor():
    grid = l_corridor()
    assert grid.num_components() == 1
    # Free centres: y in (0.25, 0.75) in the first leg, x in (5.25, 5.75) in the second. The shortest path
    # turns left around the inner corner of the walls.
    a, b = np.array([1.05, 0.45]), np.array([5.45, 5.05])
    assert_within_bracket(grid, a, b, [(5 + T, 1 - T)])
    # Along the first leg, before the bend, the distance is straight-line.
    field = grid.geodesic_field(a)
    for p in ([4.05, 0.55], [2.55, 0.35], [4.85, 0.65]):
        assert abs(field_at(grid, field, p) - np.linalg.norm(np.array(p) - a)) <= CELL


def doorway_room() -> OccupancyGrid:
    """A 10 m x 6 m room split by a wall at x = 5 with one 1.2 m doorway, y in [2.5, 3.7]."""
    walls = shell(10.0, 6.0) + [[5 - T, 0.0, 5 + T, 2.5], [5 - T, 3.7, 5 + T, 6.0]]
    return OccupancyGrid.from_plan(hand_plan(10.0, 6.0, walls), cell_size=CELL)


@pytest.mark.parametrize(("a", "b"), [((2.05, 5.05), (8.05, 4.55)), ((1.05, 5.45), (6.05, 5.35))])
def test_wall_with_one_doorway(a, b):
    grid = doorway_room()
    assert grid.num_components() == 1
    # Both points lie north of the doorway, west and east of the wall: going east, the path dips under the
    # upper jamb, turning left around its two lower corners.
    assert_within_bracket(grid, a, b, [(5 - T, 3.7), (5 + T, 3.7)])


def test_straight_through_the_doorway():
    grid = doorway_room()
    a, b = np.array([2.05, 1.05]), np.array([8.05, 5.05])
    # The segment clears every jamb corner by more than the agent radius, so the path is straight.
    d = b - a
    for c in [(5 - T, 2.5), (5 + T, 2.5), (5 - T, 3.7), (5 + T, 3.7)]:
        v = np.array(c) - a
        assert abs(d[0] * v[1] - d[1] * v[0]) / np.linalg.norm(d) > R + CELL
    field = grid.geodesic_field(a)
    assert abs(field_at(grid, field, b) - np.linalg.norm(d)) <= CELL


def test_closed_doorway_disconnects():
    walls = shell(10.0, 6.0) + [[5 - T, 0.0, 5 + T, 6.0]]
    grid = OccupancyGrid.from_plan(hand_plan(10.0, 6.0, walls), cell_size=CELL)
    assert grid.num_components() == 2
    field = grid.geodesic_field(np.array([2.05, 3.05]))
    assert np.isinf(field_at(grid, field, [8.05, 3.05]))
    assert np.isfinite(field_at(grid, field, [4.05, 5.05]))


# -- against a second method ---------------------------------------------------------------------


@pytest.mark.parametrize(("family", "seed"), [("tiny", 0), ("standard", 0), ("standard", 2003), ("large", 4)])
def test_fmm_agrees_with_dijkstra(family, seed):
    grid = load_grid(family, seed)
    cells = grid.navigable_cells()
    rng = np.random.default_rng(seed)
    for cell in cells[rng.choice(len(cells), size=2, replace=False)]:
        src = grid.to_world(cell)
        fmm = grid.geodesic_field(src).astype(np.float64)
        dij = grid.dijkstra_field(src).astype(np.float64)
        reach = np.isfinite(fmm)
        np.testing.assert_array_equal(reach, np.isfinite(dij))
        assert reach.sum() == grid.navigable.sum()  # one component: every navigable cell is reached
        # Dijkstra follows cell centres exactly where the way is axis-aligned or diagonal, while the FMM's
        # first-order updates where the front wraps a corner run long: 0.015 m typically, 0.14 m at worst
        # over 100 sources in 25 scenes. Two cells of slack.
        assert np.all(fmm[reach] <= dij[reach] + 2 * CELL)
        # The 8-connected graph's paths are at most ~8% longer (octile metric) than true geodesics.
        assert np.all(dij[reach] <= 1.09 * fmm[reach] + CELL)
        # And FMM is genuinely the shorter on long paths (the comparison is not vacuous).
        far = reach & (dij > 5.0)
        assert far.sum() > 100
        assert np.mean(fmm[far] < dij[far]) > 0.5


def test_geodesic_is_symmetric_and_deterministic():
    grid = load_grid("standard", 0)
    cells = grid.navigable_cells()
    rng = np.random.default_rng(1)
    a, b = grid.to_world(cells[rng.choice(len(cells), size=2, replace=False)])
    fa, fb = grid.geodesic_field(a), grid.geodesic_field(b)
    assert abs(field_at(grid, fa, b) - field_at(grid, fb, a)) <= CELL
    np.testing.assert_array_equal(fa, grid.geodesic_field(a))
    assert fa.dtype == np.float32 and fa.shape == grid.shape
    assert field_at(grid, fa, a) <= CELL / 2 * np.sqrt(2)


# -- the grid itself ------------------------------------------------------------------------------


@pytest.mark.parametrize(("family", "seed"), [("tiny", 0), ("standard", 5), ("large", 1)])
def test_navigable_cells_keep_clearance(family, seed):
    plan, grid = load_plan(family, seed), load_grid(family, seed)
    boxes = plan.obstacle_boxes
    pts = grid.to_world(np.argwhere(np.ones(grid.shape, bool))).reshape(*grid.shape, 2)
    # Distance to each box via the nearest point of the box (clamping), not the code's own formula.
    dist = np.full(grid.shape, np.inf)
    for box in boxes:
        nearest = np.clip(pts, box[:2], box[2:])
        dist = np.minimum(dist, np.linalg.norm(pts - nearest, axis=-1))
    inside = (pts[..., 0] > 0) & (pts[..., 0] < plan.width) & (pts[..., 1] > 0) & (pts[..., 1] < plan.depth)
    assert np.all(dist[grid.navigable] > AGENT_RADIUS)
    # And nothing is inflated more than needed: every other cell inside is within the radius of a box.
    assert np.all(dist[inside & ~grid.navigable] <= AGENT_RADIUS + 1e-9)
    assert not grid.navigable[~inside].any()
    np.testing.assert_allclose(grid.clearance, dist, atol=1e-5)


def test_grid_covers_the_plan():
    plan, grid = load_plan("standard", 0), load_grid("standard", 0)
    h, w = grid.shape
    assert grid.origin[0] < 0 and grid.origin[1] < 0
    assert grid.origin[0] + w * CELL >= plan.width and grid.origin[1] + h * CELL >= plan.depth
    assert grid.navigable.dtype == bool and grid.labels.shape == grid.shape


def test_cell_world_round_trip():
    grid = load_grid("standard", 0)
    cells = np.argwhere(np.ones(grid.shape, bool))
    np.testing.assert_array_equal(grid.to_cell(grid.to_world(cells)), cells)
    rng = np.random.default_rng(0)
    h, w = grid.shape
    pts = grid.origin + rng.uniform(0, 1, (1000, 2)) * np.array([w, h]) * CELL
    back = grid.to_world(grid.to_cell(pts))
    assert np.all(np.abs(back - pts) <= CELL / 2 + 1e-9)
    # Points off the grid are clipped to its border cells.
    far = grid.to_cell(np.array([[-100.0, -100.0], [1e3, 1e3]]))
    np.testing.assert_array_equal(far, [[0, 0], [h - 1, w - 1]])


def test_non_navigable_source_raises():
    plan = TinyGenerator()(0)
    grid = OccupancyGrid.from_plan(plan)
    wall_centre = (plan.walls[4, :2] + plan.walls[4, 2:]) / 2
    table_centre = (plan.furniture[0, :2] + plan.furniture[0, 2:4]) / 2
    near_wall = np.array([4.0 + T + R / 2, 1.0])  # free space, but closer than the radius to the wall
    for src in (wall_centre, table_centre, near_wall, np.array([-3.0, -3.0])):
        with pytest.raises(ValueError, match="not on a navigable cell"):
            grid.geodesic_field(src)
        with pytest.raises(ValueError, match="not on a navigable cell"):
            grid.dijkstra_field(src)


def test_max_distance_cuts_off():
    grid = load_grid("standard", 0)
    cells = grid.navigable_cells()
    src = grid.to_world(cells[len(cells) // 2])
    full = grid.geodesic_field(src)
    cut = grid.geodesic_field(src, max_distance=3.0)
    assert np.all(cut[np.isfinite(cut)] <= 3.0)
    assert np.all(np.isinf(cut[full > 3.0]))
    # The march stops at the band (skfmm's narrow band), and the values inside it are the same bits.
    near = full <= 3.0
    assert near.sum() > 100
    np.testing.assert_array_equal(cut[near], full[near])


def test_box_distances():
    boxes = np.array([[0.0, 0.0, 1.0, 1.0], [3.0, 0.0, 4.0, 1.0]])
    pts = np.array([[0.5, 0.5], [2.0, 0.5], [-3.0, 5.0], [1.5, 1.5]])
    np.testing.assert_allclose(box_distances(pts, boxes), [0.0, 1.0, 5.0, np.sqrt(0.5)])
    assert np.isinf(box_distances(pts, np.zeros((0, 4)))).all()
