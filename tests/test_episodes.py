"""Long-HOT episodes: levels, constrained sampling (checked independently), determinism, G_ref, validation."""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from longhot_mjx.errors import ConfigError, EpisodeError
from longhot_mjx.scenes import episodes as E
from longhot_mjx.scenes.apartments import TinyGenerator
from longhot_mjx.scenes.geodesics import VisibilityGraph, arc_excess
from longhot_mjx.scenes.levels import TaskLevel, get_level, load_levels, parse_levels
from longhot_mjx.scenes.objects import K_MAX, OBJECT_RADIUS, TARGET_NAMES
from longhot_mjx.scenes.picture_paths import geodesic_path, reference_waypoints
from longhot_mjx.scenes.records import EPISODE_GENERATOR_VERSION, Episode, dataset_version
from longhot_mjx.scenes.reference import compute_reference, reach_route_length
from longhot_mjx.scenes.splits import SPLITS, load_grid, load_plan
from longhot_mjx.scenes.validation import validate_episode

#: sha256 of `json.dumps([ep.to_dict() ...], sort_keys=True)` of test/default/K=4/seed 0, episodes 0..2,
#: with scene GENERATOR_VERSION "2" and EPISODE_GENERATOR_VERSION "2". It guards against an accidental change
#: of the episodes. A deliberate change of the scenes (which bumps floorplan.GENERATOR_VERSION, recorded in
#: every dataset header) or of the sampler or of the reference routes (bump EPISODE_GENERATOR_VERSION)
#: re-pins it.
PINNED_DIGEST = "e623bee94262d403731a2dff96426e8b4613b2b0411d3b65f7ae44262c1983a3"
#: Dijkstra on the 8-connected grid overestimates a straight distance by up to 1/cos(22.5°) ≈ 8.24%.
OCTILE = 1.0824
#: Relative slack between the distances of two visibility graphs (32- and 64-gons): both are within
#: 1/cos(pi/32) - 1 = 0.48 % of the truth on the arcs, exact on the straight parts.
GRAPH_SLACK = 0.005


@functools.lru_cache(maxsize=4)
def _finer_graph(family: str, seed: int) -> VisibilityGraph:
    """A second visibility graph of a scene, on 64-gons: distances computed apart from the sampler's."""
    return VisibilityGraph.from_plan(load_plan(family, seed), sides=64)


