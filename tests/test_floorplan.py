"""Procedural apartments: byte-stable output, family constraints over every split, splits, failures."""

from __future__ import annotations

import json

import numpy as np
import pytest

from longhot_mjx.errors import SceneGenerationError
from longhot_mjx.scenes.apartments import ApartmentConfig, ApartmentGenerator, TinyGenerator
from longhot_mjx.scenes.floorplan import (
    AGENT_RADIUS,
    GENERATOR_VERSION,
    MIN_DOOR_WIDTH,
    WALL_HEIGHT,
    WALL_THICKNESS,
    FloorPlan,
)
from longhot_mjx.scenes.splits import SPLITS, load_grid, load_plan

# sha256 of the canonical JSON of a few plans, made by GENERATOR_VERSION "2". These guard against an
# accidental change of the generator (or of numpy's random stream). A deliberate change of the generator
# must bump GENERATOR_VERSION and re-pin these digests, since published episode files refer to the plans.
PINNED_DIGESTS = {
    ("standard", 0): "1478a45067b7a6939da0c663373f64b0f33f1092bda7d736f5cbb7e99fb0948b",
    ("standard", 1000): "9efc1e76563fb76a6de5e6388c8f6d092b362fe78dadd191ad0de0f20d0480aa",
    ("standard", 2014): "2ced3b264a52fefae632f66e8417b3083fa80fb136470b3a627c50986c938961",
    ("large", 0): "5efedfe4249f9b8020055aa4ea4ad1890b4e98f2e7f50adf2417d9008dad2aff",
    ("large", 25): "000af01f9326cb5fdcd9c2006b8b1bbfa16207b89b1e53a5bf5a3e649e3f0447",
}
PINNED_TINY_DIGEST = "be0a2dec0a6845b4731b758d8eae87aa0779358f810d3351f73c18bb974a4a9e"
EPS = 1e-6


@pytest.fixture(scope="module")
def all_scenes():
    """(split, plan, grid) for every scene of every split, generated once (plans are cached per process)."""
    return [
        (split, load_plan(family, seed), load_grid(family, seed))
        for split, (family, seeds) in SPLITS.items()
        for seed in seeds
    ]


