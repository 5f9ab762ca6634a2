"""`longhot train`: recurrent PPO of a flat agent or the object-nav policy into a run folder (host-only)."""

from __future__ import annotations

import argparse
import math

from longhot_mjx.commands.common import non_negative, positive

_positive = positive

NAME = "train"
HELP = (
    "Train an agent with recurrent PPO from a configs/train/*.yaml file and KEY=VALUE overrides; logs, "
    "checkpoints and --resume in the --out folder."
)


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive finite number, got {text!r}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--config", default=None, help="train config YAML (with --resume: default the run's)")
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="dotted config overrides")
    parser.add_argument("--out", required=True, help="run folder (configs, progress.csv, checkpoints/)")
    parser.add_argument(
        "--resume", action="store_true", help="continue the run in --out from its last checkpoint"
    )
    parser.add_argument("--checkpoint-every", type=_positive, default=50, help="updates between checkpoints")
    parser.add_argument("--keep", type=_positive, default=3, help="checkpoints kept (newest)")
    parser.add_argument("--log-every", type=_positive, default=1, help="updates between progress lines")
    parser.add_argument("--max-updates", type=_positive, default=None, help="stop after this many updates")
    parser.add_argument(
        "--time-limit",
        type=_positive_float,
        default=None,
        help="stop (with a checkpoint) after this many seconds",
    )
    parser.add_argument("--devices", type=_positive, default=None, help="local devices to use (default: all)")
    parser.add_argument("--no-tensorboard", action="store_true", help="write no TensorBoard events")
    parser.add_argument(
        "--workers", type=_positive, default=1, help="host processes sampling episodes and building fields"
    )
    group = parser.add_argument_group(
        "several processes (hosts)",
        "one `longhot train` per process with the same arguments; the worlds are split over every device of "
        "every process and process 0 writes --out, which all of them must see",
    )
    group.add_argument(
        "--distributed",
        action="store_true",
        help="join a jax.distributed run (cluster detected by JAX: SLURM, Open MPI, ...; or given below)",
    )
    group.add_argument("--coordinator", default=None, metavar="HOST:PORT", help="process 0's address")
    group.add_argument("--num-processes", type=_positive, default=None, help="processes in the run")
    group.add_argument("--process-id", type=non_negative, default=None, help="this process's index, from 0")


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from longhot_mjx.commands.common import check_out
    from longhot_mjx.errors import ConfigError
    from longhot_mjx.training.run import run_training, saved_train_config
    from longhot_mjx.training.train_config import load_train_config

    check_out(args.out)
    if args.config is None:
        if not args.resume:
            raise ConfigError("--config is required (except with --resume, which reuses the run's config)")
        saved_train_config(args.out)  # names the problem if --out is not a run folder
        config = load_train_config(Path(args.out) / "train_config.json", args.overrides)  # JSON is YAML
    else:
        config = load_train_config(args.config, args.overrides)
    if args.distributed or args.coordinator or args.num_processes or args.process_id is not None:
        from longhot_mjx.training.distributed import initialize

        initialize(args.coordinator, args.num_processes, args.process_id)
    summary = run_training(
        config,
        args.out,
        resume=args.resume,
        checkpoint_every=args.checkpoint_every,
        keep=args.keep,
        log_every=args.log_every,
        max_updates=args.max_updates,
        time_limit=args.time_limit,
        devices=args.devices,
        tensorboard=not args.no_tensorboard,
        workers=args.workers,
    )
    from longhot_mjx.training.distributed import is_primary

    if not is_primary():
        return 0  # process 0 reports for the run
    rate = summary["steps_per_second"]
    print(
        f"{summary['agent']}: {summary['updates']}/{summary['num_updates']} updates, "
        f"{summary['env_steps'] / 1e6:.2f}M env steps"
        + (f", median {rate / 1e3:.1f}K env steps/s" if rate else "")
        + f"; run folder {args.out}"
    )
    return 0
