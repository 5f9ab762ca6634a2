"""What the sub-commands share: argument types and the checks of where their output goes (host-only).

The argument types turn a bad value into argparse's one-line error naming the option (``--seed: must be
in 0..4294967295, got -1``). `check_out` and `check_file` run before a command does any work, so a
folder that cannot be written, a file where a folder must be, or a foreign file at an output's name stops
it at once instead of after an evaluation.
"""

from __future__ import annotations

import argparse
import math
import os
from collections.abc import Callable
from pathlib import Path

from longhot_mjx.files import check_output_folder, check_replaceable, looks_like_json_object, starts_with

#: Seeds are 32-bit everywhere (numpy's and JAX's keys); a larger one would alias a smaller one.
MAX_SEED = 2**32 - 1
#: Keys every metrics.json has: the file `evaluate` and `merge` may replace.
METRICS_KEYS = ("method", "episodes", "records")
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def positive(text: str) -> int:
    """An integer >= 1."""
    v = _integer(text)
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text}")
    return v


def non_negative(text: str) -> int:
    """An integer >= 0."""
    v = _integer(text)
    if v < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text}")
    return v


def seed(text: str) -> int:
    """A seed: an integer in 0..`MAX_SEED`."""
    v = _integer(text)
    if not 0 <= v <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be in 0..{MAX_SEED}, got {text}")
    return v


def int_in(lo: int, hi: int) -> Callable[[str], int]:
    """The type of an integer in lo..hi."""

    def parse(text: str) -> int:
        v = _integer(text)
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"must be in {lo}..{hi}, got {text}")
        return v

    return parse


def number_in(lo: float, hi: float, low_open: bool = False) -> Callable[[str], float]:
    """The type of a finite number in [lo, hi] (lo excluded with `low_open`)."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        if not math.isfinite(v) or v > hi or (v <= lo if low_open else v < lo):
            span = f"{'(' if low_open else '['}{lo:g}, {hi:g}]"
            raise argparse.ArgumentTypeError(f"must be a number in {span}, got {text}")
        return v

    return parse


def check_out(path: str | os.PathLike, flag: str = "--out") -> Path:
    """`files.check_output_folder`: the output folder can be made or written here (nothing is created)."""
    return check_output_folder(path, flag)


def check_metrics_file(path: str | os.PathLike) -> Path:
    """A metrics.json may go to `path`: nothing there, or a metrics document (which it replaces)."""
    return check_replaceable(path, "metrics document", looks_like_json_object(METRICS_KEYS))


def check_png(path: str | os.PathLike) -> Path:
    """A picture may go to `path`: nothing there, or a PNG file (which it replaces)."""
    return check_replaceable(path, "PNG picture", starts_with(PNG_MAGIC))


def check_dataset_file(path: str | os.PathLike) -> Path:
    """An episode file may go to `path`: nothing there, or a gzip file (which it replaces)."""
    from longhot_mjx.scenes.dataset import is_dataset_file

    return check_replaceable(path, "episode file", is_dataset_file)
