"""The `longhot` console script: one sub-command per module in `longhot_mjx.commands` (host-only).

Every refusal is one line on stderr, ``longhot COMMAND: error: ...`` naming the argument, file or key at
fault, with exit status 2: argparse's usage errors, the project's `LongHotError`, and the operating
system's refusals (`OSError`: a full disk, a permission) that no earlier check could foresee.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Each entry names a module of `longhot_mjx.commands` that defines `NAME`, `HELP`,
# `add_arguments(parser)` and `run(args) -> int`.
COMMANDS: tuple[str, ...] = ("demo", "generate", "show", "train", "evaluate", "merge", "export")


class _Parser(argparse.ArgumentParser):
    """argparse, with its errors on one line (naming the option) instead of the usage text first."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {one_line(message)} (see {self.prog} --help)\n")


def one_line(text: object) -> str:
    """`text` with its line breaks and runs of spaces as single spaces."""
    return " ".join(str(text).split())


def build_parser() -> argparse.ArgumentParser:
    """Return the top-level parser with every registered sub-command."""
    parser = _Parser(prog="longhot", description="Long-HOT object transport on MuJoCo/MJX.")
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
    from longhot_mjx import provenance

    provenance.commit()  # read now (it is cached): a run names the commit it started from, not a later one
    try:
        return int(args._run(args) or 0)
    except LongHotError as err:
        print(f"longhot {args.command}: error: {one_line(err)}", file=sys.stderr)
        return 2
    except OSError as err:  # the system refused a read or write that the checks could not foresee
        where = f"{err.filename}: " if err.filename else ""
        print(f"longhot {args.command}: error: {where}{one_line(err.strerror or err)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
