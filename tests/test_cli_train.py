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


def _temporaries(folder: Path) -> list[str]:
    """Hidden temporaries of the writers (`files.TEMP_RE`) in `folder`."""
    from longhot_mjx.files import TEMP_RE

    return sorted(p.name for p in folder.iterdir() if TEMP_RE.match(p.name)) if folder.is_dir() else []


def _logged(out: Path) -> int:
    """The last update with a whole row in progress.csv (0 if none)."""
    if not (out / "progress.csv").exists():
        return 0
    text = (out / "progress.csv").read_text()
    rows = list(csv.DictReader(text[: text.rfind("\n") + 1].splitlines()))
    return max((int(float(r["update"])) for r in rows if r.get("update")), default=0)


def _complete(out: Path) -> list[str]:
    """The checkpoints of the run; each must read as a complete checkpoint."""
    from longhot_mjx.training.checkpoint import read_checkpoint_info
    from longhot_mjx.training.run import list_checkpoints

    found = list_checkpoints(out)
    for step, path in found:
        assert read_checkpoint_info(path).step == step, path
    return [p.name for _, p in found]


@pytest.mark.slow
def test_killed_run_resumes_from_its_last_checkpoint(tmp_path, capsys):
    """kill -9 during a checkpoint write, then at a random moment, then a damaged newest checkpoint: each
    resume loses at most one checkpoint interval (the damaged one: it is set aside), removes the killed
    run's temporaries, and the folder ends as one run's."""
    import random

    from envkit import training_subprocess_env

    out, n = tmp_path / "run", 8
    tiny = [*TINY[:3], f"total_env_steps={64 * n}", *TINY[4:]]
    cmd = [sys.executable, "-m", "longhot_mjx.cli", "train", "--out", str(out), "--checkpoint-every", "1"]
    env = training_subprocess_env()

    def start(*args: str) -> subprocess.Popen:
        log = (tmp_path / "log.txt").open("a")
        return subprocess.Popen([*cmd, *args], stdout=log, stderr=subprocess.STDOUT, text=True, env=env)

    def wait_for(proc: subprocess.Popen, ready, what: str) -> None:
        deadline = time.time() + 300
        while not ready():
            assert proc.poll() is None, f"the run ended before {what}: " + (tmp_path / "log.txt").read_text()
            assert time.time() < deadline, f"no {what} within 300 s"
            time.sleep(0.001)

    # 1. Killed while it writes a checkpoint (a second one, so one complete checkpoint is older). On a busy
    #    machine the watcher may see the write too late; then the run is resumed and killed at the next.
    ckpts = out / "checkpoints"
    for attempt in range(3):
        args = ("--config", str(NOMAP), *tiny) if attempt == 0 else ("--resume",)
        proc = start(*args, "--keep", "2")
        try:
            wait_for(proc, lambda: _logged(out) >= 2 and _temporaries(ckpts), "checkpoint write")
        finally:
            proc.send_signal(signal.SIGKILL)  # a crash: no chance to save or clean anything
            proc.wait()
        stale = _temporaries(ckpts)
        if stale:
            break
    else:
        pytest.fail("three kills came after the checkpoint writes; the test proves nothing")
    killed_at = _logged(out)
    newest = int(_complete(out)[-1].split("_")[1])
    assert killed_at < n and newest >= killed_at - 1  # the checkpoint being written is the one lost

    # Refusals first: a second run into the folder, and a resume with another config.
    assert main(["train", "--config", str(NOMAP), "--out", str(out), *tiny]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert main(["train", "--config", str(NOMAP), "--out", str(out), *tiny, "lr=1e-3", "--resume"]) == 2
    assert "differing keys: ['lr']" in capsys.readouterr().err
    assert _temporaries(ckpts) == stale  # a refused resume leaves the folder as it was

    # 2. Resumed from the folder alone, and killed at a random moment after a few updates.
    (tmp_path / "log.txt").write_text("")
    proc = start("--resume", "--keep", "2")
    try:
        wait_for(proc, lambda: _logged(out) >= killed_at + 1, "update after the resume")
        until = time.time() + random.Random(0).uniform(0.0, 1.5)
        while time.time() < until and _logged(out) < n - 2:  # a random moment, before the run ends
            time.sleep(0.005)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    log = (tmp_path / "log.txt").read_text()
    assert f"resumed at update {newest}" in log and f"removed {len(stale)} temporary" in log
    killed_at = _logged(out)
    assert killed_at < n, "the run finished before it was killed; the test proves nothing"
    names = _complete(out)
    assert len(names) <= 3 and int(names[-1].split("_")[1]) >= killed_at - 1  # <= one interval lost

    # 3. The newest checkpoint damaged: set aside, the run resumes from the one before.
    newest = ckpts / names[-1]
    for f in (newest / "params").rglob("*"):
        if f.is_file() and f.stat().st_size > 200:
            f.write_bytes(b"\0garbage")
    (tmp_path / "log.txt").write_text("")
    assert start("--resume").wait(timeout=600) == 0  # compiled by the first run: the cache has it
    printed = (tmp_path / "log.txt").read_text()
    resumed = int(names[-2].split("_")[1])
    assert f"{names[-1]} cannot be read, set aside as {names[-1]}.corrupt" in printed
    assert f"resumed at update {resumed}" in printed
    assert f"update {resumed + 1}/{n}" in printed and f"update {resumed}/{n}" not in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["updates"] == n and summary["finished"] and summary["env_steps"] == n * 64
    # One curve: the rows logged after the checkpoint a run resumed from are replaced, none repeated.
    rows = _rows(out / "progress.csv")
    assert [int(float(r["update"])) for r in rows] == list(range(1, n + 1))
    assert all(float(r["env_steps"]) == 64 * int(float(r["update"])) for r in rows)
    assert any((out / "tensorboard").iterdir())
    for name in ("train_config.json", "env_config.json"):
        assert json.loads((out / name).read_text())
    assert not _temporaries(out) and not _temporaries(ckpts)
    assert (ckpts / f"{names[-1]}.corrupt").is_dir()  # kept for a look, no longer a checkpoint
    # The newest checkpoint is what `evaluate --checkpoint RUN` and `load_policy` use.
    from longhot_mjx.training.checkpoint import load_policy
    from longhot_mjx.training.run import latest_checkpoint

    assert latest_checkpoint(out).name == f"update_{n:08d}"
    assert load_policy(latest_checkpoint(out)).info.step == n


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
