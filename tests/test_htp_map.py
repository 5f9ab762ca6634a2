"""HTP's explored map: hand-computed cells of synthetic depth, rendered views of the tiny flat against the
ground truth, evidence that heals, frames, inflation, bad input and the update's speed."""

from __future__ import annotations

import math
import time

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from longhot_mjx.agents.htp import mapping
from longhot_mjx.agents.htp.mapping import FREE, OCCUPIED, UNKNOWN, ExploredMap, MapConfig, MapWindow
from longhot_mjx.env.observations import odometry as env_odometry
from longhot_mjx.render import raycast
from longhot_mjx.scenes.apartments import TinyGenerator
from longhot_mjx.scenes.camera import CAMERA_HEIGHT, CEILING_HEIGHT, CameraConfig
from longhot_mjx.scenes.floorplan import AGENT_RADIUS
from longhot_mjx.scenes.occupancy import OccupancyGrid, box_distances

CELL = 0.1
#: The start sits at the centre of the middle cell of the default grid.
C = MapConfig().cells_per_side // 2


def synthetic_depth(h: int, w: int, wall: float | None) -> np.ndarray:
    """Planar depth of a floor, a ceiling and (optionally) a wall facing the camera at planar `wall` m."""
    _, v = raycast.pixel_slopes(CameraConfig(h, w))
    v = v.astype(np.float64)[:, None]
    with np.errstate(divide="ignore"):
        floor = np.where(v < 0, -CAMERA_HEIGHT / v, np.inf)
        ceiling = np.where(v > 0, (CEILING_HEIGHT - CAMERA_HEIGHT) / v, np.inf)
    d = np.minimum(floor, ceiling) * np.ones((1, w))
    if wall is not None:
        d = np.minimum(d, wall)
    return np.minimum(d, 5.0).astype(np.float32)


def cells_of(state: np.ndarray, value: int) -> set[tuple[int, int]]:
    return {(int(a), int(b)) for a, b in np.argwhere(state == value)}


def test_a_wall_ahead_gives_the_hand_computed_cells():
    m = ExploredMap()
    assert m.shape == (1281, 1281) and m.to_world(np.array([C, C])) == pytest.approx([0.0, 0.0])
    m.update(synthetic_depth(64, 64, 2.0), [0.0, 0.0, 0.0])
    # The wall x = 2.0 is seen for |y| <= 2.0 * (1 - 1/64) = 1.97 m: cells iy = C-20 .. C+20 of column C+20.
    assert cells_of(m.state, OCCUPIED) == {(C + dy, C + 20) for dy in range(-20, 21)}
    xy = m.to_world(np.argwhere(m.state != UNKNOWN))
    assert xy[:, 0].max() == pytest.approx(2.0) and xy[:, 0].min() >= -0.15
    # Every cell wholly inside the view wedge (|y| < x) short of the wall is free; nothing behind it is known.
    for ix in range(3, 19):
        for iy in range(-ix + 2, ix - 1):
            assert m.state[C + iy, C + ix] == FREE, (ix, iy)
    assert (m.state[:, C + 21 :] == UNKNOWN).all()
    assert m.state[C, C] == FREE  # the agent's own cell
    assert m.observed_bounds == (C - 20, C + 21, C - 1, C + 21)


def test_yaw_turns_the_projection_counter_clockwise():
    m = ExploredMap()
    m.update(synthetic_depth(64, 64, 2.0), [0.3, -0.4, math.pi / 2])  # facing +y
    occ = m.to_world(np.argwhere(m.state == OCCUPIED))
    assert occ[:, 1] == pytest.approx(np.full(len(occ), 1.6))
    assert occ[:, 0].min() == pytest.approx(0.3 - 2.0) and occ[:, 0].max() == pytest.approx(0.3 + 2.0)


def test_nothing_in_range_is_free_up_to_max_depth():
    m = ExploredMap()
    m.update(synthetic_depth(128, 128, None), [0.0, 0.0, 0.0])
    assert not (m.state == OCCUPIED).any()
    free = m.to_world(np.argwhere(m.state == FREE))
    # Samples every 0.07 m from 0.035 m: the last, 4.935 m ahead, lies in the cell centred 4.9 m ahead.
    assert free[:, 0].max() == pytest.approx(4.9)
    assert m.state_at(np.array([4.9, 0.0])) == FREE and m.state_at(np.array([5.0, 0.0])) == UNKNOWN
    # The whole view wedge out to 4.85 m is free (cells wholly inside it).
    for ix in range(3, 49):
        assert (m.state[C - ix + 2 : C + ix - 1, C + ix] == FREE).all(), ix


