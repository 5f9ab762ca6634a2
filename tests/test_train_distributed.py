"""`longhot train` over two processes (`jax.distributed`, gloo on CPU) follows the one-process run on two
devices, process 0 alone writes the run folder, and a two-process run resumes from its checkpoint."""

from __future__ import annotations

import csv
import json
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from envkit import training_subprocess_env
from test_cli_train import NOMAP, TINY

# Columns that are not timings: they must agree between the runs.
TIMING = {"steps_per_second", "wall_time"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def _train(out: Path, processes: int, *extra: str) -> list[str]:
    """Run `longhot train` on the tiny NoMap config in `processes` processes of 2 // processes CPU devices
    each (2 devices in all); returns each process's output."""
    env = training_subprocess_env(devices=2 // processes)
    cmd = [sys.executable, "-m", "longhot_mjx.cli", "train", "--out", str(out), "--no-tensorboard", *extra]
    if processes > 1:
        cmd += ["--coordinator", f"localhost:{_free_port()}", "--num-processes", str(processes)]
    procs = [
        subprocess.Popen(
            cmd + (["--process-id", str(i)] if processes > 1 else []),
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for i in range(processes)
    ]
    logs = []
    try:
        for p in procs:
            logs.append(p.communicate(timeout=420)[0])
    finally:  # a process that failed or hung leaves none behind
        for p in procs:
            if p.poll() is None:
                p.kill()
    for p, log in zip(procs, logs, strict=True):
        assert p.returncode == 0, log[-3000:]
    return logs


def _rows(path: Path) -> list[dict[str, float]]:
    with path.open(newline="") as f:
        return [{k: float(v) for k, v in r.items() if k not in TIMING and v} for r in csv.DictReader(f)]


def _params(path: Path) -> list[np.ndarray]:
    import jax

    from longhot_mjx.training.checkpoint import load_policy

    return [np.asarray(x) for x in jax.tree.leaves(load_policy(path).params)]


@pytest.mark.slow
def test_two_processes_match_one_and_resume(tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    _train(one, 1, "--config", str(NOMAP), *TINY, "--max-updates", "3")
    first = _train(two, 2, "--config", str(NOMAP), *TINY, "--max-updates", "3")
    assert "in 2 processes" in first[0] and "update 1/6" in first[0]
    # Process 1 writes nothing and prints no progress: process 0 speaks for the run.
    assert "update" not in first[1]
    assert sorted(p.name for p in two.iterdir()) == sorted(p.name for p in one.iterdir())

    a, b = _rows(one / "progress.csv"), _rows(two / "progress.csv")
    assert [r["update"] for r in b] == [1, 2, 3]
    for ra, rb in zip(a, b, strict=True):
        assert ra.keys() == rb.keys()
        for k in ra:
            assert abs(ra[k] - rb[k]) <= 1e-4 * max(1.0, abs(ra[k])), (k, ra[k], rb[k])
    ckpt = Path("checkpoints") / "update_00000003"
    for pa, pb in zip(_params(one / ckpt), _params(two / ckpt), strict=True):
        np.testing.assert_allclose(pa, pb, atol=1e-5)

    # Both processes resume from process 0's checkpoint and finish the run.
    second = _train(two, 2, "--resume")
    assert "resumed at update 3" in second[0]
    summary = json.loads((two / "summary.json").read_text())
    assert (summary["processes"], summary["devices"], summary["updates"]) == (2, 2, 6)
    assert summary["finished"]
    assert [r["update"] for r in _rows(two / "progress.csv")] == [1, 2, 3, 4, 5, 6]
    assert sorted(p.name for p in (two / "checkpoints").iterdir()) == ["update_00000003", "update_00000006"]


def test_partial_process_arguments_are_refused(tmp_path, capsys):
    from longhot_mjx.cli import main

    out = tmp_path / "run"
    assert main(["train", "--config", str(NOMAP), "--out", str(out), "--num-processes", "2"]) == 2
    assert "go together" in capsys.readouterr().err
    assert not out.exists()
