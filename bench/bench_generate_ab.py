"""Benchmark: `longhot generate` of this tree against another checkout, alternating, in one run (host-only).

    git worktree add --detach BASE_DIR 5febb07
    python bench/bench_generate_ab.py --baseline BASE_DIR --rounds 2 --out results/bench_generate_ab.jsonl

Each round runs ``longhot generate --split test --level default --episodes N --workers 2`` (sampling,
writing and validating the file) with the baseline's code, then with this tree's, each in a fresh process
with PYTHONPATH pointing at its tree and the output in a temporary folder, so that both meet the same load
of the machine. Prints each run's wall time as the command reports it (sampling + validation) and the
ratio of the sums, and the same for CPU seconds (the command's and its workers'), and appends one JSON line
per run to `--out`, naming the commit of the code that ran (``code_commit``: the baseline checkout's, read
with git or given by `--baseline-commit`, or this tree's) beside this tree's (``commit``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from longhot_mjx import provenance

HERE = Path(__file__).resolve().parents[1]


def run_once(tree: Path, episodes: int, workers: int) -> dict:
    """One `longhot generate` with the code of `tree`; its reported times."""
    with tempfile.TemporaryDirectory() as out:
        env = dict(os.environ, PYTHONPATH=str(tree), JAX_PLATFORMS="cpu")
        cmd = [sys.executable, "-m", "longhot_mjx.cli", "generate", "--split", "test", "--level", "default"]
        cmd += ["--episodes", str(episodes), "--workers", str(workers), "--out", out, "--no-progress"]
        load = os.getloadavg()[0]
        c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        text = subprocess.run(cmd, cwd=tree, env=env, capture_output=True, text=True, check=True).stdout
        wall = time.perf_counter() - t0
        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    m = re.search(r"sampling ([\d.]+) s, validation ([\d.]+) s, total ([\d.]+) s", text)
    if not m:
        raise RuntimeError(f"unexpected output of {cmd}: {text!r}")
    return {
        "sampling_s": float(m[1]),
        "validation_s": float(m[2]),
        "total_s": float(m[3]),
        "process_s": round(wall, 2),
        # CPU seconds of the command and its worker processes (less sensitive than wall time to other load).
        "cpu_s": round(c1.ru_utime + c1.ru_stime - c0.ru_utime - c0.ru_stime, 1),
        "load_avg_1min_before": round(load, 2),
    }


def tree_commit(tree: Path) -> str | None:
    """The commit checked out at `tree` (git), or None when it is not a git checkout."""
    try:
        cmd = ["git", "rev-parse", "HEAD"]
        out = subprocess.run(cmd, cwd=tree, capture_output=True, text=True, timeout=10)
    except OSError:
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, type=Path, help="a checkout of the code to compare with")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", required=True)
    parser.add_argument("--baseline-commit", help="the baseline's commit, when it is not a git checkout")
    args = parser.parse_args(argv)
    if not (args.baseline / "longhot_mjx" / "cli.py").is_file():
        print(f"bench_generate_ab: error: {args.baseline} holds no longhot_mjx checkout", file=sys.stderr)
        return 2
    base_commit = args.baseline_commit or tree_commit(args.baseline)
    if not base_commit:
        print(
            f"bench_generate_ab: error: {args.baseline} is not a git checkout; name its commit with "
            "--baseline-commit",
            file=sys.stderr,
        )
        return 2
    sums = {"baseline": 0.0, "this": 0.0}
    cpu = {"baseline": 0.0, "this": 0.0}
    machine = {"cpu": provenance.cpu_model(), "commit": provenance.commit()}
    for r in range(args.rounds):
        for name, tree in (("baseline", args.baseline.resolve()), ("this", HERE)):
            code_commit = base_commit if name == "baseline" else machine["commit"]
            row = {"round": r, "code": name, "code_commit": code_commit}
            row.update(run_once(tree, args.episodes, args.workers), episodes=args.episodes, **machine)
            sums[name] += row["total_s"]
            cpu[name] += row["cpu_s"]
            print(json.dumps(row, sort_keys=True))
            with open(args.out, "a", encoding="utf-8") as f:
                f.write(json.dumps(row, sort_keys=True) + "\n")
    print(
        f"total: baseline {sums['baseline']:.1f} s, this tree {sums['this']:.1f} s, "
        f"ratio {sums['this'] / sums['baseline']:.2f}; CPU {cpu['baseline']:.0f} s and {cpu['this']:.0f} s, "
        f"ratio {cpu['this'] / cpu['baseline']:.2f}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
