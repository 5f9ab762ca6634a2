"""The `longhot` parser is built without the HTP agents' stack (OpenCV), so training needs none of it."""

from __future__ import annotations

import subprocess
import sys

import pytest

from longhot_mjx.cli import build_parser
from longhot_mjx.evaluation import registry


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


def test_evaluate_accepts_every_registered_method_and_refuses_others(capsys):
    base = ["evaluate", "--split", "test", "--level", "default", "--episodes", "1", "--out", "x"]
    parser = build_parser()
    families = {m.family for m in registry.METHODS.values()}
    assert families == {"flat", "htp", "objectnav"}  # every family is registered, each a choice
    for name in registry.METHODS:
        assert parser.parse_args([*base, "--method", name]).method == name
    with pytest.raises(SystemExit):
        parser.parse_args([*base, "--method", "htp-no-such-variant"])
    assert "invalid choice" in capsys.readouterr().err


def test_registry_checks_flags_and_resolves_shipped_checkpoints(tmp_path):
    from longhot_mjx.errors import ConfigError

    nomap, scripted = registry.get_method("nomap"), registry.get_method("scripted")
    with pytest.raises(ConfigError, match=r"'scripted' \(a batched policy\) does not take --checkpoint"):
        registry.check_flags(scripted, {"--checkpoint": True, "--set": True})
    with pytest.raises(ConfigError, match="does not take --closeness, --groups"):
        registry.check_flags(nomap, {"--closeness": True, "--groups": True, "--video": True})
    registry.check_flags(registry.get_method("htp-nearest-frontier"), {"--closeness": True, "--groups": True})
    with pytest.raises(ConfigError, match="does not take --early-termination"):
        registry.check_flags(registry.get_method("objectnav"), {"--early-termination": True})
    # A learned method without flags gets its shipped checkpoints; a given flag wins.
    ck, fo = registry.resolve_checkpoints(registry.get_method("htp-nearest-frontier"), None, None)
    assert ck.endswith("checkpoints/objectnav") and fo.endswith("checkpoints/closeness_cpu")
    assert registry.resolve_checkpoints(nomap, str(tmp_path), None) == (str(tmp_path), None)
    assert registry.resolve_checkpoints(scripted, None, None) == (None, None)
    pnm = registry.resolve_checkpoints(registry.get_method("projneuralmap"), None, None)
    assert pnm[0].endswith("checkpoints/projneuralmap") and pnm[1] is None
    with pytest.raises(ConfigError, match="'oraclemap-waypoints' needs a checkpoint folder"):
        registry.resolve_checkpoints(registry.get_method("oraclemap-waypoints"), None, None)
    # HTP-CNN alone takes --exploration, by default the shipped F_E.
    cnn = registry.get_method("htp-cnn")
    registry.check_flags(cnn, {"--exploration": True, "--closeness": True, "--checkpoint": True})
    for other in ("htp-nearest-frontier", "nomap"):
        with pytest.raises(ConfigError, match="does not take --exploration"):
            registry.check_flags(registry.get_method(other), {"--exploration": True})
    assert registry.resolve_exploration(cnn, None).endswith("checkpoints/exploration_cpu")
    assert registry.resolve_exploration(cnn, str(tmp_path)) == str(tmp_path)
    assert registry.resolve_exploration(nomap, None) is None
    with pytest.raises(ConfigError, match="unknown method 'nope'"):
        registry.get_method("nope")
    with pytest.raises(ValueError, match="registered already"):
        registry.register_method(registry.Method("nomap", "flat", "again"))


def test_a_command_reads_its_commit_when_it_starts(tmp_path, monkeypatch):
    # The commit a result names is read when the command starts (then cached): one read at the end of a
    # long run would name whatever was committed meanwhile.
    from longhot_mjx import cli, provenance

    seen = []
    monkeypatch.setattr(provenance, "commit", lambda: seen.append("commit") or "abc")

    def run(args):
        seen.append("run")
        return 0

    parser = build_parser
    monkeypatch.setattr(cli, "build_parser", lambda: _with_run(parser(), run))
    assert (
        cli.main(
            ["evaluate", "--method", "scripted", "--split", "test", "--episodes", "1", "--out", str(tmp_path)]
        )
        == 0
    )
    assert seen == ["commit", "run"]


def _with_run(parser, run):
    """`parser` whose parsed arguments run `run` instead of their sub-command."""
    parse = parser.parse_args

    def parse_args(argv):
        args = parse(argv)
        args._run = run
        return args

    parser.parse_args = parse_args
    return parser