def box_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Euclidean distance between two footprints ``[xmin, ymin, xmax, ymax]`` (0 if they overlap)."""
    dx = max(a[0] - b[2], b[0] - a[2], 0.0)
    dy = max(a[1] - b[3], b[1] - a[3], 0.0)
    return float(np.hypot(dx, dy))


# -- byte-identical output ------------------------------------------------------------------------


def test_generator_version_is_the_pinned_one():
    assert GENERATOR_VERSION == "2", "re-pin PINNED_DIGESTS for the new generator version"


@pytest.mark.parametrize(("family", "seed"), sorted(PINNED_DIGESTS))
def test_pinned_digests(family, seed):
    plan = load_plan(family, seed)
    assert plan.digest() == PINNED_DIGESTS[(family, seed)]


def test_tiny_plan_digest():
    assert TinyGenerator()(0).digest() == PINNED_TINY_DIGEST


@pytest.mark.parametrize(("family", "seed"), [("standard", 7), ("large", 3)])
def test_same_seed_same_json(family, seed):
    a = ApartmentGenerator(family)(seed).to_json()
    b = ApartmentGenerator(family)(seed).to_json()
    assert a == b
    assert ApartmentGenerator(family)(seed + 1).to_json() != a


def test_dict_round_trip():
    for plan in (load_plan("standard", 0), load_plan("large", 0), TinyGenerator()(3)):
        back = FloorPlan.from_dict(json.loads(plan.to_json()))
        assert back.to_json() == plan.to_json()
        assert back.digest() == plan.digest()
        for name in ("walls", "furniture", "rooms", "doors"):
            np.testing.assert_array_equal(getattr(back, name), getattr(plan, name))
            assert getattr(back, name).dtype == np.float64
        assert (back.scene_id, back.family, back.seed, back.width) == (
            plan.scene_id,
            plan.family,
            plan.seed,
            plan.width,
        )


# -- family constraints over every scene of every split -------------------------------------------


def test_family_dimensions(all_scenes):
    for split, plan, _ in all_scenes:
        if split == "large":
            assert max(plan.width, plan.depth) > 40.0, plan.scene_id
        else:
            assert 12.0 <= plan.width <= 30.0 and 12.0 <= plan.depth <= 30.0, plan.scene_id
            assert 4 <= len(plan.rooms) <= 12, plan.scene_id


def test_rooms_tile_the_apartment(all_scenes):
    for _, plan, _ in all_scenes:
        r = plan.rooms
        area = np.sum((r[:, 2] - r[:, 0]) * (r[:, 3] - r[:, 1]))
        assert area == pytest.approx(plan.width * plan.depth, rel=1e-9), plan.scene_id
        # A connected tree of rooms needs at least one doorway per interior wall.
        assert len(plan.doors) >= len(plan.rooms) - 1, plan.scene_id


def test_walls_are_thin_high_boxes_inside_the_shell(all_scenes):
    t = WALL_THICKNESS / 2
    for _, plan, _ in all_scenes:
        w = plan.walls
        sides = np.stack([w[:, 2] - w[:, 0], w[:, 3] - w[:, 1]], axis=1)
        np.testing.assert_allclose(sides.min(axis=1), WALL_THICKNESS, atol=EPS, err_msg=plan.scene_id)
        assert np.all(sides.max(axis=1) > WALL_THICKNESS), plan.scene_id
        np.testing.assert_allclose(plan.boxes3d[: len(w), 5], WALL_HEIGHT / 2, err_msg=plan.scene_id)
        assert w[:, [0, 1]].min() >= -t - EPS, plan.scene_id
        assert w[:, 2].max() <= plan.width + t + EPS and w[:, 3].max() <= plan.depth + t + EPS


def test_doorways_are_open_and_wide(all_scenes):
    for _, plan, grid in all_scenes:
        assert len(plan.doors) > 0, plan.scene_id
        for door in plan.doors:
            sx, sy = door[2] - door[0], door[3] - door[1]
            assert min(sx, sy) == pytest.approx(WALL_THICKNESS, abs=EPS), (plan.scene_id, door)
            assert max(sx, sy) >= MIN_DOOR_WIDTH - EPS, (plan.scene_id, door)
            # No wall box reaches into the opening.
            inner = door + np.array([EPS, EPS, -EPS, -EPS])
            for wall in plan.walls:
                assert not _overlap(inner, wall), (plan.scene_id, door, wall)
            # An agent can stand in the doorway and just in front of and behind it.
            centre = (door[:2] + door[2:]) / 2
            normal = np.array([1.0, 0.0]) if sx < sy else np.array([0.0, 1.0])
            for offset in (-0.3, 0.0, 0.3):
                assert grid.is_navigable(centre + offset * normal), (plan.scene_id, door, offset)


def test_no_furniture_blocks_a_doorway(all_scenes):
    for _, plan, _ in all_scenes:
        for f in plan.furniture:
            assert plan.furniture.shape[1] == 5
            for door in plan.doors:
                # An agent (diameter 2r) always fits between a doorway and any piece of furniture.
                assert box_gap(f[:4], door) >= 2 * AGENT_RADIUS, (plan.scene_id, f, door)


def test_furniture_stands_inside_the_apartment(all_scenes):
    t = WALL_THICKNESS / 2
    for _, plan, _ in all_scenes:
        f = plan.furniture
        if len(f) == 0:
            continue
        assert np.all(f[:, 2] > f[:, 0]) and np.all(f[:, 3] > f[:, 1]) and np.all(f[:, 4] > 0)
        assert f[:, 0].min() >= t - EPS and f[:, 1].min() >= t - EPS, plan.scene_id
        assert f[:, 2].max() <= plan.width - t + EPS and f[:, 3].max() <= plan.depth - t + EPS


def test_furniture_leaves_no_sliver_passages(all_scenes):
    # A piece either touches another obstacle or leaves a passage of at least min_passage (0.9 m).
    for _, plan, _ in all_scenes:
        for i, f in enumerate(plan.furniture):
            others = list(plan.walls) + [g for j, g in enumerate(plan.furniture) if j != i]
            for o in others:
                gap = box_gap(f[:4], np.asarray(o[:4]))
                assert gap <= EPS or gap >= 0.9 - EPS, f"{plan.scene_id}: furniture {i}, gap {gap:.2f} m"


def test_navigable_space_is_one_component(all_scenes):
    for _, plan, grid in all_scenes:
        assert grid.num_components() == 1, plan.scene_id
        # Every room is reachable: it holds navigable cells.
        centres = grid.to_world(grid.navigable_cells())
        for room in plan.rooms:
            inside = (
                (centres[:, 0] > room[0])
                & (centres[:, 0] < room[2])
                & (centres[:, 1] > room[1])
                & (centres[:, 1] < room[3])
            )
            assert inside.any(), (plan.scene_id, room)


def _overlap(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(a[0] < b[2] and b[0] < a[2] and a[1] < b[3] and b[1] < a[3])


# -- splits and failures -------------------------------------------------------------------------


def test_split_sizes_and_disjoint_seeds(all_scenes):
    sizes = {split: len(seeds) for split, (_, seeds) in SPLITS.items()}
    assert sizes == {"train": 61, "val": 14, "test": 15, "large": 26}
    standard = [set(seeds) for family, seeds in SPLITS.values() if family == "standard"]
    assert len(standard) == 3
    for i, a in enumerate(standard):
        for b in standard[i + 1 :]:
            assert not a & b
    assert SPLITS["large"][0] == "large"
    ids = [plan.scene_id for _, plan, _ in all_scenes]
    digests = {plan.digest() for _, plan, _ in all_scenes}
    assert len(set(ids)) == len(ids) == 116
    assert len(digests) == 116


def test_impossible_config_raises_naming_seed_and_constraint():
    cfg = ApartmentConfig(family="cramped", min_room_side=40.0, max_attempts=3)
    with pytest.raises(SceneGenerationError) as err:
        ApartmentGenerator(cfg)(7)
    msg = str(err.value)
    assert "seed 7" in msg and "3 attempts" in msg and "cannot hold 4 rooms" in msg


def test_bad_configs_are_refused():
    with pytest.raises(ValueError, match="door_width_range"):
        ApartmentConfig(door_width_range=(0.8, 1.2))
    with pytest.raises(ValueError, match="rooms_range"):
        ApartmentConfig(rooms_range=(5, 3))
    with pytest.raises(ValueError, match="unknown scene family"):
        ApartmentGenerator("huge")
