"""The `longhot` parser is built without the HTP agents' stack (OpenCV), so training needs none of it."""

from __future__ import annotations

import subprocess
import sys

import pytest

from longhot_mjx.cli import build_parser
from longhot_mjx.evaluation import htp, htp_methods


def test_parser_builds_and_train_parses_with_opencv_unimportable():
    code = (
        "import sys; sys.modules['cv2'] = None\n"  # any `import cv2` now raises ImportError
        "from longhot_mjx.cli import build_parser\n"
        "args = build_parser().parse_args(['train', '--config', 'c.yaml', '--out', 'run'])\n"
        "assert args.command == 'train' and args.out == 'run'\n"
        "assert 'longhot_mjx.evaluation.htp' not in sys.modules\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]


def test_evaluate_accepts_every_htp_method_and_refuses_others(capsys):
    assert htp.HTP_METHODS is htp_methods.HTP_METHODS  # one table, not a copy that could drift
    base = ["evaluate", "--split", "test", "--level", "default", "--episodes", "1", "--out", "x"]
    parser = build_parser()
    for name in htp_methods.HTP_METHODS:
        assert parser.parse_args([*base, "--method", name]).method == name
    with pytest.raises(SystemExit):
        parser.parse_args([*base, "--method", "htp-no-such-variant"])
    assert "invalid choice" in capsys.readouterr().err
