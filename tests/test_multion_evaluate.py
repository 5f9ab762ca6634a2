"""`longhot evaluate` on m-ON episodes: the scripted privileged agent solves >= 95% of 3-ON episodes, a
part run with --range gives the whole run's records, and the flags and files of the other task are
refused with one-line errors."""

from __future__ import annotations

import json

import pytest

from longhot_mjx import cli
from longhot_mjx.scenes.dataset import dataset_path

N, BATCH = 32, 16
HTP = "htp-nearest-frontier"


@pytest.fixture(scope="module")
def scripted_out(tmp_path_factory):
    out = tmp_path_factory.mktemp("scripted")
    argv = ["evaluate", "--method", "scripted-multion", "--split", "test", "--episodes", str(N)]
    argv += ["--seed", "0", "--batch", str(BATCH), "--out", str(out)]
    assert cli.main(argv) == 0
    return out / "metrics.json"


@pytest.fixture(scope="module")
def scripted(scripted_out):
    return json.loads(scripted_out.read_text())


def test_scripted_agent_solves_3on_episodes(scripted):
    doc = scripted
    assert doc["task"] == "multion" and doc["episodes"] == N and len(doc["records"]) == N
    assert doc["source"] == {"task": "multion", "split": "test", "episodes": N, "objects": 3, "seed": 0}
    assert doc["success"]["mean"] >= 0.95, doc["success"]
    assert doc["env_config"]["num_objects"] == 3 and doc["env_config"]["max_steps"] == 2500
    lo, hi = doc["success"]["ci95"]
    assert lo <= doc["success"]["mean"] <= hi
    for r in doc["records"]:
        assert r["false_found"] == 0.0 and r["found"] == 3 * r["progress"]
        assert 0.0 <= r["spl"] <= r["ppl"] <= 1.0 and r["steps"] <= 2500
    assert doc["command"].startswith("longhot evaluate --method scripted-multion")
    assert {"seed", "batch", "episodes_sha256"} <= set(doc["settings"])


def test_a_range_gives_the_whole_runs_records(scripted, tmp_path):
    argv = ["evaluate", "--method", "scripted-multion", "--split", "test", "--episodes", str(N)]
    argv += ["--seed", "0", "--batch", str(BATCH), "--range", f"{BATCH}:{2 * BATCH}", "--out", str(tmp_path)]
    assert cli.main(argv) == 0
    part = json.loads((tmp_path / "metrics.json").read_text())
    assert part["records"] == scripted["records"][BATCH : 2 * BATCH]
    assert part["source"]["range"] == [BATCH, 2 * BATCH] and part["source"]["of"] == N


def test_parts_merge_into_the_whole_run(scripted, tmp_path, capsys):
    """`longhot merge` joins MultiON parts (run apart, e.g. in parallel processes) into the whole run."""
    argv = ["evaluate", "--method", "scripted-multion", "--split", "test", "--episodes", str(N)]
    argv += ["--seed", "0", "--batch", str(BATCH)]
    for a, b in ((0, BATCH), (BATCH, N)):
        assert cli.main([*argv, "--range", f"{a}:{b}", "--out", str(tmp_path / f"p{a}")]) == 0
    capsys.readouterr()
    parts = [str(tmp_path / f"p{BATCH}"), str(tmp_path / "p0")]
    assert cli.main(["merge", *parts, "--out", str(tmp_path / "whole")]) == 0
    assert "scripted-multion" in capsys.readouterr().out
    merged = json.loads((tmp_path / "whole" / "metrics.json").read_text())
    assert merged["task"] == "multion" and merged["records"] == scripted["records"]
    assert merged["source"] == scripted["source"]
    for k in ("success", "progress", "spl", "ppl", "found", "false_found", "steps"):
        assert merged[k] == scripted[k], k
    assert [p["range"] for p in merged["parts"]] == [[0, BATCH], [BATCH, N]]
    bogus = json.loads((tmp_path / "p0" / "metrics.json").read_text())
    (tmp_path / "bogus").mkdir()
    (tmp_path / "bogus" / "metrics.json").write_text(json.dumps(dict(bogus, task="bogus")))
    assert cli.main(["merge", str(tmp_path / "bogus"), parts[0], "--out", str(tmp_path / "m")]) == 2
    assert "unknown task 'bogus'" in capsys.readouterr().err


def test_other_tasks_flags_and_files_are_refused(tmp_path, capsys):
    base = ["evaluate", "--split", "test", "--episodes", "2", "--out", str(tmp_path / "o")]
    cases = [
        (["--method", "nomap-multion"], "needs a checkpoint folder"),
        (["--method", "scripted-multion", "--early-termination"], "does not take --early-termination"),
        (["--method", "scripted-multion", "--level", "hard"], "does not take --level"),
        (["--method", f"{HTP}-oracle-closeness-colour-nav-multion", "--closeness", "x"], "take --closeness"),
        (["--method", f"{HTP}-multion", "--processes", "2"], "does not take --processes"),
        (["--method", f"{HTP}-multion", "--exploration", "x"], "does not take --exploration"),
        (["--method", "scripted-multion", "--set", "htp.score_distance_weight=0.3"], "no HTP config"),
    ]
    for extra, expect in cases:
        assert cli.main([*base, *extra]) == 2
        err = capsys.readouterr().err
        assert expect in err and err.count("\n") == 1, err
    gen = ["generate", "--split", "test", "--episodes", "1", "--no-progress"]
    assert cli.main([*gen, "--task", "multion", "--out", str(tmp_path / "m")]) == 0
    assert cli.main([*gen, "--level", "default", "--out", str(tmp_path / "t")]) == 0
    multion_file, transport_file = dataset_path(tmp_path / "m", "test"), dataset_path(tmp_path / "t", "test")
    capsys.readouterr()
    for method, path, expect in [
        ("nomap", multion_file, "holds MultiON episodes"),
        ("scripted-multion", transport_file, "is 'longhot-episodes', not 'longhot-multion-episodes'"),
    ]:
        argv = ["evaluate", "--method", method, "--episodes-file", str(path), "--out", str(tmp_path / "o")]
        if method == "nomap":
            argv += ["--checkpoint", str(tmp_path)]
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert expect in err and err.count("\n") == 1, err
    assert not (tmp_path / "o").exists()


def test_the_table_is_built_from_metrics_files(scripted_out, tmp_path, capsys):
    from longhot_mjx.evaluation.multion import main

    assert main([f"Scripted={scripted_out}"]) == 0
    table = capsys.readouterr().out
    assert table.splitlines()[0] == "| | Method | N | Success | Progress | SPL | PPL |"
    assert (
        f"| 1 | Scripted | {N} | 100.0 [" in table
        and "1. `longhot evaluate --method scripted-multion" in table
    )
    other = tmp_path / "metrics.json"
    other.write_text(json.dumps({"method": "nomap", "episodes": 1}))
    assert main([f"NoMap={other}"]) == 2
    assert "not the metrics.json of a MultiON method" in capsys.readouterr().err
