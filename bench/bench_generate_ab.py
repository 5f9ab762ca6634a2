"""Benchmark: `longhot generate` of this tree against another checkout, alternating, in one run (host-only).

    git archive 5febb07 | tar -x -C BASE_DIR
    python bench/bench_generate_ab.py --baseline BASE_DIR --rounds 2 --out results/bench_generate_ab.jsonl

Each round runs ``longhot generate --split test --level default --episodes N --workers 2`` (sampling,
writing and validating the file) with the baseline's code, then with this tree's, each in a fresh process
with PYTHONPATH pointing at its tree and the output in a temporary folder, so that both meet the same load
of the machine. Prints each run's wall time as the command reports it (sampling + validation) and the
ratio of the sums, and the same for CPU seconds (the command's and its workers'), and appends one JSON line
per run to `--out`.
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", required=True, type=Path, help="a checkout of the code to compare with")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    if not (args.baseline / "longhot_mjx" / "cli.py").is_file():
        print(f"bench_generate_ab: error: {args.baseline} holds no longhot_mjx checkout", file=sys.stderr)
        return 2
    sums = {"baseline": 0.0, "this": 0.0}
    cpu = {"baseline": 0.0, "this": 0.0}
    machine = {"cpu": provenance.cpu_model(), "commit": provenance.commit()}
    for r in range(args.rounds):
        for name, tree in (("baseline", args.baseline.resolve()), ("this", HERE)):
            row = {"round": r, "code": name}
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