def test_frames_match_the_env_odometry():
    rng = np.random.default_rng(0)
    for _ in range(5):
        start = np.array([*rng.uniform(-20, 20, 2), rng.uniform(-np.pi, np.pi)])
        pose = np.array([*rng.uniform(-20, 20, 2), rng.uniform(-np.pi, np.pi)])
        odo = np.asarray(env_odometry(jnp.asarray(pose, jnp.float32), jnp.asarray(start, jnp.float32)))
        np.testing.assert_allclose(mapping.world_to_map(pose[:2], start), odo[:2], atol=1e-4)
        np.testing.assert_allclose(mapping.map_to_world(odo[:2], start), pose[:2], atol=1e-4)


def test_inflation_blocks_what_the_ground_truth_grid_blocks():
    one = np.zeros((9, 9), bool)
    one[4, 4] = True
    # Centres within 0.2 + 0.05 m of the occupied centre: offsets with hypot <= 2.5 cells.
    assert mapping.inflate(one, CELL, AGENT_RADIUS).sum() == 21
    # A wall occupying the cell column x in [1.0, 1.1): the same cells as OccupancyGrid's exact test.
    state = np.full((5, 30), FREE)
    state[:, 10] = OCCUPIED
    win = MapWindow.from_state(state, CELL)
    xs = (np.arange(30) + 0.5) * CELL
    truth = (
        box_distances(np.stack([xs, np.full(30, 0.25)], -1), np.array([[1.0, -5.0, 1.1, 5.0]])) > AGENT_RADIUS
    )
    np.testing.assert_array_equal(win.traversable[2], truth)


def test_window_is_a_consistent_crop():
    m = ExploredMap()
    m.update(synthetic_depth(64, 64, 2.0), [1.0, 1.0, 0.5])
    win = m.window(margin=0.5)
    assert win is m.window(margin=0.5)  # cached until the map changes
    cells = np.argwhere(win.state != UNKNOWN)
    np.testing.assert_array_equal(win.state[cells[:, 0], cells[:, 1]], m.state[tuple(win.to_global(cells).T)])
    np.testing.assert_allclose(win.to_world(cells), m.to_world(win.to_global(cells)))
    np.testing.assert_array_equal(win.to_cell(win.to_world(cells)), cells)
    assert (win.state[:5] == UNKNOWN).all() and (win.state[:, -5:] == UNKNOWN).all()  # 0.5 m margins
    m.mark_obstacle(np.array([[1.5, 1.0]]))
    assert m.window(margin=0.5) is not win and m.state_at(np.array([1.5, 1.0])) == OCCUPIED


def test_felt_obstacles_stay_whatever_the_depth_shows():
    m = ExploredMap()
    m.mark_obstacle(np.array([[1.0, 0.0], [1.0, 0.1]]))
    for _ in range(20):
        m.update(synthetic_depth(64, 64, None), [0.0, 0.0, 0.0])  # sees the floor through them
    assert m.state_at(np.array([[1.0, 0.0], [1.0, 0.1]])).tolist() == [OCCUPIED, OCCUPIED]
    assert m.state_at(np.array([1.0, 0.2])) == FREE
    m.reset()
    assert (m.state == UNKNOWN).all() and m.observed_bounds is None


def test_bad_input_is_rejected():
    m = ExploredMap()
    good = synthetic_depth(8, 8, 2.0)
    with pytest.raises(ValueError, match="depth must have shape"):
        m.update(good[0], [0, 0, 0])
    with pytest.raises(ValueError, match="finite and non-negative"):
        m.update(np.where(good > 1.9, np.nan, good), [0, 0, 0])
    with pytest.raises(ValueError, match="finite and non-negative"):
        m.update(-good, [0, 0, 0])
    with pytest.raises(ValueError, match="odometry must be"):
        m.update(good, [0, 0])
    with pytest.raises(ValueError, match="cell_size"):
        MapConfig(cell_size=0.2)
    with pytest.raises(ValueError, match="obstacle_heights"):
        MapConfig(obstacle_heights=(0.1, 3.0))
    with pytest.raises(ValueError, match="state values"):
        MapWindow.from_state(np.full((3, 3), 7))
    m.update(good[..., None], [0, 0, 0])  # (H, W, 1) as the env gives it
    assert (m.state == OCCUPIED).any()


# ------------------------------------------------------------------------------------ rendered views
PLAN = TinyGenerator()(0)
START = np.array([1.5, 2.0, 0.4])  # a start yaw that is not 0 exercises the odometry frame


