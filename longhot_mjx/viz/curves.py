"""Line plots drawn with OpenCV (host): training curves and the success-against-K figure of the ablations.

The package carries no plotting library; `draw_lines` lays out a few named series on one pair of axes with
ticks, a legend and an optional shaded band per series (a 95% interval), and `plot_progress` reads
`progress.csv` files of training runs (one row per PPO update) into such series, smoothed over a window of
updates (the training-episode metrics of a single update are noisy: few episodes end in one).

Entry point:

  python -m longhot_mjx.viz.curves --run LABEL=PATH/progress.csv [--run ...] --y success [--x env_steps]
      [--window 10] --out FILE.png [--title TEXT]

writes one panel per ``--y`` column (side by side), a footer naming the command, commit and machine.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

#: Colours of successive series (BGR is not used: the canvas is RGB, written through cv2 after a swap).
PALETTE = (
    (31, 119, 180),
    (214, 39, 40),
    (44, 160, 44),
    (148, 103, 189),
    (255, 127, 14),
    (23, 190, 207),
    (140, 86, 75),
    (127, 127, 127),
)
FONT = cv2.FONT_HERSHEY_SIMPLEX
MARGIN_LEFT, MARGIN_RIGHT, MARGIN_TOP, MARGIN_BOTTOM = 70, 20, 40, 55


@dataclass(frozen=True)
class Series:
    """One line: x and y float (P,) of equal length, optional band (low, high) float (P,) each."""

    label: str
    x: np.ndarray
    y: np.ndarray
    band: tuple[np.ndarray, np.ndarray] | None = None

    def __post_init__(self):
        if len(self.x) != len(self.y) or len(self.x) == 0:
            raise ValueError(f"series {self.label!r}: x and y need the same, non-zero length")
        if self.band is not None and any(len(b) != len(self.x) for b in self.band):
            raise ValueError(f"series {self.label!r}: the band needs as many points as x")


def _nice_ticks(lo: float, hi: float, count: int = 5) -> np.ndarray:
    """About `count` round tick values covering [lo, hi]."""
    if hi <= lo:
        hi = lo + 1.0
    raw = (hi - lo) / count
    mag = 10 ** math.floor(math.log10(raw))
    step = min((m * mag for m in (1, 2, 2.5, 5, 10) if m * mag >= raw), default=10 * mag)
    first = math.ceil(lo / step - 1e-9) * step
    return np.arange(first, hi + step * 1e-6, step)


def _tick_text(v: float) -> str:
    if abs(v) >= 1e6:
        return f"{v / 1e6:g}M"
    if abs(v) >= 1e3:
        return f"{v / 1e3:g}K"
    return f"{v:.3g}"


def draw_lines(
    series: Sequence[Series],
    *,
    title: str = "",
    xlabel: str = "",
    ylabel: str = "",
    size: tuple[int, int] = (560, 400),
    ylim: tuple[float, float] | None = None,
    xticks: Sequence[float] | None = None,
) -> np.ndarray:
    """uint8 RGB (H, W, 3) picture of `series` on one pair of axes; `size` is (width, height) in pixels;
    `xticks` the x values to mark (default: about five round values)."""
    if not series:
        raise ValueError("draw_lines needs at least one series")
    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    xs = np.concatenate([s.x for s in series]).astype(float)
    ys = [s.y for s in series] + [b for s in series if s.band is not None for b in s.band]
    yall = np.concatenate(ys).astype(float)
    finite = np.isfinite(yall)
    if not finite.any():
        raise ValueError("draw_lines: no finite y value to draw")
    x0, x1 = float(np.min(xs)), float(np.max(xs))
    y0, y1 = ylim if ylim is not None else (float(np.min(yall[finite])), float(np.max(yall[finite])))
    if x1 <= x0:
        x0, x1 = x0 - 0.5, x1 + 0.5
    if y1 <= y0:
        y0, y1 = y0 - 0.5, y1 + 0.5
    pw, ph = w - MARGIN_LEFT - MARGIN_RIGHT, h - MARGIN_TOP - MARGIN_BOTTOM
    if ylim is None:  # headroom above the data for the legend's box
        legend_h = 12 + 16 * len(series)
        y1 = y1 + (y1 - y0) * legend_h / max(ph - legend_h, 1)

    def px(x, y):
        u = MARGIN_LEFT + (np.asarray(x, float) - x0) / (x1 - x0) * pw
        v = MARGIN_TOP + (1 - (np.asarray(y, float) - y0) / (y1 - y0)) * ph
        return np.stack([u, v], -1).round().astype(np.int32)

    grey, black = (210, 210, 210), (0, 0, 0)
    for t in _nice_ticks(y0, y1):
        ((u, v),) = px([x0], [t])
        cv2.line(img, (MARGIN_LEFT, v), (MARGIN_LEFT + pw, v), grey, 1)
        cv2.putText(img, _tick_text(t), (4, v + 4), FONT, 0.4, black, 1, cv2.LINE_AA)
    for t in _nice_ticks(x0, x1) if xticks is None else xticks:
        ((u, v),) = px([t], [y0])
        cv2.line(img, (u, MARGIN_TOP), (u, MARGIN_TOP + ph), grey, 1)
        cv2.putText(img, _tick_text(t), (u - 12, MARGIN_TOP + ph + 16), FONT, 0.4, black, 1, cv2.LINE_AA)
    cv2.rectangle(img, (MARGIN_LEFT, MARGIN_TOP), (MARGIN_LEFT + pw, MARGIN_TOP + ph), black, 1)
    for i, s in enumerate(series):
        colour = PALETTE[i % len(PALETTE)]
        if s.band is not None:
            lo, hi = (np.asarray(b, float) for b in s.band)
            ok = np.isfinite(lo) & np.isfinite(hi)
            if ok.sum() >= 2:
                poly = np.concatenate([px(s.x[ok], hi[ok]), px(s.x[ok], lo[ok])[::-1]])
                shade = img.copy()
                cv2.fillPoly(shade, [poly], colour)
                img = cv2.addWeighted(shade, 0.18, img, 0.82, 0)
        ok = np.isfinite(np.asarray(s.y, float))
        pts = px(s.x[ok], s.y[ok])
        cv2.polylines(img, [pts], False, colour, 2, cv2.LINE_AA)
        if len(pts) <= 12:
            for p in pts:
                cv2.circle(img, tuple(int(c) for c in p), 3, colour, -1, cv2.LINE_AA)
    # The legend last, on a white box, so that no line runs through its labels.
    width = max(cv2.getTextSize(s.label, FONT, 0.4, 1)[0][0] for s in series)
    box_right = min(MARGIN_LEFT + pw - 2, MARGIN_LEFT + 40 + width)
    cv2.rectangle(
        img,
        (MARGIN_LEFT + 3, MARGIN_TOP + 3),
        (box_right, MARGIN_TOP + 8 + 16 * len(series)),
        (255, 255, 255),
        -1,
    )
    cv2.rectangle(
        img, (MARGIN_LEFT + 3, MARGIN_TOP + 3), (box_right, MARGIN_TOP + 8 + 16 * len(series)), grey, 1
    )
    for i, s in enumerate(series):
        colour = PALETTE[i % len(PALETTE)]
        ly = MARGIN_TOP + 18 + 16 * i
        cv2.line(img, (MARGIN_LEFT + 8, ly - 4), (MARGIN_LEFT + 28, ly - 4), colour, 2)
        cv2.putText(img, s.label, (MARGIN_LEFT + 34, ly), FONT, 0.4, black, 1, cv2.LINE_AA)
    cv2.putText(img, title, (MARGIN_LEFT, 24), FONT, 0.5, black, 1, cv2.LINE_AA)
    cv2.putText(
        img, xlabel, (MARGIN_LEFT + pw // 2 - 4 * len(xlabel), h - 12), FONT, 0.45, black, 1, cv2.LINE_AA
    )
    if ylabel:
        label = np.full((20, ph, 3), 255, np.uint8)
        cv2.putText(label, ylabel, (max(0, ph // 2 - 4 * len(ylabel)), 14), FONT, 0.45, black, 1, cv2.LINE_AA)
        img[MARGIN_TOP : MARGIN_TOP + ph, 28:48] = np.rot90(label)[:, :20]
    return img


def read_progress(path: str | Path, x: str, y: str, window: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Columns `x` and `y` of a run's progress.csv as float (P,), y averaged over the last `window` updates
    (rows with an empty y, e.g. before any training episode ended, are skipped)."""
    path = Path(path)
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    try:
        rows = list(csv.DictReader(path.open()))
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e.strerror})") from None
    if not rows:
        raise ValueError(f"{path}: no rows")
    for col in (x, y):
        if col not in rows[0]:
            raise ValueError(f"{path}: no column {col!r} (has {', '.join(rows[0])})")
    pairs = [(float(r[x]), float(r[y])) for r in rows if r[y] not in ("", "nan") and r[x] not in ("", "nan")]
    if not pairs:
        raise ValueError(f"{path}: column {y!r} has no values")
    xv, yv = np.array(pairs).T
    smooth = np.array([yv[max(0, i - window + 1) : i + 1].mean() for i in range(len(yv))])
    return xv, smooth


