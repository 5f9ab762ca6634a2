"""`longhot evaluate` and `longhot demo` end to end on a few episodes: files, schema, determinism, errors."""

from __future__ import annotations

import json

import pytest

from longhot_mjx import cli
from longhot_mjx.env.metrics import METRIC_NAMES
from longhot_mjx.scenes.records import EPISODE_GENERATOR_VERSION


def read(path):
    return json.loads(path.read_text())


def check_doc(doc, method, n):
    assert doc["method"] == method and doc["episodes"] == n and len(doc["records"]) == n
    assert doc["commit"] and doc["device"].startswith(("CPU", "GPU"))
    for k in METRIC_NAMES:
        lo, hi = doc[k]["ci95"]
        assert lo <= doc[k]["mean"] <= hi
        if k != "energy":
            assert 0.0 <= lo and hi <= 1.0


def test_evaluate_scripted_is_deterministic(tmp_path, capsys):
    argv = ["evaluate", "--method", "scripted", "--split", "test", "--episodes", "3", "--workers", "1"]
    assert cli.main([*argv, "--out", str(tmp_path / "a")]) == 0
    assert cli.main([*argv, "--out", str(tmp_path / "b")]) == 0
    a, b = read(tmp_path / "a" / "metrics.json"), read(tmp_path / "b" / "metrics.json")
    check_doc(a, "scripted", 3)
    assert a["records"] == b["records"]
    assert a["success"]["mean"] == 1.0  # the ground-truth agent solves these
    assert a["source"]["dataset_version"] == EPISODE_GENERATOR_VERSION
    assert "Success" in capsys.readouterr().out