def check_episode_independently(ep: Episode) -> None:
    """Every docs/task.md §2 constraint of `ep`, recomputed here without `validate_episode`.

    Distances come from a visibility graph on 64-gons (the sampler's uses 32-gons), so they differ from the
    sampler's by up to `GRAPH_SLACK`; bounds are checked to that slack, the greedy order up to it, and G_ref
    and G_ref^R against their recomputation on this graph.
    """
    lvl = get_level(ep.level)
    family, seeds = SPLITS[ep.split]
    assert ep.scene_family == family and ep.scene_seed in seeds
    assert ep.scene_id == f"{family}-{ep.scene_seed:05d}"
    k = ep.num_objects
    assert ep.targets.shape == (k, 2) and len(ep.target_colors) == k
    assert len(set(ep.target_colors)) == k and all(0 <= c < len(TARGET_NAMES) for c in ep.target_colors)
    assert sorted(ep.reference_order) == list(range(k))
    assert 0.0 <= ep.start_yaw < 2 * math.pi
    grid = load_grid(ep.scene_family, ep.scene_seed)
    pts = np.vstack([ep.start_position, ep.container, ep.targets, ep.goal])
    # Every position is the centre of a navigable cell (cell index computed here, not by the grid).
    ij = np.floor((pts - grid.origin) / grid.cell_size).astype(int)
    assert np.all(grid.navigable[ij[:, 1], ij[:, 0]])
    np.testing.assert_allclose(pts, grid.origin + (ij + 0.5) * grid.cell_size, atol=1e-6)
    g = _finer_graph(ep.scene_family, ep.scene_seed)
    d = np.array([g.source(p).to(pts) for p in pts])
    np.testing.assert_allclose(d, d.T, rtol=1e-9, atol=1e-9)
    slack = GRAPH_SLACK * d

    lo, hi = lvl.goal_range
    for i in range(k + 2):  # start, container, targets: within the goal range of the goal
        assert lo - slack[i, -1] <= d[i, -1] <= hi + slack[i, -1]
    t = d[2 : 2 + k, 2 : 2 + k]
    st_ = slack[2 : 2 + k, 2 : 2 + k]
    for i in range(k):
        others = [j for j in range(k) if j != i]
        assert all(t[i, j] >= lvl.obj_dist_min - st_[i, j] for j in others)
        if k > 1:
            assert min(t[i, j] - st_[i, j] for j in others) <= lvl.obj_dist_max
    # Planar clearances: no two cylinders overlap; the container and the start keep 1 m from the objects.
    objs = np.vstack([ep.goal, ep.targets])
    for i in range(len(objs)):
        for j in range(i + 1, len(objs)):
            assert np.hypot(*(objs[i] - objs[j])) > 2 * OBJECT_RADIUS
    assert np.min(np.hypot(*(objs - ep.container).T)) >= 1.0 - 1e-9
    assert np.min(np.hypot(*(np.vstack([objs, ep.container]) - ep.start_position).T)) >= 1.0 - 1e-9
    # G_ref along the stored order, which must be greedy: each target the nearest remaining one (up to the
    # two graphs' difference).
    prev, remaining, legs = 1, list(range(k)), [d[0, 1]]
    for j in ep.reference_order:
        cand = {r: d[prev, 2 + r] for r in remaining}
        assert cand[j] <= min(cand.values()) * (1 + 2 * GRAPH_SLACK), (j, cand)
        legs.append(cand[j])
        remaining.remove(j)
        prev = 2 + j
    legs.append(d[prev, -1])
    assert ep.g_ref == pytest.approx(sum(legs), rel=GRAPH_SLACK, abs=2e-3)
    centres = np.vstack([ep.container, ep.targets[list(ep.reference_order)], ep.goal])
    g_ref_r = reach_route_length(g, ep.start_position, centres, circle_points=96)
    assert ep.g_ref_r <= ep.g_ref + 1e-3
    assert ep.g_ref_r == pytest.approx(g_ref_r, rel=GRAPH_SLACK, abs=0.03)


# -- levels ------------------------------------------------------------------------------------------------


def test_packaged_levels_match_the_paper():
    levels = load_levels()
    assert list(levels) == ["default", "hard", "harder"]
    assert levels["default"] == TaskLevel("default", (2.0, 15.0), 2.0, 10.0)
    assert levels["hard"] == TaskLevel("hard", (5.0, 20.0), 5.0, 20.0)
    assert levels["harder"] == TaskLevel("harder", (5.0, 30.0), 5.0, 30.0)
    with pytest.raises(ConfigError, match="unknown task level 'easy'"):
        get_level("easy")


@pytest.mark.parametrize(
    "data, key",
    [
        ({"x": {"goal_range": [2, 15], "obj_dist_min": 2}}, "x.obj_dist_max"),
        ({"x": {"goal_range": [2, 15], "obj_dist_min": 2, "obj_dist_max": 3, "extra": 1}}, "x.extra"),
        ({"x": {"goal_range": [2], "obj_dist_min": 2, "obj_dist_max": 3}}, "x.goal_range"),
        ({"x": {"goal_range": [2, "a"], "obj_dist_min": 2, "obj_dist_max": 3}}, "x.goal_range[1]"),
        ({"x": {"goal_range": [2, 15], "obj_dist_min": True, "obj_dist_max": 3}}, "x.obj_dist_min"),
        ({"x": {"goal_range": [9, 3], "obj_dist_min": 2, "obj_dist_max": 3}}, "goal_range"),
        ({"x": {"goal_range": [2, 15], "obj_dist_min": 4, "obj_dist_max": 3}}, "obj_dist_min"),
        ({"x": [1, 2]}, "'x'"),
    ],
)
def test_bad_levels_name_the_key(data, key):
    with pytest.raises(ConfigError, match=key.replace("[", r"\[").replace("]", r"\]")):
        parse_levels(data, "levels.yaml")


