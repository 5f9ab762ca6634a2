"""`longhot generate` and `longhot show` end to end in a temporary folder."""

from __future__ import annotations

import os

import cv2
import numpy as np
import pytest

from longhot_mjx import cli
from longhot_mjx.scenes.dataset import dataset_path, load_dataset
from longhot_mjx.scenes.episodes import sample_episodes
from longhot_mjx.scenes.objects import GOAL_RGB, TARGET_RGB


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    out = tmp_path_factory.mktemp("episodes")
    argv = ["generate", "--split", "test", "--level", "hard", "--episodes", "3", "--objects", "2"]
    argv += ["--seed", "4", "--workers", "2", "--out", str(out), "--no-progress"]
    return out, cli.main(argv)


def test_generate_writes_a_valid_file(generated, capsys):
    out, rc = generated
    assert rc == 0
    path = dataset_path(out, "test")
    data = load_dataset(path)
    assert data.meta.level == "hard" and data.meta.num_objects == 2 and data.meta.seed == 4
    assert list(data) == sample_episodes("test", "hard", 3, 2, seed=4)


def test_generate_prints_the_path_and_the_time(tmp_path, capsys):
    argv = ["generate", "--split", "test", "--level", "default", "--episodes", "1", "--out", str(tmp_path)]
    assert cli.main([*argv, "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert str(dataset_path(tmp_path, "test")) in printed
    assert "total" in printed and " s" in printed


@pytest.mark.parametrize(
    "extra",
    [["--objects", "9"], ["--objects", "0"], ["--episodes", "0"], ["--level", "easy"], ["--split", "dev"]],
)
def test_generate_rejects_bad_arguments(tmp_path, extra, capsys):
    argv = ["generate", "--split", "test", "--level", "default", "--episodes", "2", "--out", str(tmp_path)]
    with pytest.raises(SystemExit) as exc:
        cli.main(argv + extra)
    assert exc.value.code == 2
    assert not dataset_path(tmp_path, "test").exists()


def _has_colour(img: np.ndarray, rgb) -> bool:
    want = np.clip(np.round(np.asarray(rgb) * 255), 0, 255).astype(int)
    return bool(np.any(np.all(np.abs(img.astype(int) - want) <= 2, axis=-1)))


def test_show_writes_three_pictures(generated, tmp_path, capsys):
    out, _ = generated
    path = dataset_path(out, "test")
    ep = load_dataset(path, validate=False)[1]
    pics = tmp_path / "pics"
    assert (
        cli.main(["show", "--episode-file", str(path), "--index", "1", "--out", str(pics), "--size", "64"])
        == 0
    )
    assert sorted(os.listdir(pics)) == ["depth.png", "rgb.png", "topdown.png"]
    top = cv2.cvtColor(cv2.imread(str(pics / "topdown.png")), cv2.COLOR_BGR2RGB)
    rgb = cv2.imread(str(pics / "rgb.png"))
    depth = cv2.imread(str(pics / "depth.png"), cv2.IMREAD_UNCHANGED)
    assert rgb.shape == (64, 64, 3) and depth.shape == (64, 64) and depth.dtype == np.uint8
    assert depth.max() > depth.min()  # a real view, not a blank image
    assert _has_colour(top, GOAL_RGB)
    for c in ep.target_colors:
        assert _has_colour(top, TARGET_RGB[c])
    assert ep.episode_id in capsys.readouterr().out


def test_show_rejects_a_bad_index(generated, tmp_path, capsys):
    out, _ = generated
    argv = ["show", "--episode-file", str(dataset_path(out, "test")), "--index", "7", "--out", str(tmp_path)]
    assert cli.main(argv) == 2
    assert "--index 7 is outside 0..2" in capsys.readouterr().err
