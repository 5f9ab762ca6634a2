"""Writers of `longhot_mjx.files`: atomic files and appended JSON lines."""

from __future__ import annotations

import json

import pytest

from longhot_mjx import files
from longhot_mjx.files import append_json_line, write_json


def test_json_lines_are_appended_one_per_row(tmp_path):
    out = tmp_path / "new" / "rows.jsonl"
    append_json_line(out, {"worlds": 16, "rate": 351.3})
    append_json_line(out, {"worlds": 32, "rate": 402.0})
    append_json_line(None, {"ignored": True})  # no file asked for: nothing written anywhere
    lines = out.read_text().splitlines()
    assert [json.loads(x) for x in lines] == [{"worlds": 16, "rate": 351.3}, {"worlds": 32, "rate": 402.0}]
    assert list(tmp_path.rglob("*")) == [tmp_path / "new", out]


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = write_json(tmp_path / "metrics.json", {"success": 0.5})

    def fail(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(files.os, "replace", fail)  # the temporary is written, the rename fails
    with pytest.raises(OSError, match="disk full"):
        write_json(path, {"success": 1.0})
    assert json.loads(path.read_text()) == {"success": 0.5}
    assert list(tmp_path.iterdir()) == [path]