def test_bad_levels_file(tmp_path):
    bad = tmp_path / "levels.yaml"
    bad.write_text("default: {goal_range: [2, 15], obj_dist_min: 2, obj_dist_max: [\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_levels(bad)
    with pytest.raises(ConfigError, match="cannot read"):
        load_levels(tmp_path / "missing.yaml")


# -- sampling ----------------------------------------------------------------------------------------------


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    level=st.sampled_from(["default", "hard", "harder"]),
    k=st.integers(1, K_MAX),
    seed=st.integers(0, 2**31 - 1),
    index=st.integers(0, 10**6),
)
# Version 1's near tie in G_ref's greedy order (on fast-marching fields, two candidates 4 mm apart).
@example(level="default", k=6, seed=761871, index=31840)
def test_sampled_episodes_satisfy_every_constraint(level, k, seed, index):
    ep = E.sample_episode("test", level, k, seed, index)
    assert ep.episode_id == f"test-{level}-k{k}-s{seed}-{index:06d}"
    check_episode_independently(ep)
    validate_episode(ep)


def test_default_k4_batch_satisfies_every_constraint():
    for ep in E.sample_episodes("test", "default", 4, 4, seed=7):
        check_episode_independently(ep)


def test_same_arguments_same_bytes_for_any_worker_count():
    a = E.sample_episodes("test", "default", 6, 3, seed=11, workers=1)
    b = E.sample_episodes("test", "default", 6, 3, seed=11, workers=2)
    ja = json.dumps([ep.to_dict() for ep in a], sort_keys=True)
    assert ja == json.dumps([ep.to_dict() for ep in b], sort_keys=True)
    # Any episode can be regenerated alone, and a different seed gives different episodes.
    assert E.sample_episode("test", "default", 3, 11, 4) == a[4]
    c = E.sample_episodes("test", "default", 6, 3, seed=12)
    assert all(x.to_dict() != y.to_dict() for x, y in zip(a, c, strict=True))


def test_pinned_digest():
    eps = E.sample_episodes("test", "default", 3, 4, seed=0)
    text = json.dumps([ep.to_dict() for ep in eps], sort_keys=True)
    assert hashlib.sha256(text.encode()).hexdigest() == PINNED_DIGEST, "episodes changed: see PINNED_DIGEST"


def test_progress_is_reported_for_every_episode():
    seen = []
    E.sample_episodes("test", "default", 5, 2, seed=3, progress=seen.append)
    assert sum(seen) == 5


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"split": "nope"}, "unknown split"),
        ({"level": "easy"}, "unknown task level"),
        ({"num_objects": 0}, "num_objects must be in 1..8"),
        ({"num_objects": 9}, "num_objects must be in 1..8"),
        ({"seed": -1}, "seed must be a non-negative"),
        ({"num_episodes": -2}, "num_episodes"),
        ({"workers": 0}, "workers"),
    ],
)
def test_bad_arguments(kwargs, match):
    args = {"split": "test", "level": "default", "num_episodes": 1, "num_objects": 4, "seed": 0, "workers": 1}
    args.update(kwargs)
    with pytest.raises(ConfigError, match=match):
        E.sample_episodes(**args)


def test_impossible_level_names_split_level_and_seed(monkeypatch):
    # A goal range wider than any standard scene admits no episode.
    impossible = TaskLevel("default", (80.0, 90.0), 1.0, 2.0)
    monkeypatch.setattr(E, "get_level", lambda name: impossible)
    monkeypatch.setattr(E, "MAX_SCENE_DRAWS", 2)
    monkeypatch.setattr(E, "MAX_PLACEMENT_TRIES", 2)
    with pytest.raises(EpisodeError, match=r"episode 5 of split 'test', level 'default', K=4, seed 9"):
        E.sample_episode("test", "default", 4, 9, 5)


