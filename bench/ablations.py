"""HTP's ablations over K = 4..8 targets: a grid of `longhot evaluate` runs, then their table and figure.

Each cell of the grid is one ablation (a set of ``--set htp.KEY=VALUE`` switches of `HTPConfig`, listed in
`ABLATIONS`) at one K: ``longhot evaluate --method METHOD --split test --level default --objects K
--episodes N --seed S --set htp...`` into ``OUT/<ablation>_k<K>/metrics.json``. A cell whose metrics.json
exists is finished and skipped (a run writes it only at its end), so an interrupted grid resumes where it
stopped; a finished cell of another method, N, split, level or seed is refused rather than mixed in.

The paper's ablations (its supplement's figure, 250 test episodes, policies trained at K = 4): ``htp`` (no
ablation), ``no_graph``, ``random_closeness``, ``random_exploration``, ``random_nav_50``. Ours: each
addition to NearestFrontier that the paper does not have switched off (``no_revisit``, ``no_sweep``,
``no_wander``, ``no_failed_drop``, ``no_anti_dither``, ``representatives``), and all of them at once
(``paper_nearest_frontier``).

The report (``--report``, also written after a grid run) reads whatever cells exist: OUT/ablations.md, the
success (and SPL) with 95% CI per ablation and K, "—" for a missing cell, and each cell's command, commit,
machine and wall time; OUT/ablations.png, success and SPL against K per ablation with 95% bands (the
paper's ablations in one column, ours in the other), a line broken where a cell is missing.

    python bench/ablations.py [--method htp-nearest-frontier] [--episodes 250] [--objects 4 5 6 7 8]
        [--ablations htp no_graph ...] [--processes P] [--batch B] [--seed 0] [--out results/ablations]
        [--dry-run] [--report]
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

#: Our additions to NearestFrontier, each switched off (`HTPConfig`'s docstring gives the "off" values).
_OURS: dict[str, tuple[str, tuple[str, ...]]] = {
    "no_revisit": ("no revisit when explored", ("revisit_when_explored=false",)),
    "no_sweep": ("no sweep", ("sweep_radius=null",)),
    "no_wander": ("no wander, no look-around", ("wander=false", "look_around_steps=0")),
    "no_failed_drop": ("goal not silenced after a failed drop", ("failed_drop_radius=0",)),
    "no_anti_dither": (
        "no anti-dither, no switch margin",
        ("undither=false", "frontier_switch_margin=0", "score_switch_margin=0"),
    ),
    "representatives": ("representative frontiers only", ("frontier_candidates=representatives",)),
}

#: name -> (label, HTPConfig overrides, group): the grid's rows, in the table's order.
ABLATIONS: dict[str, tuple[str, tuple[str, ...], str]] = {
    "htp": ("HTP (no ablation)", (), "paper"),
    "no_graph": ("w/o graph", ("graph_memory=false",), "paper"),
    "random_closeness": ("random closeness", ("random_closeness=true",), "paper"),
    "random_exploration": ("random exploration", ("random_exploration=true",), "paper"),
    "random_nav_50": ("random object-nav 50%", ("random_nav_fraction=0.5",), "paper"),
    **{name: (label, sets, "ours") for name, (label, sets) in _OURS.items()},
    "paper_nearest_frontier": (
        "none of our additions",
        tuple(s for _, sets in _OURS.values() for s in sets),
        "ours",
    ),
}
#: The paper's numbers of objects.
OBJECTS = (4, 5, 6, 7, 8)
#: What a finished cell must share with the grid asked for (``source`` keys of metrics.json).
_SOURCE_KEYS = ("split", "level", "episodes", "objects", "seed")


class GridError(Exception):
    """A grid that cannot run or be reported as asked (one line)."""


@dataclass(frozen=True)
class Cell:
    """One run of the grid: ablation `name` at K = `objects`."""

    name: str
    objects: int

    @property
    def folder(self) -> str:
        return f"{self.name}_k{self.objects}"


def grid(names: Sequence[str], objects: Sequence[int]) -> list[Cell]:
    """The cells of ablations `names` x K in `objects`, ablation-major; unknown names are refused."""
    unknown = [n for n in names if n not in ABLATIONS]
    if unknown:
        raise GridError(f"unknown ablation {unknown[0]!r}; known: {', '.join(ABLATIONS)}")
    bad = [k for k in objects if not 1 <= int(k) <= 8]
    if bad:
        raise GridError(f"--objects must be 1..8 targets, got {bad[0]}")
    return [Cell(n, int(k)) for n in dict.fromkeys(names) for k in dict.fromkeys(objects)]


def evaluate_args(cell: Cell, args: argparse.Namespace, out: Path) -> list[str]:
    """The ``longhot evaluate`` arguments of `cell` (after ``longhot``)."""
    argv = [
        "evaluate",
        "--method",
        args.method,
        "--split",
        args.split,
        "--level",
        args.level,
        "--objects",
        str(cell.objects),
        "--episodes",
        str(args.episodes),
        "--seed",
        str(args.seed),
        "--batch",
        str(args.batch),
        "--out",
        str(out / cell.folder),
    ]
    if args.processes is not None:
        argv += ["--processes", str(args.processes)]
    for flag in ("checkpoint", "closeness", "exploration"):
        if getattr(args, flag) is not None:
            argv += [f"--{flag}", getattr(args, flag)]
    for setting in ABLATIONS[cell.name][1]:
        argv += ["--set", f"htp.{setting}"]
    return argv


def read_cell(path: Path) -> dict | None:
    """The metrics document of a cell, or None when the cell has not finished (no metrics.json)."""
    file = path / "metrics.json"
    if not file.is_file():
        return None
    try:
        doc = json.loads(file.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise GridError(f"{file}: not a readable metrics.json ({err})") from None
    if not isinstance(doc, dict) or not all(k in doc for k in ("method", "episodes", "success", "spl")):
        raise GridError(f"{file}: not a metrics.json of `longhot evaluate`")
    return doc


def check_finished(cell: Cell, doc: dict, args: argparse.Namespace, path: Path) -> None:
    """Refuse a finished cell that is not the run asked for (another method, N, split, level, seed)."""
    source = doc.get("source") or {}
    wanted = {
        "split": args.split,
        "level": args.level,
        "episodes": args.episodes,
        "objects": cell.objects,
        "seed": args.seed,
    }
    if doc.get("method") != args.method:
        raise GridError(f"{path}: a finished cell of method {doc.get('method')!r}, not {args.method!r}")
    for key in _SOURCE_KEYS:
        if source.get(key) != wanted[key]:
            raise GridError(
                f"{path}: a finished cell with {key}={source.get(key)!r}, not {wanted[key]!r} "
                "(move it away or pick another --out)"
            )
    words = shlex.split(doc.get("command") or "")
    sets = sorted(value for flag, value in zip(words, words[1:], strict=False) if flag == "--set")
    if sets != sorted(f"htp.{s}" for s in ABLATIONS[cell.name][1]):
        raise GridError(f"{path}: a finished cell with other --set switches than {cell.name!r}'s")


def run_grid(args: argparse.Namespace, cells: Sequence[Cell], out: Path, runner=subprocess.run) -> list[Cell]:
    """Run every unfinished cell in order (finished ones are checked and skipped); the cells run."""
    todo = []
    for cell in cells:
        doc = read_cell(out / cell.folder)
        if doc is None:
            todo.append(cell)
        else:
            check_finished(cell, doc, args, out / cell.folder)
    for i, cell in enumerate(todo):
        argv = evaluate_args(cell, args, out)
        print(f"[{i + 1}/{len(todo)}] longhot {shlex.join(argv)}", flush=True)
        if args.dry_run:
            continue
        t0 = time.perf_counter()
        done = runner([sys.executable, "-m", "longhot_mjx.cli", *argv], check=False)
        if done.returncode != 0:
            raise GridError(f"cell {cell.folder} failed (exit {done.returncode}); finished cells are kept")
        print(f"    {cell.folder}: {time.perf_counter() - t0:.0f} s", flush=True)
    return todo


# -- the report -----------------------------------------------------------------------------------------


def collect(out: Path, names: Sequence[str], objects: Sequence[int]) -> dict[Cell, dict]:
    """The finished cells of ablations `names` x `objects` under `out`."""
    found = {}
    for cell in grid(names, objects):
        doc = read_cell(out / cell.folder)
        if doc is not None:
            found[cell] = doc
    return found


def _pct(doc: dict, key: str) -> str:
    m, (lo, hi) = doc[key]["mean"], doc[key]["ci95"]
    return f"{100 * m:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def markdown(found: dict[Cell, dict], names: Sequence[str], objects: Sequence[int]) -> str:
    """The report's markdown: success and SPL per ablation x K, then each cell's provenance."""
    lines = ["# HTP ablations against the number of targets K", ""]
    methods = sorted({d["method"] for d in found.values()})
    episodes = sorted({int(d["episodes"]) for d in found.values()})
    lines.append(
        f"Method {', '.join(methods) or '—'}; episodes per cell {', '.join(map(str, episodes)) or '—'}; "
        f"{len(found)} of {len(names) * len(objects)} cells finished (— : not run yet). Mean [95% CI], %."
    )
    for key, title in (("success", "Success"), ("spl", "SPL")):
        header = "| Ablation | switches | " + " | ".join(f"K={k}" for k in objects) + " |"
        lines += ["", f"## {title}", "", header]
        lines.append("|---|---|" + "---|" * len(objects))
        for name in names:
            label, sets, _ = ABLATIONS[name]
            cells = [_pct(found[c], key) if (c := Cell(name, k)) in found else "—" for k in objects]
            switches = ", ".join(f"`{s}`" for s in sets) or "(defaults)"
            lines.append(f"| {label} (`{name}`) | {switches} | " + " | ".join(cells) + " |")
    commits = sorted({str(d.get("commit", "?")) for d in found.values()})
    lines += ["", "## Cells", ""]
    if len(commits) > 1:
        lines += [f"The cells ran at {len(commits)} commits: {', '.join(commits)}.", ""]
    for cell in grid(names, objects):
        doc = found.get(cell)
        if doc is None:
            lines.append(f"- `{cell.folder}`: not run")
            continue
        secs = f", {doc['seconds']:.0f} s" if "seconds" in doc else ""
        lines.append(
            f"- `{cell.folder}`: `{doc.get('command', '?')}` at {doc.get('commit', '?')}, "
            f"{doc.get('device', '?')}{secs}"
        )
    return "\n".join(lines) + "\n"


def figure(found: dict[Cell, dict], names: Sequence[str], objects: Sequence[int], footer: Sequence[str]):
    """uint8 RGB picture: success (top) and SPL (bottom) against K, the paper's ablations (left) and ours
    (right), 95% bands; a missing cell breaks its line, an ablation with no cell is left out."""
    from longhot_mjx.viz.curves import Series, draw_lines, with_footer

    ks = np.asarray(objects, float)
    rows = []
    for key, title in (("success", "Success"), ("spl", "SPL")):
        panels = []
        for group, heading in (("paper", "the paper's ablations"), ("ours", "our additions off")):
            series = []
            for name in names:
                label, _, g = ABLATIONS[name]
                if g != group and name != "htp":
                    continue
                docs = [found.get(Cell(name, k)) for k in objects]
                if not any(docs):
                    continue
                y = np.array([100 * d[key]["mean"] if d else np.nan for d in docs])
                lo = np.array([100 * d[key]["ci95"][0] if d else np.nan for d in docs])
                hi = np.array([100 * d[key]["ci95"][1] if d else np.nan for d in docs])
                missing = sum(d is None for d in docs)
                shown = label + (f" ({missing} missing)" if missing else "")
                series.append(Series(shown, ks, y, (lo, hi)))
            if series:
                img = draw_lines(
                    series,
                    title=f"{title} (%): {heading}",
                    xlabel="K (targets)",
                    ylabel=title,
                    ylim=(0.0, 100.0),
                    size=(600, 420),
                    xticks=objects,
                )
            else:
                img = draw_lines(
                    [Series("no cell yet", ks, np.zeros(len(ks)))],
                    title=f"{title} (%): {heading}",
                    xlabel="K (targets)",
                    ylim=(0.0, 100.0),
                    size=(600, 420),
                    xticks=objects,
                )
            panels.append(img)
        rows.append(np.concatenate(panels, axis=1))
    return with_footer(np.concatenate(rows, axis=0), footer)


def report(
    args: argparse.Namespace, names: Sequence[str], out: Path, argv: Sequence[str]
) -> tuple[Path, Path]:
    """Write OUT/ablations.md and OUT/ablations.png from the finished cells."""
    from longhot_mjx.files import write_text
    from longhot_mjx.provenance import commit, cpu_model
    from longhot_mjx.viz.curves import write_png

    found = collect(out, names, args.objects)
    command = "python bench/ablations.py " + shlex.join(argv)
    text = markdown(found, names, args.objects)
    text += f"\nReport written by `{command}` at {commit()} on {cpu_model()}.\n"
    md = write_text(out / "ablations.md", text)
    devices = sorted({d.get("device", "?") for d in found.values()})
    lines = [command[i : i + 150] for i in range(0, len(command), 150)]
    footer = [*lines, f"report at {commit()}; cells run on {'; '.join(devices) or '-'}"]
    png = out / "ablations.png"
    write_png(png, figure(found, names, args.objects, footer))
    return md, png


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="python bench/ablations.py", description=__doc__.split("\n")[0])
    ap.add_argument("--method", default="htp-nearest-frontier", help="an htp-* method of `longhot evaluate`")
    ap.add_argument("--episodes", type=int, default=250, help="first N test episodes per cell (paper: 250)")
    ap.add_argument("--objects", type=int, nargs="+", default=list(OBJECTS), help="values of K")
    ap.add_argument("--ablations", nargs="+", default=list(ABLATIONS), help="rows of the grid")
    ap.add_argument("--split", default="test")
    ap.add_argument("--level", default="default")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch", type=int, default=16, help="worlds stepped together (longhot evaluate)")
    ap.add_argument("--processes", type=int, default=None, help="agent processes (longhot evaluate)")
    ap.add_argument("--checkpoint", default=None, help="object-nav checkpoint (default: the shipped one)")
    ap.add_argument("--closeness", default=None, help="F_O checkpoint (default: the shipped one)")
    ap.add_argument("--exploration", default=None, help="F_E checkpoint (htp-cnn*; default: shipped)")
    ap.add_argument("--out", default="results/ablations", help="folder of the cells, table and figure")
    ap.add_argument("--dry-run", action="store_true", help="print the cells' commands, run nothing")
    ap.add_argument("--report", action="store_true", help="only write the table and figure")
    args = ap.parse_args(argv)
    try:
        if args.episodes < 1 or args.batch < 1:
            raise GridError("--episodes and --batch must be >= 1")
        if not args.method.startswith("htp-") or args.method.endswith("-multion"):
            raise GridError(f"--method must be an htp-* transport method, got {args.method!r}")
        cells = grid(args.ablations, args.objects)
        out = Path(args.out)
        if not args.report:
            run_grid(args, cells, out)
            if args.dry_run:
                return 0
        md, png = report(args, args.ablations, out, argv)
    except GridError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    print(f"wrote {md} and {png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
