"""Episode dataset files: round trip, byte stability, atomic writes, and rejection of bad files."""

from __future__ import annotations

import gzip
import json
import os

import pytest

from longhot_mjx.errors import EpisodeError
from longhot_mjx.scenes import dataset as D
from longhot_mjx.scenes.episodes import sample_episodes
from longhot_mjx.scenes.marching import marching_field
from longhot_mjx.scenes.splits import load_grid


@pytest.fixture(scope="module")
def episodes():
    return sample_episodes("test", "default", 4, 4, seed=5)


@pytest.fixture()
def saved(tmp_path, episodes):
    path = D.dataset_path(tmp_path, "test")
    D.save_dataset(path, episodes, D.meta_for(episodes, "test", "default", 4, 5))
    return path


def _doc(path):
    return json.loads(gzip.decompress(path.read_bytes()))


def _write_doc(path, doc):
    path.write_bytes(gzip.compress(json.dumps(doc).encode(), mtime=0))


def test_round_trip_and_layout(saved, episodes):
    assert saved.parts[-2:] == ("test", "test.json.gz")
    data = D.load_dataset(saved)
    assert list(data) == list(episodes) and len(data) == 4 and data[2] == episodes[2]
    assert data.meta == D.DatasetMeta(split="test", level="default", num_objects=4, seed=5, count=4)
    doc = _doc(saved)
    assert doc["format"] == "longhot-episodes" and doc["count"] == 4 and len(doc["episodes"]) == 4
    # The same episodes give the same bytes; nothing but the file is left in the folder.
    assert saved.read_bytes() == D.encode_dataset(episodes, data.meta)
    assert os.listdir(saved.parent) == ["test.json.gz"]


def test_load_with_two_workers_matches(saved):
    assert list(D.load_dataset(saved, workers=2)) == list(D.load_dataset(saved, workers=1))


def test_save_replaces_atomically_and_checks_the_header(tmp_path, episodes):
    path = tmp_path / "d.json.gz"
    path.write_bytes(b"old")
    meta = D.meta_for(episodes, "test", "default", 4, 5)
    D.save_dataset(path, episodes, meta)
    assert D.load_dataset(path, validate=False).meta == meta
    with pytest.raises(EpisodeError, match="header count 3 but 4 episodes"):
        D.save_dataset(path, episodes, D.DatasetMeta("test", "default", 4, 5, 3))
    with pytest.raises(EpisodeError, match=r"episode index 0 .*field 'level'"):
        D.save_dataset(path, episodes, D.meta_for(episodes, "test", "hard", 4, 5))
    assert sorted(os.listdir(tmp_path)) == ["d.json.gz"]


def test_truncated_gzip(saved):
    raw = saved.read_bytes()
    saved.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(EpisodeError, match="not a complete gzip file"):
        D.load_dataset(saved)
    saved.write_bytes(b"plain text")
    with pytest.raises(EpisodeError, match="not a complete gzip file"):
        D.load_dataset(saved)


def test_bad_json(saved):
    saved.write_bytes(gzip.compress(b'{"format": "longhot-episodes", '))
    with pytest.raises(EpisodeError, match="not valid JSON"):
        D.load_dataset(saved)
    saved.write_bytes(gzip.compress(b"[1, 2]"))
    with pytest.raises(EpisodeError, match="top level must be a JSON object"):
        D.load_dataset(saved)