# -- G_ref and paths on the tiny two-room flat -------------------------------------------------------------

# Tiny flat: rooms x in [0, 4] and [4, 8], y in [0, 6]; the door in the partition x = 4 spans y in
# [2.5, 3.7]. Every leg below is a straight segment clear of walls by more than the agent radius.
START = np.array([0.95, 0.95])
CONTAINER = np.array([0.95, 4.95])
TARGETS = np.array([[3.45, 3.15], [2.95, 4.95], [1.95, 4.95]])
GOAL = np.array([5.05, 3.15])  # in the east room, straight through the door from target 0


TINY = VisibilityGraph.from_plan(TinyGenerator()(0))


def test_g_ref_by_hand_on_the_tiny_flat():
    # container -> target 2 (1.0) -> target 1 (1.0, closer than target 0 at 1.868) -> target 0 -> goal, all
    # straight segments: exact.
    expected = 4.0 + 1.0 + 1.0 + math.hypot(0.5, 1.8) + 1.6
    ref = compute_reference(TINY, START, CONTAINER, TARGETS, GOAL)
    assert ref.order == (2, 1, 0)
    assert ref.g_ref == pytest.approx(expected, abs=1e-9)


def _around_corner(p: np.ndarray, c: np.ndarray, r: float) -> float:
    """Length from `p` (below-left of `c`) to the top of the circle (c, r): tangent plus arc to the top."""
    v = p - c
    dist = math.hypot(*v)
    tangent = math.sqrt(dist**2 - r**2)
    # Tangent point on the side away from the wall, then the arc up to the top of the circle.
    theta_t = math.atan2(v[1], v[0]) - math.acos(r / dist)
    arc = (theta_t % (2 * math.pi)) - math.pi / 2
    return tangent + r * arc


def test_g_ref_goes_around_the_partition():
    # One target in the west room's south-east corner, the goal straight east of it behind the partition
    # (x in [3.95, 4.05], y in [0, 2.5]): the shortest path hugs the wall's end inflated by the agent
    # radius: two arcs about (3.95, 2.5) and (4.05, 2.5) joined by 0.1 m over the top.
    target = np.array([[3.55, 0.55]])
    goal = np.array([4.45, 0.55])
    ref = compute_reference(TINY, START, CONTAINER, target, goal)
    over_wall = 2 * _around_corner(target[0], np.array([3.95, 2.5]), 0.2) + 0.1
    assert over_wall == pytest.approx(4.6486, abs=1e-3)  # by hand: 2 (1.9805 + 0.2938) + 0.1
    first_legs = 4.0 + math.hypot(*(target[0] - CONTAINER))
    assert ref.order == (0,)
    assert first_legs + over_wall <= ref.g_ref <= first_legs + over_wall * (1 + arc_excess())


def test_reference_waypoints_and_geodesic_path():
    grid = load_grid("tiny", 0)
    ref = compute_reference(TINY, START, CONTAINER, TARGETS, GOAL)
    g_ref, order = ref.g_ref, ref.order
    ep = _tiny_episode(order, g_ref)
    way = reference_waypoints(ep)
    np.testing.assert_allclose(way, np.vstack([START, CONTAINER, TARGETS[[2, 1, 0]], GOAL]))
    total = 0.0
    for a, b in zip(way[:-1], way[1:], strict=True):
        path = geodesic_path(grid, a, b)
        np.testing.assert_allclose(path[0], a)
        np.testing.assert_allclose(path[-1], b)
        assert np.all(grid.is_navigable(path))
        steps = np.hypot(*np.diff(path, axis=0).T)
        assert np.all(steps <= math.sqrt(2) * grid.cell_size + 1e-9)
        total += steps.sum()
    # An 8-neighbour polyline between cell centres is at most octile-long.
    assert g_ref - 0.05 <= total <= OCTILE * g_ref + 0.2
    # Around the wall: the path crosses the door.
    path = geodesic_path(grid, np.array([3.55, 0.55]), np.array([4.45, 0.55]))
    crossing = path[np.argmin(np.abs(path[:, 0] - 4.0))]
    assert 2.5 < crossing[1] < 3.7
    with pytest.raises(EpisodeError, match="not navigable"):
        geodesic_path(grid, np.array([4.0, 1.0]), GOAL)