@pytest.fixture(scope="module")
def render():
    scene = raycast.scene_from_plan(PLAN, 8)
    fns = {}

    def depth(pose, res=64, cylinders=None):
        if res not in fns:
            cfg = CameraConfig(res, res)
            fns[res] = jax.jit(lambda sc, p: raycast.render(sc, p, cfg)[1])
        sc = scene
        if cylinders is not None:
            xy = np.zeros((raycast.NUM_CYLINDERS, 2), np.float32)
            vis = np.zeros(raycast.NUM_CYLINDERS, bool)
            xy[0], vis[0] = cylinders, True
            sc = scene.with_cylinders(xy, vis)
        return np.asarray(fns[res](sc, jnp.asarray(pose, jnp.float32)))

    return depth


def odometry_of(pose: np.ndarray) -> np.ndarray:
    return np.r_[mapping.world_to_map(pose[:2], START), pose[2] - START[2]]


def spin_map(render, spots, res=64) -> ExploredMap:
    """The map after a full turn (12 x 30 degrees) at each world spot, starting at START's yaw."""
    m = ExploredMap()
    for x, y in spots:
        for k in range(12):
            pose = np.array([x, y, START[2] + k * math.pi / 6])
            m.update(render(pose, res), odometry_of(pose))
    return m


def test_rendered_views_of_the_tiny_flat_match_the_ground_truth(render):
    m = spin_map(render, [(1.5, 2.0), (3.0, 3.1), (5.0, 3.0)])
    boxes = PLAN.obstacle_boxes

    occ = mapping.map_to_world(m.to_world(np.argwhere(m.state == OCCUPIED)), START)
    assert len(occ) > 300
    # Every occupied cell touches a wall or the table: its centre is within half a cell diagonal.
    assert box_distances(occ, boxes).max() <= CELL * math.sqrt(0.5) + 1e-3

    free = mapping.map_to_world(m.to_world(np.argwhere(m.state == FREE)), START)
    assert len(free) > 3000
    assert box_distances(free, boxes).min() > 0  # no free cell centre inside a wall or the table
    assert ((free > 0) & (free < [PLAN.width, PLAN.depth])).all()  # nor outside the flat

    # The faces of room 1 (all within 5 m of the first spot) are found: an occupied cell within one cell.
    faces = [((0.05, y), None) for y in np.arange(0.2, 5.8, 0.1)]
    faces += [((x, 0.05), None) for x in np.arange(0.2, 3.9, 0.1)]
    faces += [((x, 5.95), None) for x in np.arange(0.2, 3.9, 0.1)]
    faces += [((3.95, y), None) for y in [*np.arange(0.2, 2.5, 0.1), *np.arange(3.8, 5.8, 0.1)]]
    pts = mapping.world_to_map(np.array([p for p, _ in faces]), START)
    near = m.to_cell(pts)[:, None, :] + np.array([(a, b) for a in (-1, 0, 1) for b in (-1, 0, 1)])
    found = (m.state[near[..., 0], near[..., 1]] == OCCUPIED).any(axis=1)
    assert found.mean() >= 0.98, f"{(~found).sum()} of {len(found)} wall face points not mapped"

    # Traversable cells keep the agent clear of true obstacles; most truly navigable seen cells are found.
    win = m.window()
    trav = mapping.map_to_world(win.to_world(np.argwhere(win.traversable)), START)
    clearance = box_distances(trav, boxes)
    assert clearance.min() > AGENT_RADIUS - 0.03
    grid = OccupancyGrid.from_plan(PLAN, CELL)
    room1 = grid.to_world(np.argwhere(grid.navigable))
    room1 = room1[room1[:, 0] < 3.9]
    ok = win.contains(win.to_cell(mapping.world_to_map(room1, START)))
    cells = win.to_cell(mapping.world_to_map(room1, START))[ok]
    assert ok.all() and win.traversable[cells[:, 0], cells[:, 1]].mean() >= 0.9


def test_the_host_renderer_gives_the_same_map(render):
    from longhot_mjx.render.host import HostRenderer
    from longhot_mjx.scenes import mjcf

    slots = mjcf.slots_for("tiny")
    model = mjcf.build_model(slots)
    mjcf.apply_layout(model, PLAN, slots)
    maps = [ExploredMap(), ExploredMap()]
    with HostRenderer(model, CameraConfig(64, 64)) as host:
        for x, y in [(1.5, 2.0), (5.0, 3.0)]:
            for k in range(12):
                pose = np.array([x, y, START[2] + k * math.pi / 6])
                maps[0].update(host.render_pose(*pose)[1], odometry_of(pose))
                maps[1].update(render(pose), odometry_of(pose))
    assert (maps[0].state != UNKNOWN).sum() > 3000
    assert (maps[0].state != maps[1].state).sum() <= 5