def test_nan_is_rejected(saved):
    doc = _doc(saved)
    doc["episodes"][1]["g_ref"] = float("nan")
    saved.write_bytes(gzip.compress(json.dumps(doc).encode()))  # json writes NaN
    with pytest.raises(EpisodeError, match="not valid JSON.*NaN"):
        D.load_dataset(saved)
    doc["episodes"][1]["g_ref"] = 1e400  # written as Infinity
    saved.write_bytes(gzip.compress(json.dumps(doc).encode()))
    with pytest.raises(EpisodeError, match="not valid JSON.*Infinity"):
        D.load_dataset(saved)


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda e: e.pop("g_ref"), r"episode index 2: episode {id}: field 'g_ref' is missing"),
        (
            lambda e: e.update(colour=1),
            r"episode index 2: episode {id}: field 'colour' is not an episode field",
        ),
        (
            lambda e: e.update(scene_seed="2003"),
            r"episode index 2: episode {id}: field 'scene_seed' must hold",
        ),
        (lambda e: e.update(num_objects=True), r"episode index 2: episode {id}: field 'num_objects'"),
        (
            lambda e: e.update(targets=e["targets"][:3]),
            r"episode index 2: episode {id}: field 'targets' must",
        ),
        (lambda e: e.update(goal=[1.0, 2.0, 3.0]), r"episode index 2: episode {id}: field 'goal' must"),
        (lambda e: e.update(container="here"), r"episode index 2: episode {id}: field 'container' must"),
        (lambda e: e.update(target_colors=[0, 1]), r"episode index 2: episode {id}: field 'target_colors'"),
        (
            lambda e: e.update(start_yaw=[1.0]),
            r"episode index 2: episode {id}: field 'start_yaw' must hold finite numbers",
        ),
    ],
)
def test_malformed_episode_fields(saved, edit, match):
    doc = _doc(saved)
    eid = doc["episodes"][2]["episode_id"]
    edit(doc["episodes"][2])
    _write_doc(saved, doc)
    with pytest.raises(EpisodeError, match=match.format(id=eid)):
        D.load_dataset(saved, validate=False)


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda d: d.pop("seed"), "header field 'seed' is missing"),
        (lambda d: d.update(count="4"), "header field 'count' must be int"),
        (lambda d: d.update(extra=1), "header field 'extra' is not a dataset field"),
        (lambda d: d.update(format_version=2), "header field 'format_version'"),
        (lambda d: d.update(generator_version="0"), "field 'generator_version' '0' is not this code's"),
        (lambda d: d.update(count=5), "header count 5 but 4 episodes"),
        (lambda d: d.update(level="hard"), r"episode index 0 \(test-default-k4-s5-000000\): field 'level'"),
        (lambda d: d["episodes"].__setitem__(3, d["episodes"][0]), "episode index 3: field 'episode_id'"),
        (lambda d: d.update(episodes={}), "field 'episodes' must be a list"),
    ],
)
def test_malformed_header(saved, edit, match):
    doc = _doc(saved)
    edit(doc)
    _write_doc(saved, doc)
    with pytest.raises(EpisodeError, match=match):
        D.load_dataset(saved, validate=False)


def _violate(saved, index, edit):
    doc = _doc(saved)
    ep = doc["episodes"][index]
    edit(ep)
    _write_doc(saved, doc)
    return ep["episode_id"]


def test_target_out_of_range(saved):
    # Outside the apartment, then on a navigable cell too far from the goal.
    eid = _violate(saved, 1, lambda e: e["targets"].__setitem__(0, [-4.05, -4.05]))
    with pytest.raises(
        EpisodeError, match=rf"episode index 1: episode {eid}: field 'targets\[0\]'.*navigable"
    ):
        D.load_dataset(saved)


def test_target_beyond_goal_range(saved, episodes):
    ep = episodes[0]
    grid = load_grid(ep.scene_family, ep.scene_seed)
    field = marching_field(grid, ep.goal)
    far = grid.to_world(next(c for c in grid.navigable_cells() if field[c[0], c[1]] > 16.0))
    eid = _violate(saved, 0, lambda e: e["targets"].__setitem__(3, [round(v, 3) for v in far]))
    with pytest.raises(EpisodeError, match=rf"episode {eid}: field 'targets\[3\]'.*to the goal .* outside"):
        D.load_dataset(saved)


def test_violated_obj_dist(saved, episodes):
    # Move target 2 one cell from target 1: the 2 m minimum between targets is broken.
    ep = episodes[3]
    grid = load_grid(ep.scene_family, ep.scene_seed)
    t1 = ep.targets[1]
    moved = next(
        [round(t1[0] + dx, 3), round(t1[1] + dy, 3)]
        for dx, dy in [(0.1, 0), (-0.1, 0), (0, 0.1), (0, -0.1)]
        if grid.is_navigable([t1[0] + dx, t1[1] + dy])
    )
    eid = _violate(saved, 3, lambda e: e["targets"].__setitem__(2, moved))
    with pytest.raises(EpisodeError, match=rf"episode index 3: episode {eid}: field 'targets\[2\]'"):
        D.load_dataset(saved)


def test_a_version_1_file_says_how_to_make_it_again(saved):
    doc = _doc(saved)
    doc["generator_version"] = "1"
    for ep in doc["episodes"]:
        ep["generator_version"] = "1"
        del ep["g_ref_r"]
    _write_doc(saved, doc)
    with pytest.raises(
        EpisodeError,
        match=r"'generator_version' '1' is not.*exact geodesics.*`longhot generate --split test "
        r"--level default --episodes 4 --objects 4 --seed 5 --out DIR`",
    ):
        D.load_dataset(saved, validate=False)


def test_wrong_g_ref_r(saved):
    eid = _violate(saved, 1, lambda e: e.update(g_ref_r=round(e["g_ref_r"] - 0.05, 3)))
    with pytest.raises(EpisodeError, match=rf"episode index 1: episode {eid}: field 'g_ref_r': stored"):
        D.load_dataset(saved)


def test_wrong_g_ref(saved):
    eid = _violate(saved, 2, lambda e: e.update(g_ref=round(e["g_ref"] + 0.3, 3)))
    with pytest.raises(EpisodeError, match=rf"episode index 2: episode {eid}: field 'g_ref': stored"):
        D.load_dataset(saved, workers=2)
    # Without validation the format alone is checked and the file loads.
    assert len(D.load_dataset(saved, validate=False)) == 4
