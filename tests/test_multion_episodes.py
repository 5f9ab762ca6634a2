"""m-ON episodes (docs/task.md §9.2): placement rules, determinism, validation, files and
`longhot generate --task multion`. Host-only."""

from __future__ import annotations

import dataclasses
import gzip
import json

import numpy as np
import pytest

from longhot_mjx import cli
from longhot_mjx.errors import EpisodeError
from longhot_mjx.scenes.dataset import dataset_path, load_dataset
from longhot_mjx.scenes.field_cache import scene_cache
from longhot_mjx.scenes.multion_dataset import (
    encode_multion_dataset,
    load_multion_dataset,
    multion_meta_for,
    save_multion_dataset,
)
from longhot_mjx.scenes.multion_episodes import (
    LEG_RANGE,
    MIN_STOP_DISTANCE,
    MULTION_FIELDS,
    MultiONEpisode,
    sample_multion_episode,
    sample_multion_episodes,
    validate_multion_episode,
)

N = 12


@pytest.fixture(scope="module")
def episodes():
    return sample_multion_episodes("val", N, 3, seed=5)


def test_sampled_episodes_follow_the_placement_rules(episodes):
    assert len({ep.episode_id for ep in episodes}) == N
    for ep in episodes:
        validate_multion_episode(ep)
        cache = scene_cache(ep.scene_family, ep.scene_seed, MULTION_FIELDS)
        stops = np.vstack([ep.start_position, ep.targets])
        # Every stop a navigable cell centre; every two stops >= 2 m apart (full fields, not banded).
        assert np.all(cache.grid.is_navigable(stops))
        for i in range(1, len(stops)):
            d = cache.distance(stops[i], stops[:i])
            assert np.all(d >= MIN_STOP_DISTANCE)
            assert LEG_RANGE[0] <= d[i - 1] <= LEG_RANGE[1]
            assert abs(d[i - 1] - ep.legs[i - 1]) <= 0.02
        assert len(set(ep.target_colors)) == 3 and ep.g_ref == pytest.approx(sum(ep.legs))
        assert ep.episode_id.startswith("multion-val-m3-s5-") and ep.scene_family == "standard"


def test_sampling_is_deterministic(episodes):
    assert sample_multion_episode("val", 3, 5, 7) == episodes[7]
    assert sample_multion_episodes("val", 3, 3, seed=5) == episodes[:3]
    assert sample_multion_episodes("val", 3, 3, seed=6)[0] != episodes[0]
    assert MultiONEpisode.from_dict(json.loads(json.dumps(episodes[2].to_dict()))) == episodes[2]


def _broken(ep: MultiONEpisode, **change) -> MultiONEpisode:
    return dataclasses.replace(ep, **change)


def test_validation_names_the_broken_field(episodes):
    ep = episodes[0]
    t = np.array(ep.targets)
    cases = [
        (dict(legs=(ep.legs[0], ep.legs[1] + 0.5, ep.legs[2])), r"legs\[1\].*stored"),
        (dict(target_colors=(1, 1, 2)), "target_colors"),
        (dict(targets=np.vstack([t[:2], t[2:] + [0.03, 0.0]])), r"targets\[2\].*cell centre"),
        (dict(split="test"), "scene_seed"),
        (dict(episode_id="multion-val-m2-s5-000000"), "episode_id"),
        (dict(start_yaw=7.0), "start_yaw"),
        (dict(generator_version="0"), "generator_version"),
    ]
    for change, match in cases:
        with pytest.raises(EpisodeError, match=match):
            validate_multion_episode(_broken(ep, **change))
    # A target moved onto the start: closer than the stop distance (or off its leg's range).
    with pytest.raises(EpisodeError, match=r"targets\[1\]|legs\[1\]"):
        validate_multion_episode(_broken(ep, targets=np.vstack([t[:1], ep.start_position[None], t[2:]])))


def test_from_dict_is_strict(episodes):
    d = episodes[0].to_dict()
    for change, match in [
        ({"legs": d["legs"][:2]}, "legs"),
        ({"targets": [[0, 0]] * 2}, "targets"),
        ({"num_objects": 9}, "num_objects"),
        ({"start_yaw": float("nan")}, "start_yaw"),
        ({"level": "default"}, "'level' is not a MultiON episode field"),
    ]:
        with pytest.raises(EpisodeError, match=match):
            MultiONEpisode.from_dict({**d, **change})
    with pytest.raises(EpisodeError, match="'legs' is missing"):
        MultiONEpisode.from_dict({k: v for k, v in d.items() if k != "legs"})


def test_files_round_trip_and_are_refused_by_the_other_loader(episodes, tmp_path):
    meta = multion_meta_for(episodes, "val", 3, 5)
    path = save_multion_dataset(dataset_path(tmp_path, "val"), episodes, meta)
    assert path.read_bytes() == encode_multion_dataset(episodes, meta)  # bytes depend on the episodes only
    data = load_multion_dataset(path)
    assert list(data) == episodes and data.meta == meta
    with pytest.raises(EpisodeError, match="header field 'level' is missing"):
        load_dataset(path)
    # A tampered leg is caught on load, naming the file, the index and the field.
    doc = json.loads(gzip.decompress(path.read_bytes()))
    doc["episodes"][4]["legs"][0] += 1.0
    path.write_bytes(gzip.compress(json.dumps(doc).encode()))
    with pytest.raises(EpisodeError, match=r"episode index 4: .*legs\[0\]"):
        load_multion_dataset(path)
    doc["count"] = 99
    path.write_bytes(gzip.compress(json.dumps(doc).encode()))
    with pytest.raises(EpisodeError, match="header count 99"):
        load_multion_dataset(path, validate=False)


def test_generate_task_multion(tmp_path, capsys):
    argv = ["generate", "--task", "multion", "--split", "test", "--episodes", "3", "--seed", "2"]
    assert cli.main([*argv, "--out", str(tmp_path), "--no-progress"]) == 0
    data = load_multion_dataset(dataset_path(tmp_path, "test"))
    assert data.meta.num_objects == 3 and list(data) == sample_multion_episodes("test", 3, 3, seed=2)
    assert "3-ON" in capsys.readouterr().out
    # A level does not apply to MultiON; transport still needs one; both are one-line errors.
    assert cli.main([*argv, "--level", "hard", "--out", str(tmp_path / "b"), "--no-progress"]) == 2
    assert "--level does not apply" in capsys.readouterr().err
    assert cli.main(["generate", "--split", "test", "--episodes", "1", "--out", str(tmp_path / "c")]) == 2
    assert "--level is required" in capsys.readouterr().err
    assert not (tmp_path / "b").exists() and not (tmp_path / "c").exists()
