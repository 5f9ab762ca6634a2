"""The `longhot` parser is built without the HTP agents' stack (OpenCV), so training needs none of it."""

from __future__ import annotations

import subprocess
import sys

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


def test_evaluate_offers_every_htp_method_from_the_one_table():
    assert htp.HTP_METHODS is htp_methods.HTP_METHODS
    args = build_parser().parse_args(
        [
            "evaluate",
            "--method",
            "htp-nearest-frontier",
            "--split",
            "test",
            "--level",
            "default",
            "--episodes",
            "1",
            "--out",
            "x",
        ]
    )
    assert args.method == "htp-nearest-frontier"
