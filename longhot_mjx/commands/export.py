"""`longhot export`: a policy-only copy of a checkpoint, for shipping and evaluation (host-only).

Drops the optimiser state (about two thirds of a PPO checkpoint); the copy evaluates exactly like the
original but a run cannot resume from it. `--checkpoint` may name a run folder (its newest checkpoint).
`--out` must be new or an empty folder, and may not be, hold or lie inside the checkpoint; `--force`
replaces a previous export there (a folder holding a policy-only checkpoint and nothing else), never
anything else.
"""

from __future__ import annotations

import argparse

NAME = "export"
HELP = "Write a policy-only copy (no optimiser state) of a checkpoint or of a run's newest checkpoint."


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--checkpoint", required=True, help="checkpoint folder, or a run folder for its newest"
    )
    parser.add_argument("--out", required=True, help="new (or empty) folder for the policy-only checkpoint")
    parser.add_argument(
        "--force", action="store_true", help="replace a previous export at --out (nothing else is replaced)"
    )
    parser.add_argument(
        "--dtype",
        choices=("float32", "float16"),
        default="float32",
        help="store the parameters as float16 (half the size; loaded back as float32)",
    )


def run(args: argparse.Namespace) -> int:
    from longhot_mjx.commands.common import check_out
    from longhot_mjx.training.checkpoint import export_policy, read_checkpoint_info
    from longhot_mjx.training.run import latest_checkpoint

    check_out(args.out)
    src = latest_checkpoint(args.checkpoint)
    out = export_policy(src, args.out, args.dtype, force=args.force)
    info = read_checkpoint_info(out)
    size = sum(f.stat().st_size for f in out.rglob("*") if f.is_file())
    print(
        f"wrote {out}: {info.agent}, update {info.step} ({info.env_steps:,} env steps), "
        f"{size / 1e6:.1f} MB, policy only, {info.params_dtype} parameters"
    )
    return 0
