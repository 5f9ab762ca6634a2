"""Markdown result tables from metrics.json documents."""

from __future__ import annotations

import json

import pytest

from longhot_mjx.errors import LongHotError
from longhot_mjx.evaluation.report import markdown_table, read_metrics


def doc(method, success):
    d = {"method": method, "episodes": 10, "commit": "abc1234", "device": "CPU: test", "seconds": 12.3}
    for k in ("success", "progress", "spl", "ppl", "picked"):
        d[k] = {"mean": success, "ci95": [success / 2, min(1.0, success * 1.5)]}
    d["energy"] = {"mean": 0.25, "ci95": [0.2, 0.3]}
    d["command"] = f"longhot evaluate --method {method} --out x"
    return d


def test_table_rows_and_provenance():
    text = markdown_table([doc("nomap", 0.4), doc("scripted", 1.0)], labels=["NoMap", "Scripted"])
    lines = text.splitlines()
    assert lines[0] == (
        "| | Method | N | Success | Progress | SPL | PPL | Energy | %Picked | SPL-R | PPL-R | Episodes |"
    )
    # A document from before SPL-R and the dataset version: dashes, and version 1.
    assert lines[2] == (
        "| 1 | NoMap | 10 | 40.0 [20.0, 60.0] | 40.0 [20.0, 60.0] | 40.0 [20.0, 60.0] | 40.0 [20.0, 60.0] "
        "| 0.25 [0.20, 0.30] | 40.0 [20.0, 60.0] | — | — | v1 |"
    )
    new = doc("scripted", 1.0)
    new["spl_r"] = new["ppl_r"] = {"mean": 0.8, "ci95": [0.75, 0.85]}
    new["source"] = {"dataset_version": "2"}
    assert markdown_table([new]).splitlines()[2].endswith("| 80.0 [75.0, 85.0] | 80.0 [75.0, 85.0] | v2 |")
    assert "2. `longhot evaluate --method scripted --out x` — commit abc1234, CPU: test, 12 s" in text
    with pytest.raises(ValueError, match="one label"):
        markdown_table([doc("a", 0.1)], labels=[])


def test_read_metrics_names_bad_files(tmp_path):
    good = tmp_path / "m.json"
    good.write_text(json.dumps(doc("nomap", 0.5)))
    assert read_metrics(good)["method"] == "nomap"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"method": "x"}))
    with pytest.raises(LongHotError, match="missing"):
        read_metrics(bad)
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(LongHotError, match="not a readable"):
        read_metrics(tmp_path / "broken.json")


def test_report_entry_point_writes_the_file(tmp_path, capsys):
    from longhot_mjx.evaluation.report import main

    m = tmp_path / "m.json"
    m.write_text(json.dumps(doc("nomap", 0.5)))
    out = tmp_path / "t.md"
    assert main(["--out", str(out), "--title", "Standard", "--intro", "Why.", f"NoMap={m}"]) == 0
    text = out.read_text()
    assert text.startswith("# Standard\n\nWhy.\n\n| | Method |") and "| 1 | NoMap | 10 |" in text
    # A label may hold "=" (an override in its name): the entry splits at the last one.
    assert main(["--out", str(out), "--title", "x", f"NoMap, htp.closeness_threshold=0.8={m}"]) == 0
    assert "| 1 | NoMap, htp.closeness_threshold=0.8 | 10 |" in out.read_text()
    assert main(["--out", str(out), "--title", "x", "nolabel"]) == 2
    assert "LABEL=METRICS_JSON" in capsys.readouterr().err


def test_console_table_columns_line_up_for_long_method_names():
    from longhot_mjx.evaluation.evaluate import format_table

    lines = format_table([doc("htp-nearest-frontier-colour-nav", 0.875), doc("scripted", 1.0)]).splitlines()
    assert len({len(line) for line in lines}) == 1  # header, rule and rows all as wide
    col = lines[0].index("Success") + len("Success")  # right-aligned: cells end under their header
    assert lines[2][:col].endswith("87.5 [43.8,100.0]") and lines[3][:col].endswith("100.0 [50.0,100.0]")
    assert lines[2].startswith("htp-nearest-frontier-colour-nav ") and lines[3].split()[:2] == [
        "scripted",
        "10",
    ]
