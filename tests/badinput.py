"""Running bad-input cases of the `longhot` command line in-process, and the report of a whole table.

A case is a command line (with ``{S}`` for the shared sandbox of valid inputs and ``{W}`` for the case's own
folder, its working directory while it runs), an optional set-up that plants files in ``{W}``, and the words
its error must contain. `run_case` calls `longhot_mjx.cli.main` in this process (no new interpreter, and
the compiled programs of earlier cases are reused), catching `SystemExit` and any exception, reading what
is written to stderr both through ``sys.stderr`` and to file descriptor 2 (logging handlers, C++ code), and
compares a listing of both folders before and after. A case passes when the command exits with 2, prints
exactly one line on stderr that starts ``longhot`` and names the problem, raises nothing, and leaves both
folders as they were (no file added, removed or changed; a planted payload that ran would leave ``PWNED``).

``python tests/badinput.py --out results/reliability.md`` runs every case of `badinput_cases.CASES` and writes
the table of results.
"""

from __future__ import annotations

import contextlib
import dataclasses
import io
import json
import os
import re
import shutil
import signal
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Sequence
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: A tiny NoMap run (as tests/test_cli_train.py's): 6 updates of 8 worlds x 8 steps at 16x16.
TINY = [
    "num_envs=8",
    "num_steps=8",
    "num_minibatches=2",
    "total_env_steps=384",
    "num_episodes=2",
    'env_overrides=["resolution=16", "render=true", "oracle_map=none", "max_steps=20"]',
    "network.hidden_size=16",
    "network.visual_features=16",
    "network.cnn_padding=SAME",
]
#: Seconds a case may run before it counts as having started real work.
CASE_LIMIT_S = 60


@dataclasses.dataclass(frozen=True)
class Case:
    """One bad input: the sub-command, what is wrong, the command line, the words the error must contain
    (case-insensitive) and the set-up ``setup(W, S)`` that plants its files."""

    command: str
    kind: str
    argv: tuple[str, ...]
    expect: str
    setup: Callable[[Path, Path], None] | None = None


@dataclasses.dataclass
class Result:
    case: Case
    code: int | None
    stderr: str
    error: str | None  # an exception that escaped `main` (a traceback)
    leftovers: list[str]
    seconds: float

    @property
    def one_line(self) -> bool:
        lines = self.stderr.strip().splitlines()
        return len(lines) == 1 and lines[0].startswith("longhot")

    @property
    def names_problem(self) -> bool:
        return self.case.expect.lower() in self.stderr.lower()

    @property
    def traceback(self) -> bool:
        return self.error is not None or "Traceback (most recent call last)" in self.stderr

    @property
    def clear(self) -> bool:
        return self.code == 2 and self.one_line and self.names_problem and not self.traceback

    @property
    def ok(self) -> bool:
        return self.clear and not self.leftovers

    def describe(self) -> str:
        what = self.error or self.stderr.strip()
        return f"[{self.case.command}] {self.case.kind}: exit {self.code}, leftovers {self.leftovers}: {what}"


def snapshot(root: Path) -> dict[str, tuple]:
    """Every entry under `root`: files by (size, mtime, mode), folders and links by mode."""
    out: dict[str, tuple] = {}
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            p = Path(folder) / name
            st = p.lstat()
            key = str(p.relative_to(root))
            out[key] = ("dir", st.st_mode) if name in dirs else (st.st_size, st.st_mtime_ns, st.st_mode)
    return out


def _changes(before: dict[str, tuple], after: dict[str, tuple], label: str) -> list[str]:
    keys = sorted(set(before) | set(after))
    return [f"{label}/{k}" for k in keys if before.get(k) != after.get(k)]


class _TooLong(Exception):
    pass


def _alarm(signum, frame):  # noqa: ANN001
    raise _TooLong(f"still running after {CASE_LIMIT_S} s: the input was not refused before the work")


def run_case(case: Case, sandbox: Path, work: Path) -> Result:
    """Run `case` with `work` (a new folder) as its working directory; see the module docstring."""
    from longhot_mjx.cli import main

    work.mkdir(parents=True)
    if case.setup is not None:
        case.setup(work, sandbox)
    before_s, before_w = snapshot(sandbox), snapshot(work)
    argv = [a.replace("{S}", str(sandbox)).replace("{W}", str(work)) for a in case.argv]
    err, out = io.StringIO(), io.StringIO()
    code: int | None = None
    error = None
    cwd = os.getcwd()
    in_main = _is_main_thread()
    old = signal.signal(signal.SIGALRM, _alarm) if in_main else None
    t0 = time.perf_counter()
    with tempfile.TemporaryFile() as raw, _fd_stderr(raw):  # what logging or C++ code write to fd 2
        try:
            os.chdir(work)
            if in_main:
                signal.alarm(CASE_LIMIT_S)
            with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
                try:
                    code = main(argv)
                except SystemExit as exc:
                    code = exc.code if isinstance(exc.code, int) else 1
        except BaseException:  # noqa: BLE001 (anything that escapes is what the suite looks for)
            error = traceback.format_exc().strip().splitlines()[-1]
        finally:
            if in_main:
                signal.alarm(0)
                signal.signal(signal.SIGALRM, old)
            os.chdir(cwd)
            sys.stderr.flush()
        raw.seek(0)
        stray = raw.read().decode(errors="replace")
    seconds = time.perf_counter() - t0
    leftovers = _changes(before_s, snapshot(sandbox), "S") + _changes(before_w, snapshot(work), "W")
    return Result(case, code, err.getvalue() + stray, error, leftovers, seconds)


@contextlib.contextmanager
def _fd_stderr(target):
    """File descriptor 2 pointed at the file `target` for the block."""
    sys.stderr.flush()
    saved = os.dup(2)
    os.dup2(target.fileno(), 2)
    try:
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _is_main_thread() -> bool:
    import threading

    return threading.current_thread() is threading.main_thread()


# -- the sandbox of valid inputs ----------------------------------------------------------------


def make_part(start: int, stop: int, of: int, **changes) -> dict:
    """A metrics document of the part start:stop of an evaluation of `of` episodes, as `longhot evaluate
    --range` writes it (built by the evaluation's own `summarize`), with top-level `changes`."""
    from longhot_mjx.env.config import EnvConfig
    from longhot_mjx.env.metrics import BINARY_METRICS
    from longhot_mjx.evaluation.evaluate import summarize, with_range
    from longhot_mjx.evaluation.rollout import RECORD_KEYS

    records = []
    for i in range(start, stop):
        rec = {"episode_id": f"test-default-k4-s0-{i:05d}", "scene_id": f"standard-{2000 + i:05d}"}
        rec.update({k: (float(i % 2) if k in BINARY_METRICS else 0.25 + 0.1 * i) for k in RECORD_KEYS})
        rec.update(steps=float(100 + i), g_pl=20.0 + i, g_ref=15.0 + i)
        records.append(rec)
    source = with_range({"episodes_file": "eps.json.gz"}, of, (start, stop))
    doc = summarize("scripted", records, EnvConfig(), source=source, seconds=1.5)
    recs = doc.pop("records")
    doc["settings"] = {"seed": 0, "batch": 1, "episodes_sha256": "0" * 64}
    doc.update(records=recs, command=f"longhot evaluate --range {start}:{stop}")
    doc.update(changes)
    return doc


def build_sandbox(root: Path) -> Path:
    """Valid inputs every case may read (and none may change): episode files, checkpoints, a run folder
    with a resumable checkpoint, a train config and metrics parts."""
    from longhot_mjx.agents.networks import random_params
    from longhot_mjx.config import save_config_json
    from longhot_mjx.files import write_json
    from longhot_mjx.scenes.dataset import meta_for, save_dataset
    from longhot_mjx.scenes.episodes import sample_episodes
    from longhot_mjx.training.checkpoint import save_checkpoint
    from longhot_mjx.training.ppo import load_task_config, load_train_config, make_optimizer

    s = root / "S"
    s.mkdir(parents=True)
    for name, n, k in (("eps", 2, 4), ("eps_k2", 1, 2)):
        eps = sample_episodes("test", "default", n, k, seed=0)
        save_dataset(s / f"{name}.json.gz", eps, meta_for(eps, "test", "default", k, 0))
    for name in ("nomap", "closeness_cpu", "objectnav", "exploration_cpu"):
        shutil.copytree(REPO / "checkpoints" / name, s / name)
    shutil.copy(REPO / "configs" / "train" / "nomap.yaml", s / "nomap.yaml")
    config = load_train_config(s / "nomap.yaml", TINY)
    env = load_task_config(config)
    params = random_params("nomap", config.network, env, seed=0)
    opt_state = make_optimizer(config).init(params)
    run = s / "run"
    save_config_json(config, run / "train_config.json")
    save_config_json(env, run / "env_config.json")
    save_checkpoint(run / "checkpoints" / "update_00000001", params, opt_state, 1, config, env)
    (run / "progress.csv").write_text("update,env_steps\n1,64\n")
    write_json(s / "a" / "metrics.json", make_part(0, 1, 2))
    write_json(s / "b" / "metrics.json", make_part(1, 2, 2))
    whole = make_part(0, 2, 2)
    whole["source"] = {"episodes_file": "eps.json.gz"}
    write_json(s / "whole" / "metrics.json", whole)
    return s


# -- the report ---------------------------------------------------------------------------------


def run_all(cases: Sequence[Case], root: Path, fresh: bool = False) -> list[Result]:
    """Every case in turn; `fresh`: each with its own copy of the sandbox (for code that may destroy it)."""
    pristine = build_sandbox(root)
    results = []
    for i, case in enumerate(cases):
        sandbox = pristine
        if fresh:
            sandbox = root / "copies" / f"{i:03d}" / "S"
            shutil.copytree(pristine, sandbox, symlinks=True)
        results.append(run_case(case, sandbox, root / "W" / f"{i:03d}"))
        if fresh:
            shutil.rmtree(sandbox.parent, ignore_errors=True)
    return results


def is_payload(case: Case) -> bool:
    """Whether `case` plants a pickle or YAML payload (one that would run ``touch PWNED``)."""
    return "payload" in case.kind or any("PWNED" in a for a in case.argv)


def summary_of(text: str) -> list[str]:
    """The command line and the first (summary) table of a report written by `report`."""
    lines = text.splitlines()
    head = [x for x in lines if x.startswith("Command:")][:1]
    start = next(i for i, x in enumerate(lines) if x.startswith("| sub-command | kinds"))
    end = next((i for i in range(start, len(lines)) if not lines[i].startswith("|")), len(lines))
    return [*head, "", *lines[start:end]]


def report(
    results: Sequence[Result], root: Path, command: str, baseline: str | None = None, note: str = ""
) -> str:
    """The Markdown table of `results` (paths of `root` shown as S/ and W/); `baseline`: an earlier
    report (of older code), whose summary is shown after this one's."""
    from longhot_mjx import provenance

    def shown(r: Result) -> str:
        text = (r.error or r.stderr.strip().splitlines()[-1] if (r.error or r.stderr.strip()) else "").strip()
        text = re.sub(re.escape(str(root)) + r"/copies/\d+/S", "S", text)
        text = text.replace(str(root / "S"), "S").replace(str(root / "W"), "W").replace(str(REPO), ".")
        text = text.replace("|", "\\|")
        return text if len(text) <= 140 else text[:137] + "..."

    lines = [
        "# Bad input: what every sub-command does with it",
        "",
        f"Command: `{command}`{f' ({note})' if note else ''}; commit {provenance.commit()}; "
        f"machine: {provenance.device()}.",
        "",
        "Each row of the second table is one kind of bad input (a malformed or hostile file, argument, "
        "config, override, path, checkpoint or metrics part), run in-process through "
        "`longhot_mjx.cli.main` with its own working folder `W` beside a sandbox `S` of valid inputs "
        "(episode files, checkpoints, a run folder, metrics parts). *Clear* means: exit status 2, one line "
        "on stderr that names the problem (it holds the words of the case; a usage text printed before the "
        "error makes it more than one line), and no traceback. *Leftovers* "
        "are files added, removed or changed in `S` or `W`; a planted pickle or YAML payload that ran would "
        "leave a file `PWNED`.",
        "",
        "| sub-command | kinds | clear errors | tracebacks | exit 0 | leftovers | payloads | payloads run |",
        "|---|---|---|---|---|---|---|---|",
    ]
    commands = sorted({r.case.command for r in results})
    for name in [*commands, "all"]:
        rs = [r for r in results if name in ("all", r.case.command)]
        planted = sum(is_payload(r.case) for r in rs)
        ran = sum(any("PWNED" in x for x in r.leftovers) for r in rs)
        lines.append(
            f"| {name} | {len(rs)} | {sum(r.clear for r in rs)} | {sum(r.traceback for r in rs)} | "
            f"{sum(r.code == 0 for r in rs)} | {sum(bool(r.leftovers) for r in rs)} | {planted} | {ran} |"
        )
    if baseline is not None:
        lines += [
            "",
            "The same table (the same cases) against older code, each case with a fresh copy of the sandbox "
            "since that code may delete it:",
            "",
            *summary_of(baseline),
        ]
    lines += ["", "| sub-command | bad input | exit | clear | message |", "|---|---|---|---|---|"]
    for r in results:
        mark = "yes" if r.ok else ("no: leftovers " + ", ".join(r.leftovers) if r.clear else "no")
        lines.append(f"| {r.case.command} | {r.case.kind} | {r.code} | {mark} | {shown(r)} |")
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    global CASE_LIMIT_S
    import argparse

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    from badinput_cases import CASES

    parser = argparse.ArgumentParser(description="Run the bad-input table and write its report.")
    parser.add_argument("--out", required=True, help="Markdown file to write")
    parser.add_argument(
        "--limit",
        type=int,
        default=CASE_LIMIT_S,
        help="seconds a case may run (0: no limit; the limit "
        "stops a case between Python steps, which can crash the process inside a JAX compile)",
    )
    parser.add_argument("--code-note", default="", help="how the code under test was chosen, for the report")
    parser.add_argument(
        "--fresh-sandbox", action="store_true", help="a new copy of the sandbox for each case (older code)"
    )
    parser.add_argument("--baseline", default=None, help="an earlier report whose summary to show too")
    args = parser.parse_args(argv)
    CASE_LIMIT_S = args.limit
    with tempfile.TemporaryDirectory(prefix="longhot-badinput-") as tmp:
        results = run_all(CASES, Path(tmp), args.fresh_sandbox)
        shown = list(argv if argv is not None else sys.argv[1:])
        if "--code-note" in shown:  # said beside the command line, not in it
            k = shown.index("--code-note")
            del shown[k : k + 2]
        command = "python tests/badinput.py " + " ".join(shown)
        baseline = Path(args.baseline).read_text() if args.baseline else None
        text = report(results, Path(tmp), command, baseline, args.code_note)
    from longhot_mjx.files import write_text

    write_text(args.out, text)
    bad = [r for r in results if not r.ok]
    print(f"{len(results)} kinds, {len(results) - len(bad)} refused cleanly; wrote {args.out}")
    for r in bad:
        print("  " + r.describe())
    print(json.dumps({"kinds": len(results), "failed": len(bad)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