def test_the_floor_behind_low_furniture_is_seen_densely():
    # A box 0.4 m high from 1.0 to 1.5 m ahead, 6 m wide: rays over its far top edge meet the floor from
    # 1.5 * 0.88 / 0.48 = 2.75 m on; between 1.5 and 2.75 m the floor is hidden.
    rgb, cls = raycast.cylinder_style()
    scene = raycast.RenderScene(
        box_min=jnp.asarray([[1.0, -3.0, 0.0]], jnp.float32),
        box_max=jnp.asarray([[1.5, 3.0, 0.4]], jnp.float32),
        box_rgb=jnp.full((1, 3), 0.5, jnp.float32),
        box_class=jnp.zeros(1, jnp.int32),
        box_valid=jnp.ones(1, bool),
        cyl_xy=jnp.zeros((raycast.NUM_CYLINDERS, 2), jnp.float32),
        cyl_rgb=jnp.asarray(rgb),
        cyl_class=jnp.asarray(cls),
        cyl_visible=jnp.zeros(raycast.NUM_CYLINDERS, bool),
    )
    depth = jax.jit(lambda sc: raycast.render(sc, jnp.zeros(3), CameraConfig(64, 64))[1])(scene)
    m = ExploredMap()
    m.update(np.asarray(depth), [0.0, 0.0, 0.0])
    ahead = lambda x0, x1: m.state[C - 5 : C + 6, C + x0 : C + x1 + 1]  # noqa: E731  |y| <= 0.5 m
    assert (ahead(6, 9) == FREE).all()  # in front of the box
    assert (ahead(10, 10) == OCCUPIED).all()  # its near face
    assert (ahead(16, 26) == UNKNOWN).all()  # hidden behind it
    assert (ahead(29, 48) == FREE).all()  # the floor seen over it, every cell


def test_a_removed_object_clears_and_walls_stay(render):
    spot = np.array([1.5, 2.0])
    obj = np.array([2.8, 2.0])  # a cylinder 1.3 m ahead of the start
    m = ExploredMap()
    pose = np.array([*spot, 0.0])
    for _ in range(12):
        m.update(render(pose, 64, cylinders=obj), odometry_of(pose))
    obj_map = mapping.world_to_map(obj - [0.15, 0.0], START)  # the cylinder's near face
    assert m.state_at(obj_map) == OCCUPIED
    wall = mapping.world_to_map(np.array([3.95, 1.0]), START)
    assert m.state_at(wall) == OCCUPIED
    cleared = None
    for k in range(1, 13):
        m.update(render(pose, 64), odometry_of(pose))
        if cleared is None and m.state_at(obj_map) == FREE:
            cleared = k
    assert cleared is not None and cleared <= 9  # evidence capped at 9, one off per free view
    assert m.state_at(wall) == OCCUPIED


@pytest.mark.parametrize("cell_size", [0.1, 0.05])
def test_update_speed(render, cell_size, capsys):
    poses = [
        np.array([x, y, START[2] + k * math.pi / 6]) for x, y in [(1.5, 2.0), (5.0, 3.0)] for k in range(12)
    ]
    report = []
    for res in (64, 128):
        frames = [(render(p, res), odometry_of(p)) for p in poses]
        m = ExploredMap(MapConfig(cell_size=cell_size))
        times = []
        for _ in range(3):
            for depth, odo in frames:
                t0 = time.perf_counter()
                m.update(depth, odo)
                times.append(time.perf_counter() - t0)
        best, median = 1e3 * float(np.min(times)), 1e3 * float(np.median(times))
        report.append(f"{res}x{res}: {best:.2f} ms (median {median:.2f})")
        # The fastest of 72 updates: a test worker beside this one (a jit compile on every core) slows
        # most of them several times over, but seldom all. Aim < 2 ms; the slack is for a shared CPU.
        assert best < 4.0, report
    with capsys.disabled():
        print(f"\nExploredMap.update fastest, cell {cell_size} m: " + ", ".join(report))


@pytest.mark.parametrize("diagonal", [False, True])
def test_label_components_partitions_like_scipy(diagonal):
    """Same components as scipy.ndimage.label (cross or 3 x 3 structure) on random masks, 0 off the mask."""
    import scipy.ndimage as ndi

    rng = np.random.default_rng(7)
    structure = np.ones((3, 3), bool) if diagonal else None
    counts = []
    for density in (0.3, 0.5, 0.6, 0.8):
        mask = rng.random((37, 53)) < density
        ours = mapping.label_components(mask, diagonal=diagonal)
        ref, n = ndi.label(mask, structure=structure)
        assert ours.dtype == np.int32 and ((ours > 0) == mask).all()
        pairs = set(zip(ref[mask].tolist(), ours[mask].tolist(), strict=True))
        # A bijection between the two labellings: n components in each, each matched once.
        assert len(pairs) == n == len({a for a, _ in pairs}) == len({b for _, b in pairs})
        counts.append(n)
    assert max(counts) > 10  # masks of many components were tried
