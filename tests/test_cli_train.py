"""`longhot train`: config errors before any compile, logs and checkpoints, a killed run resumed."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from longhot_mjx.cli import main

NOMAP = Path(__file__).resolve().parents[1] / "configs" / "train" / "nomap.yaml"
# A tiny NoMap run on two training apartments at 16x16: 6 updates of 8 worlds x 8 steps.
TINY = [
    "num_envs=8",
    "num_steps=8",
    "num_minibatches=2",
    "total_env_steps=384",
    "num_episodes=2",
    'env_overrides=["resolution=16", "render=true", "oracle_map=none", "max_steps=20"]',
    "network.hidden_size=16",
    "network.visual_features=16",
    "network.cnn_padding=SAME",
]


@pytest.mark.parametrize(
    ("override", "named"),
    [
        ("num_envz=8", "num_envz"),
        ("lr=fast", "lr"),
        ("network.hidden_sise=8", "network.hidden_sise"),
        ('env_overrides=["resolutoin=16"]', "resolutoin"),
        ("num_envs=6", "num_minibatches"),
    ],
)
def test_malformed_config_fails_before_compiling(tmp_path, capsys, monkeypatch, override, named):
    import longhot_mjx.training.run as training_run

    def no_build(*args, **kwargs):
        raise AssertionError("a malformed config reached the env build")

    # Refused before the episode pool and the trainer are built (and so before any compile), whatever the
    # compile cache holds.
    monkeypatch.setattr(training_run, "build_env", no_build)
    t0 = time.perf_counter()
    assert main(["train", "--config", str(NOMAP), "--out", str(tmp_path / "run"), override]) == 2
    err = capsys.readouterr().err
    assert named in err and err.startswith("longhot train: error:")
    assert not (tmp_path / "run").exists()
    assert time.perf_counter() - t0 < 5.0


def test_resume_needs_a_run_folder(tmp_path, capsys):
    assert main(["train", "--resume", "--out", str(tmp_path)]) == 2
    assert "not a run folder" in capsys.readouterr().err
    assert main(["train", "--out", str(tmp_path)]) == 2
    assert "--config is required" in capsys.readouterr().err


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_killed_run_resumes_from_its_last_checkpoint(tmp_path, capsys):
    out = tmp_path / "run"
    cmd = [sys.executable, "-m", "longhot_mjx.cli", "train", "--config", str(NOMAP), "--out", str(out)]
    cmd += ["--checkpoint-every", "1", "--keep", "2", *TINY]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    deadline = time.time() + 300
    try:
        while not (out / "checkpoints" / "update_00000003" / "meta.json").exists():
            assert proc.poll() is None, proc.stdout.read()
            assert time.time() < deadline, "no checkpoint within 300 s"
            time.sleep(0.05)
    finally:
        proc.send_signal(signal.SIGKILL)  # a crash: no chance to save anything more
        proc.wait()
    ckpts = sorted(p.name for p in (out / "checkpoints").iterdir() if not p.name.startswith("."))
    # --keep 2: the oldest is pruned only after the newest is complete, so a kill in between leaves 3.
    assert len(ckpts) <= 3 and ckpts[-1] >= "update_00000003"
    killed_at = int(ckpts[-1].split("_")[1])
    assert killed_at < 6, "the run finished before it was killed; the test proves nothing"

    assert main(["train", "--config", str(NOMAP), "--out", str(out), *TINY]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert main(["train", "--config", str(NOMAP), "--out", str(out), *TINY, "lr=1e-3", "--resume"]) == 2
    assert "differing keys: ['lr']" in capsys.readouterr().err

    # Resume from the folder alone (its saved config).
    assert main(["train", "--resume", "--out", str(out), "--checkpoint-every", "1"]) == 0
    log = capsys.readouterr().out
    assert f"resumed at update {killed_at}" in log
    assert f"update {killed_at + 1}/6" in log and f"update {killed_at}/6" not in log
    summary = json.loads((out / "summary.json").read_text())
    assert summary["updates"] == 6 and summary["finished"] and summary["env_steps"] == 6 * 64
    # One curve: the rows logged after the checkpoint by the killed run are replaced, none repeated.
    rows = _rows(out / "progress.csv")
    assert [int(float(r["update"])) for r in rows] == list(range(1, 7))
    assert all(float(r["env_steps"]) == 64 * int(float(r["update"])) for r in rows)
    assert any((out / "tensorboard").iterdir())
    for name in ("train_config.json", "env_config.json"):
        assert json.loads((out / name).read_text())
    # The newest checkpoint is what `evaluate --checkpoint RUN` and `load_policy` use.
    from longhot_mjx.training.checkpoint import load_policy
    from longhot_mjx.training.run import latest_checkpoint

    assert latest_checkpoint(out).name == "update_00000006"
    assert load_policy(latest_checkpoint(out)).info.step == 6


@pytest.mark.slow
def test_time_limit_stops_with_a_checkpoint(tmp_path, capsys):
    out = tmp_path / "run"
    args = [
        "train",
        "--config",
        str(NOMAP),
        "--out",
        str(out),
        *TINY,
        "--max-updates",
        "2",
        "--no-tensorboard",
    ]
    assert main(args) == 0
    log = capsys.readouterr().out
    assert "stopped (max_updates 2) after update 2; checkpoint saved" in log
    assert (out / "checkpoints" / "update_00000002" / "meta.json").is_file()
    assert not (out / "tensorboard").exists()
    assert json.loads((out / "summary.json").read_text())["finished"] is False
    assert os.path.getsize(out / "progress.csv") > 0
    # `evaluate --checkpoint` takes the run folder and uses its newest checkpoint.
    ev = ["evaluate", "--method", "nomap", "--checkpoint", str(out), "--split", "test", "--episodes", "1"]
    assert main([*ev, "--set", "max_steps=5", "--out", str(tmp_path / "ev")]) == 0
    doc = json.loads((tmp_path / "ev" / "metrics.json").read_text())
    assert doc["checkpoint"].endswith("update_00000002") and doc["records"][0]["steps"] == 5