def test_evaluate_from_file_with_overrides(tmp_path):
    assert (
        cli.main(
            [
                "generate",
                "--split",
                "val",
                "--level",
                "default",
                "--episodes",
                "2",
                "--objects",
                "2",
                "--out",
                str(tmp_path),
                "--no-progress",
            ]
        )
        == 0
    )
    f = tmp_path / "val" / "val.json.gz"
    out = tmp_path / "ev"
    assert (
        cli.main(
            [
                "evaluate",
                "--method",
                "scripted",
                "--episodes-file",
                str(f),
                "--set",
                "max_steps=5",
                "--workers",
                "1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    doc = read(out / "metrics.json")
    check_doc(doc, "scripted", 2)
    assert doc["env_config"]["max_steps"] == 5 and doc["env_config"]["num_objects"] == 2
    assert all(r["steps"] == 5 and r["success"] == 0.0 for r in doc["records"])


def test_evaluate_rejects_bad_input(tmp_path, capsys):
    bad = tmp_path / "bad.json.gz"
    bad.write_bytes(b"not gzip")
    assert (
        cli.main(["evaluate", "--method", "scripted", "--episodes-file", str(bad), "--out", str(tmp_path)])
        == 2
    )
    assert "bad.json.gz" in capsys.readouterr().err
    assert (
        cli.main(
            [
                "evaluate",
                "--method",
                "scripted",
                "--split",
                "test",
                "--episodes",
                "1",
                "--set",
                "max_step=3",
                "--out",
                str(tmp_path),
            ]
        )
        == 2
    )
    assert "max_step" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["evaluate", "--method", "nope", "--split", "test", "--out", str(tmp_path)])


def test_demo_writes_pictures_and_metrics(tmp_path, capsys):
    argv = ["demo", "--out", str(tmp_path), "--episodes", "2", "--htp-episodes", "1", "--workers", "1"]
    assert cli.main(argv) == 0
    for name in ("topdown.png", "rgb.png", "depth.png"):
        assert (tmp_path / "episode_0" / name).stat().st_size > 0
    check_doc(read(tmp_path / "metrics.json"), "scripted", 2)
    htp = read(tmp_path / "htp" / "metrics.json")  # HTP with the shipped F_O checkpoint
    check_doc(htp, "htp-nearest-frontier-colour-nav", 1)
    assert htp["htp"]["closeness"]["checkpoint"].endswith("closeness_cpu")
    flat = read(tmp_path / "nomap" / "metrics.json")  # the shipped GPU-trained NoMap policy
    check_doc(flat, "nomap", 2)
    assert flat["checkpoint"].endswith("nomap")
    printed = capsys.readouterr().out
    assert "htp-nearest-frontier-colour-nav" in printed and "nomap" in printed
    assert cli.main([*argv[:-4], "--htp-episodes", "3"]) == 2  # more than the episodes
    missing = ["--closeness", str(tmp_path / "none")]
    assert cli.main(["demo", "--out", str(tmp_path / "x"), "--episodes", "1", *missing]) == 2
    assert "no closeness checkpoint" in capsys.readouterr().err
    missing = ["--checkpoint", str(tmp_path / "none")]
    assert cli.main(["demo", "--out", str(tmp_path / "y"), "--episodes", "1", *missing]) == 2
    assert "no NoMap checkpoint" in capsys.readouterr().err


@pytest.mark.slow
def test_scripted_evaluation_reproduces_the_committed_numbers(tmp_path):
    # results/scripted/test_default_32/metrics.json was written by
    #   longhot evaluate --method scripted --split test --level default --episodes 32 --seed 0 \
    #     --out results/scripted/test_default_32
    from pathlib import Path

    committed = read(Path(__file__).resolve().parents[1] / "results/scripted/test_default_32/metrics.json")
    argv = ["evaluate", "--method", "scripted", "--split", "test", "--level", "default", "--episodes", "32"]
    assert cli.main([*argv, "--seed", "0", "--out", str(tmp_path)]) == 0
    doc = read(tmp_path / "metrics.json")
    assert doc["records"] == committed["records"]
    for k in METRIC_NAMES:
        assert doc[k] == committed[k], k
    assert doc["env_config"] == committed["env_config"]


@pytest.mark.slow
def test_ranges_evaluated_apart_merge_into_the_whole_run(tmp_path, capsys):
    """Parts of an evaluation (`--range`) give the whole run's records; `longhot merge` joins them."""
    from pathlib import Path

    nomap = Path(__file__).resolve().parents[1] / "checkpoints" / "nomap"  # samples its actions: keys matter
    argv = ["evaluate", "--method", "nomap", "--checkpoint", str(nomap), "--split", "test", "--episodes", "4"]
    argv += ["--workers", "1", "--batch", "2", "--set", "max_steps=40", "--seed", "3"]
    assert cli.main([*argv, "--out", str(tmp_path / "whole")]) == 0
    assert cli.main([*argv, "--range", "0:2", "--out", str(tmp_path / "a")]) == 0
    assert cli.main([*argv, "--range", "2:4", "--out", str(tmp_path / "b")]) == 0
    whole, b = read(tmp_path / "whole" / "metrics.json"), read(tmp_path / "b" / "metrics.json")
    assert b["source"]["range"] == [2, 4] and b["source"]["of"] == 4 and b["episodes"] == 2
    assert b["records"] == whole["records"][2:]
    parts = [str(tmp_path / "b"), str(tmp_path / "a")]  # any order
    assert cli.main(["merge", *parts, "--out", str(tmp_path / "merged")]) == 0
    merged = read(tmp_path / "merged" / "metrics.json")
    assert merged["records"] == whole["records"] and merged["source"] == whole["source"]
    assert all(merged[k] == whole[k] for k in METRIC_NAMES)
    assert [p["range"] for p in merged["parts"]] == [[0, 2], [2, 4]]
    assert merged["command"].startswith("longhot merge") and "--range 2:4" in merged["parts"][1]["command"]
    assert "nomap" in capsys.readouterr().out
    # A range off the batches, a part missing, a part twice, parts of different evaluations: refused.
    assert cli.main([*argv, "--range", "1:3", "--out", str(tmp_path / "c")]) == 2
    assert "multiples of the batch size 2" in capsys.readouterr().err
    # Parts that cover less than the whole: refused, or with --partial one larger part, which merges on later.
    assert cli.main(["merge", str(tmp_path / "b"), "--out", str(tmp_path / "tail")]) == 2
    assert "0:2 missing (--partial" in capsys.readouterr().err
    assert cli.main(["merge", str(tmp_path / "b"), "--out", str(tmp_path / "tail"), "--partial"]) == 0
    tail = read(tmp_path / "tail" / "metrics.json")
    assert tail["source"] == b["source"] and tail["records"] == b["records"]
    assert (
        cli.main(["merge", str(tmp_path / "a"), str(tmp_path / "tail"), "--out", str(tmp_path / "m2")]) == 0
    )
    again = read(tmp_path / "m2" / "metrics.json")
    assert again["records"] == whole["records"] and [p["range"] for p in again["parts"]] == [[0, 2], [2, 4]]
    gap = dict(b, records=b["records"][1:], source=dict(b["source"], range=[3, 4]))
    (tmp_path / "gap").mkdir()
    (tmp_path / "gap" / "metrics.json").write_text(json.dumps(gap))
    capsys.readouterr()
    assert cli.main(["merge", str(tmp_path / "a"), str(tmp_path / "gap"), "--out", str(tmp_path / "m")]) == 2
    assert "leaves episodes 2:3 out" in capsys.readouterr().err
    assert cli.main(["merge", *parts, str(tmp_path / "a"), "--out", str(tmp_path / "m")]) == 2
    assert "overlaps" in capsys.readouterr().err
    assert cli.main(["merge", str(tmp_path / "whole"), "--out", str(tmp_path / "m")]) == 2
    assert "not a part of an evaluation" in capsys.readouterr().err
    other = read(tmp_path / "a" / "metrics.json")
    other["method"] = "scripted"
    (tmp_path / "o").mkdir()
    (tmp_path / "o" / "metrics.json").write_text(json.dumps(other))
    assert cli.main(["merge", str(tmp_path / "o"), str(tmp_path / "b"), "--out", str(tmp_path / "m")]) == 2
    assert "method differs" in capsys.readouterr().err
    # The same episodes from a file, their second part run with another policy seed: refused, naming it.
    from longhot_mjx.scenes.dataset import meta_for, save_dataset
    from longhot_mjx.scenes.episodes import sample_episodes

    assert whole["settings"]["seed"] == 3 and whole["settings"]["batch"] == 2
    eps = sample_episodes("test", "default", 4, 4, seed=3)
    f = save_dataset(tmp_path / "eps.json.gz", eps, meta_for(eps, "test", "default", 4, 3))
    again = [*argv[:5], "--episodes-file", str(f), *argv[9:]]
    again[again.index("--seed") + 1] = "4"
    assert cli.main([*again, "--range", "2:4", "--out", str(tmp_path / "s4")]) == 0
    s4 = read(tmp_path / "s4" / "metrics.json")
    assert s4["settings"]["episodes_sha256"] == whole["settings"]["episodes_sha256"]
    assert cli.main(["merge", str(tmp_path / "a"), str(tmp_path / "s4"), "--out", str(tmp_path / "m")]) == 2
    assert "settings.seed differs from" in capsys.readouterr().err
    assert not (tmp_path / "m").exists()  # nothing written by a refused merge
    # metrics.json records the env config that ran: the checkpoint's observation settings, whatever the
    # config passed in says (the command line refuses a contradicting --set before any work).
    import dataclasses

    from longhot_mjx.env.config import load_env_config
    from longhot_mjx.evaluation.evaluate import evaluate_episodes

    config = load_env_config(None, ["max_steps=40", "resolution=32"])
    doc = evaluate_episodes("nomap", eps[:2], config, checkpoint=str(nomap), batch_size=2, seed=3)
    assert doc["env_config"]["resolution"] == 64 == whole["env_config"]["resolution"]
    assert doc["env_config"] == dataclasses.asdict(dataclasses.replace(config, resolution=64))
    assert doc["records"] == whole["records"][:2]  # run as the whole evaluation was, at 64 x 64
