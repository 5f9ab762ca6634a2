"""The `longhot` console script: one sub-command per module in `longhot_mjx.commands` (host-only)."""

from __future__ import annotations

import argparse
import importlib
import sys

# Each entry names a module of `longhot_mjx.commands` that defines `NAME`, `HELP`,
# `add_arguments(parser)` and `run(args) -> int`.
COMMANDS: tuple[str, ...] = ("demo", "generate", "show", "train", "evaluate", "merge", "export")


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every registered sub-command."""
    parser = argparse.ArgumentParser(prog="longhot", description="Long-HOT object transport on MuJoCo/MJX.")
    sub = parser.add_subparsers(dest="command", required=True)
    for name in COMMANDS:
        module = importlib.import_module(f"longhot_mjx.commands.{name}")
        p = sub.add_parser(module.NAME, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Parse `argv` and run the chosen sub-command; user errors print one line and exit with 2."""
    from longhot_mjx.errors import LongHotError

    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args._argv = argv  # the command line as given, for provenance in results
    try:
        return int(args._run(args) or 0)
    except LongHotError as err:
        print(f"longhot {args.command}: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
