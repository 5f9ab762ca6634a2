"""The OpenCV line plots of `longhot_mjx.viz.curves`: where a line lands, smoothing, refusals."""

import cv2
import numpy as np
import pytest

from longhot_mjx.viz import curves
from longhot_mjx.viz.curves import Series, draw_lines, read_progress


def _coloured(img, colour):
    return np.all(np.abs(img.astype(int) - np.array(colour)) < 40, axis=-1)


def test_a_rising_line_runs_from_the_lower_left_to_the_upper_right():
    img = draw_lines([Series("up", np.array([0.0, 1.0]), np.array([0.0, 1.0]))], size=(300, 300))
    assert img.shape == (300, 300, 3) and img.dtype == np.uint8
    ys, xs = np.nonzero(_coloured(img, curves.PALETTE[0]))
    # the legend's stroke sits near the top left; look at the plot area away from it
    inside = xs > curves.MARGIN_LEFT + 60
    left, right = xs[inside].argmin(), xs[inside].argmax()
    assert ys[inside][left] > ys[inside][right] + 60  # image rows grow downwards


def test_bands_shade_and_bad_series_are_refused():
    x = np.arange(5.0)
    plain = draw_lines([Series("a", x, x)], size=(300, 200))
    banded = draw_lines([Series("a", x, x, (x - 1, x + 1))], size=(300, 200))
    assert (banded != plain).any(axis=-1).sum() > 500
    with pytest.raises(ValueError, match="same, non-zero length"):
        Series("bad", x, x[:3])
    with pytest.raises(ValueError, match="no finite y"):
        draw_lines([Series("nan", x, np.full(5, np.nan))])


def test_read_progress_smooths_and_names_missing_columns(tmp_path):
    p = tmp_path / "progress.csv"
    p.write_text("env_steps,success\n1,\n2,0.0\n3,1.0\n4,1.0\n")
    xv, yv = read_progress(p, "env_steps", "success", window=2)
    np.testing.assert_allclose(xv, [2, 3, 4])
    np.testing.assert_allclose(yv, [0.0, 0.5, 1.0])
    with pytest.raises(ValueError, match="no column 'spl'"):
        read_progress(p, "env_steps", "spl")
    with pytest.raises(ValueError, match="cannot read"):
        read_progress(tmp_path / "none.csv", "env_steps", "success")


def test_command_writes_one_panel_per_column_and_refuses_a_bad_run(tmp_path, capsys):
    p = tmp_path / "progress.csv"
    p.write_text("env_steps,success,progress\n" + "".join(f"{i},{i / 10},{i / 20}\n" for i in range(10)))
    out = tmp_path / "curves.png"
    assert (
        curves.main(
            ["--run", f"a={p}", "--run", f"b={p}", "--y", "success", "--y", "progress", "--out", str(out)]
        )
        == 0
    )
    img = cv2.imread(str(out))
    assert img.shape[1] == 2 * 560 and img.shape[0] > 400
    assert curves.main(["--run", f"a={p}", "--y", "spl", "--out", str(tmp_path / "x.png")]) == 2
    assert "no column 'spl'" in capsys.readouterr().err and not (tmp_path / "x.png").exists()
    with pytest.raises(SystemExit):
        curves.main(["--run", "no-equals-sign", "--y", "success", "--out", str(out)])


def test_xticks_mark_only_the_given_values():
    x = np.arange(5.0)
    s = [Series("flat", x, np.zeros(5))]
    pw = 300 - curves.MARGIN_LEFT - curves.MARGIN_RIGHT
    col = curves.MARGIN_LEFT + round(2 / 4 * pw)  # where x = 2 lands
    plot = slice(curves.MARGIN_TOP + 5, 200 - curves.MARGIN_BOTTOM - 5)

    def grey_in_column(img):
        return int(np.all(img[plot, col] == 210, axis=-1).sum())

    assert grey_in_column(draw_lines(s, size=(300, 200), ylim=(-1, 1))) > 50  # a tick at 2 by default
    # only the horizontal grid lines cross it now
    assert grey_in_column(draw_lines(s, size=(300, 200), ylim=(-1, 1), xticks=[0, 4])) <= 5