def plot_progress(
    runs: Sequence[tuple[str, str | Path]],
    ys: Sequence[str],
    x: str = "env_steps",
    window: int = 10,
    title: str = "",
) -> np.ndarray:
    """One panel per column of `ys`, side by side, each with one line per (label, progress.csv) of `runs`."""
    panels = []
    for y in ys:
        series = [Series(label, *read_progress(p, x, y, window)) for label, p in runs]
        name = f"{title}: {y}" if title else y
        panels.append(draw_lines(series, title=f"{name} (mean of last {window} updates)", xlabel=x, ylabel=y))
    return np.concatenate(panels, axis=1)


def with_footer(img: np.ndarray, lines: Sequence[str]) -> np.ndarray:
    """`img` with a white strip of text lines below it."""
    foot = np.full((8 + 16 * len(lines), img.shape[1], 3), 255, np.uint8)
    for i, line in enumerate(lines):
        cv2.putText(foot, line, (6, 16 + 16 * i), FONT, 0.4, (60, 60, 60), 1, cv2.LINE_AA)
    return np.concatenate([img, foot], axis=0)


def write_png(path: str | Path, img: np.ndarray) -> None:
    """Write RGB `img` as a PNG (the folder is made; a failed write raises)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
        raise OSError(f"{path}: could not write the picture")


def main(argv: Sequence[str] | None = None) -> int:
    from longhot_mjx.provenance import commit, device

    ap = argparse.ArgumentParser(prog="python -m longhot_mjx.viz.curves", description=__doc__.split("\n")[0])
    ap.add_argument("--run", action="append", required=True, help="LABEL=PATH of a progress.csv (repeatable)")
    ap.add_argument("--y", action="append", required=True, help="column to plot (repeatable: one panel each)")
    ap.add_argument("--x", default="env_steps")
    ap.add_argument("--window", type=int, default=10)
    ap.add_argument("--title", default="")
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    runs = []
    for spec in args.run:
        label, sep, path = spec.partition("=")
        if not sep or not label or not path:
            ap.error(f"--run {spec!r}: expected LABEL=PATH")
        runs.append((label, path))
    try:
        img = plot_progress(runs, args.y, args.x, args.window, args.title)
    except ValueError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    cmd = "python -m longhot_mjx.viz.curves " + " ".join(argv if argv is not None else sys.argv[1:])
    chars = img.shape[1] // 6  # about 6 pixels per character of the footer's font
    lines = [cmd[i : i + chars] for i in range(0, len(cmd), chars)]
    write_png(args.out, with_footer(img, [*lines, f"commit {commit()}, {device()}"]))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
