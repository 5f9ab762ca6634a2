"""Time of the HTP agents alone: every `HTPAgent.step` of an in-process evaluation loop, timed one by one.

Runs `evaluation.htp.evaluate_htp_pool` with the agents in this process on default test episodes cut at
``--steps`` steps and reports the agents' total seconds, the per-step distribution (ms), and what a loop
that waits for the slowest of P processes, each stepping k agents per call, would lose: the mean of the
largest of P sums of k resampled step times over the mean sum (1.0: no loss). JSON lines with the commit
and CPU.

    python bench/bench_htp_agents.py [--method htp-nearest-frontier --checkpoint checkpoints/objectnav
        --closeness checkpoints/closeness_cpu] [--worlds 16] [--steps 300] [--out results.jsonl]
"""

from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

from longhot_mjx import provenance
from longhot_mjx.agents.htp.agent import HTPAgent
from longhot_mjx.env.config import load_env_config
from longhot_mjx.env.pool import build_pool
from longhot_mjx.evaluation.htp import evaluate_htp_pool
from longhot_mjx.evaluation.registry import htp_method, htp_method_names
from longhot_mjx.files import append_json_line
from longhot_mjx.scenes.episodes import sample_episodes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--method", choices=htp_method_names(), default="htp-nearest-frontier")
    ap.add_argument("--checkpoint", default="checkpoints/objectnav")
    ap.add_argument("--closeness", default="checkpoints/closeness_cpu")
    ap.add_argument("--worlds", type=int, default=16)
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--out", default=None, help="append a JSON line here")
    args = ap.parse_args()
    method = htp_method(args.method)
    config = load_env_config(None, ["num_objects=4", f"max_steps={args.steps}"])
    pool = build_pool(sample_episodes("test", "default", args.worlds, 4, 0, 1))

    times: list[float] = []
    step = HTPAgent.step

    def timed(self, obs):
        t0 = time.perf_counter()
        out = step(self, obs)
        times.append(time.perf_counter() - t0)
        return out

    HTPAgent.step = timed  # type: ignore[method-assign]
    try:
        evaluate_htp_pool(
            args.method,
            pool,
            config,
            checkpoint=args.checkpoint if method.needs_checkpoint else None,
            closeness=args.closeness if method.needs_closeness else None,
            batch_size=args.worlds,
        )
    finally:
        HTPAgent.step = step  # type: ignore[method-assign]
    ms = np.asarray(times) * 1e3
    rng = np.random.default_rng(0)
    wait = {}
    for per in (4, 8):
        for procs in (4, 16):
            sums = rng.choice(ms, size=(20000, procs, per)).sum(-1)
            wait[f"{procs}x{per}"] = round(float(sums.max(-1).mean() / sums.mean()), 2)
    row = {
        "method": args.method,
        "worlds": args.worlds,
        "max_steps": args.steps,
        "agent_steps": len(ms),
        "agent_seconds": round(float(ms.sum() / 1e3), 2),
        "ms_mean": round(float(ms.mean()), 2),
        "ms_median": round(float(np.median(ms)), 2),
        "ms_p90": round(float(np.percentile(ms, 90)), 2),
        "ms_p99": round(float(np.percentile(ms, 99)), 2),
        "slowest_of_P_sums_of_k_over_mean": wait,
        "cpu": provenance.cpu_model(),
        "cpus": os.cpu_count(),
        "commit": provenance.commit(),
    }
    print(json.dumps(row), flush=True)
    append_json_line(args.out, row)


if __name__ == "__main__":
    main()
