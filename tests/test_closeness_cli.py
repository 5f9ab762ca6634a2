"""`python -m longhot_mjx.training.supervised`: a tiny run writes a loadable checkpoint and metrics.json."""

from __future__ import annotations

import json
from pathlib import Path

import jax.numpy as jnp
import pytest

from longhot_mjx.agents.htp.closeness import NUM_OUTPUTS, OUTPUT_NAMES, load_closeness
from longhot_mjx.config import config_from_dict
from longhot_mjx.training.closeness_config import ClosenessTrainConfig
from longhot_mjx.training.supervised import main

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "train" / "closeness.yaml"
TINY = [
    "num_episodes=2",
    "val_episodes=2",
    "num_steps=4",
    "batch_size=8",
    "steps_per_call=2",
    "network.resolution=16",
    "network.padding=SAME",
    "network.features=32",
    "eval_frames=16",
    "eval_batch=8",
    "workers=1",
]


@pytest.mark.slow
def test_tiny_run_writes_checkpoint_and_metrics(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["--config", str(CONFIG), "--out", str(out), *TINY]) == 0
    printed = capsys.readouterr().out
    assert "step 2/4" in printed and "step 4/4" in printed and "frames/s" in printed
    metrics = json.loads((out / "metrics.json").read_text())
    config = config_from_dict(ClosenessTrainConfig, metrics["config"])
    assert config.num_steps == 4 and config.network.resolution == 16 and config.split == "train"
    ev = metrics["evaluation"]
    assert ev["split"] == "val" and ev["episodes"] == 2 and ev["frames"] == 16 and ev["threshold"] == 0.7
    for key in ("mae", "mae_seen", "precision", "recall", "f1", "positives"):
        assert key in ev
    assert 0 <= ev["mae"] <= 1 and list(ev["per_type"]) == list(OUTPUT_NAMES)
    assert metrics["training"]["steps"] == 4 and metrics["training"]["frames"] == 32
    prov = metrics["provenance"]
    assert prov["commit"] and prov["device"].startswith("CPU") and prov["command"][-1] == "workers=1"

    model = load_closeness(out / metrics["checkpoint"])
    assert model.step == 4 and model.config == config.network
    scores = model.predict(jnp.zeros((2, 16, 16, 3), jnp.uint8), jnp.ones((2, 16, 16)))
    assert scores.shape == (2, NUM_OUTPUTS) and bool(jnp.all((scores >= 0) & (scores <= 1)))

    # A second run scores the first one's F_O on its own val frames: the same frames and labels as the first
    # run's evaluation (same val pool and key), so the comparison reproduces that evaluation exactly.
    again = tmp_path / "again"
    first = str(out / "checkpoint")
    assert main(["--config", str(CONFIG), "--out", str(again), "--compare", first, *TINY, "num_steps=2"]) == 0
    assert f"{first} on the same frames: f1" in capsys.readouterr().out
    doc = json.loads((again / "metrics.json").read_text())
    (cmp,) = doc["comparison"]
    assert cmp["checkpoint"] == first and cmp["step"] == 4
    assert cmp["evaluation"] == {k: v for k, v in ev.items() if k not in ("split", "episodes", "sampling")}
    assert doc["training"]["steps"] == 2 and doc["evaluation"] != ev
    for k, d in cmp["minus_own"].items():
        assert d is None or d == pytest.approx(ev[k] - doc["evaluation"][k])
    assert "comparison" not in metrics


def test_compare_with_a_checkpoint_of_other_frames_is_refused_before_any_work(tmp_path, capsys):
    shipped = str(Path(__file__).resolve().parents[1] / "checkpoints" / "closeness_cpu")
    assert main(["--config", str(CONFIG), "--out", str(tmp_path / "r"), "--compare", shipped, *TINY]) == 2
    err = capsys.readouterr().err
    assert (
        err.startswith("supervised: error: --compare") and "64 px" in err and "this run renders 16 px" in err
    )
    assert not (tmp_path / "r").exists()
    assert (
        main(["--config", str(CONFIG), "--out", str(tmp_path / "r"), "--compare", str(tmp_path), *TINY]) == 2
    )
    assert "not a checkpoint folder" in capsys.readouterr().err and not (tmp_path / "r").exists()


def test_bad_override_is_a_one_line_error(tmp_path, capsys):
    assert main(["--config", str(CONFIG), "--out", str(tmp_path), "batch_sise=8"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("supervised: error:") and "batch_sise" in err
    assert not (tmp_path / "metrics.json").exists()
