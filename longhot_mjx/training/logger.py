"""Training logs of a run folder: live progress lines, ``progress.csv`` and TensorBoard events (host-only).

`RunLogger(out, resume_from)` appends to ``out/progress.csv`` (one row per update, columns fixed by the first
row written; a resumed run first drops the rows after the update it resumes from, so the file stays one
curve) and writes every metric as a TensorBoard scalar ``training/<name>`` against env steps under
``out/tensorboard/``.
"""

from __future__ import annotations

import csv
import math
import os
import sys
from pathlib import Path
from typing import TextIO

PROGRESS_KEYS = ("episode_return", "success", "progress", "picked", "spl")


def format_progress(metrics: dict[str, float], num_updates: int) -> str:
    """One line: update, env steps, steps/s and the task metrics that are present."""
    parts = [
        f"update {int(metrics['update'])}/{num_updates}",
        f"env steps {_count(metrics['env_steps'])}",
        f"{metrics.get('steps_per_second', float('nan')) / 1e3:.1f}K steps/s",
    ]
    if metrics.get("episodes", 0) > 0:
        parts += [f"{k.replace('episode_', '')} {metrics[k]:.3f}" for k in PROGRESS_KEYS if k in metrics]
    parts.append(f"episodes {int(metrics.get('episodes', 0))}")
    return " | ".join(parts)


def _truncate_csv(path: Path, last_update: int) -> None:
    """Keep the header and the whole rows with update <= `last_update` (atomic rewrite); a row cut short
    by a kill mid-write is dropped."""
    import io

    from longhot_mjx.files import write_text

    text = path.read_text()
    if not text.endswith("\n"):  # the last line was being written when the run stopped
        text = text[: text.rfind("\n") + 1]
    rows = list(csv.reader(io.StringIO(text, newline="")))
    if not rows:
        path.unlink()
        return
    col = rows[0].index("update") if "update" in rows[0] else None

    def kept(row: list[str]) -> bool:
        if len(row) != len(rows[0]):
            return False
        try:
            return col is None or float(row[col]) <= last_update
        except ValueError:
            return False

    out = io.StringIO(newline="")
    csv.writer(out).writerows([rows[0]] + [r for r in rows[1:] if kept(r)])
    write_text(path, out.getvalue())


class RunLogger:
    """Progress to `stream`, rows to ``progress.csv``, TensorBoard scalars (unless ``tensorboard=False``)."""

    def __init__(
        self,
        out: str | os.PathLike,
        num_updates: int,
        resume_from: int | None = None,
        steps_per_update: int = 0,
        tensorboard: bool = True,
        stream: TextIO | None = None,
        every: int = 1,
    ):
        self.out = Path(out)
        self.num_updates = num_updates
        self.stream = sys.stdout if stream is None else stream
        self.every = max(int(every), 1)
        self.csv_path = self.out / "progress.csv"
        self._fields: list[str] | None = None
        if self.csv_path.exists():
            if resume_from is None:
                self.csv_path.unlink()
            else:
                _truncate_csv(self.csv_path, resume_from)
                if self.csv_path.exists():
                    with self.csv_path.open(newline="") as f:
                        header = next(csv.reader(f), None)
                    self._fields = header or None
        self._writer = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            # A resumed run drops the events logged after its checkpoint, as the CSV does.
            purge = None if resume_from is None else resume_from * steps_per_update + 1
            self._writer = SummaryWriter(str(self.out / "tensorboard"), purge_step=purge)

    def log(self, metrics: dict[str, float]) -> None:
        """Record one update's metrics (``update`` and ``env_steps`` must be among them)."""
        if self._fields is None:
            self._fields = list(metrics)
            with self.csv_path.open("w", newline="") as f:
                csv.writer(f).writerow(self._fields)
        with self.csv_path.open("a", newline="") as f:
            csv.writer(f).writerow([_cell(metrics.get(k)) for k in self._fields])
        if self._writer is not None:
            step = int(metrics["env_steps"])
            for k, v in metrics.items():
                if isinstance(v, int | float) and math.isfinite(v):
                    self._writer.add_scalar(f"training/{k}", v, step)
        update = int(metrics["update"])
        if update % self.every == 0 or update == self.num_updates or update == 1:
            print(format_progress(metrics, self.num_updates), file=self.stream, flush=True)

    def message(self, text: str) -> None:
        print(text, file=self.stream, flush=True)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.flush()
            self._writer.close()
            self._writer = None


def _cell(v: object) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return str(v)


def _count(n: float) -> str:
    return f"{n / 1e6:.2f}M" if n >= 1e5 else f"{int(n)}"