def _tiny_episode(order, g_ref) -> Episode:
    return Episode(
        episode_id="test-default-k3-s0-000000",
        scene_id="tiny-00000",
        scene_family="tiny",
        scene_seed=0,
        split="test",
        level="default",
        num_objects=3,
        start_position=START,
        start_yaw=0.0,
        goal=GOAL,
        targets=TARGETS,
        target_colors=(0, 1, 2),
        container=CONTAINER,
        g_ref=g_ref,
        reference_order=order,
        g_ref_r=g_ref,
    )


def test_dataset_version_of_a_list_of_episodes():
    ep = _tiny_episode((0, 1, 2), 1.0)
    old = Episode(**{**vars(ep), "generator_version": "1"})
    assert dataset_version([ep, ep]) == EPISODE_GENERATOR_VERSION == "2"
    assert dataset_version([ep, old]) == "1, 2"  # a mixture is named, never hidden
    assert dataset_version([]) is None and dataset_version([object()]) is None


# -- validation --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def episode() -> Episode:
    return E.sample_episode("test", "default", 4, 0, 1)


def _nearby_navigable(ep: Episode, p: np.ndarray, step: float) -> np.ndarray:
    grid = load_grid(ep.scene_family, ep.scene_seed)
    for d in [(step, 0), (-step, 0), (0, step), (0, -step)]:
        q = np.round(p + np.array(d), 3)
        if grid.is_navigable(q):
            return q
    raise AssertionError("no navigable neighbour")


@pytest.mark.parametrize(
    "change, field",
    [
        (lambda ep: {"generator_version": "0"}, "generator_version"),
        (lambda ep: {"split": "val"}, "scene_family|scene_seed"),
        (lambda ep: {"scene_id": "standard-02999"}, "scene_id"),
        (lambda ep: {"episode_id": "test-hard-k4-s0-000001"}, "episode_id"),
        (lambda ep: {"target_colors": (0, 0, 1, 2)}, "target_colors"),
        (lambda ep: {"target_colors": (0, 1, 2, 8)}, "target_colors"),
        (lambda ep: {"reference_order": (0, 1, 2, 2)}, "reference_order"),
        (lambda ep: {"start_yaw": 2 * math.pi}, "start_yaw"),
        (lambda ep: {"targets": ep.targets[:3]}, "targets"),
        (lambda ep: {"goal": np.array([-3.0, -3.0])}, "goal"),
        (lambda ep: {"container": ep.container + 0.02}, "container"),
        (lambda ep: {"g_ref": ep.g_ref + 0.5}, "g_ref"),
        (lambda ep: {"g_ref_r": ep.g_ref_r - 0.01}, "g_ref_r"),
        (lambda ep: {"goal": ep.targets[0]}, "targets"),
    ],
)
def test_validation_names_the_field(episode, change, field):
    validate_episode(episode)
    bad = dataclasses.replace(episode, **change(episode))
    with pytest.raises(
        EpisodeError, match=rf"episode test-default-k4-s0-000001|episode {bad.episode_id}"
    ) as err:
        validate_episode(bad)
    assert any(f"field '{f}" in str(err.value) for f in field.split("|")), str(err.value)


def test_validation_catches_a_violated_obj_dist_min(episode):
    # Put target 1 next to target 0 (a neighbouring navigable cell).
    targets = episode.targets.copy()
    targets[1] = _nearby_navigable(episode, targets[0], 0.1)
    bad = dataclasses.replace(episode, targets=targets)
    with pytest.raises(EpisodeError, match=r"field 'targets\[1\]'.*(obj_dist_min|goal)"):
        validate_episode(bad)
