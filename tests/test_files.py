"""Writers of `longhot_mjx.files`: atomic files and appended JSON lines."""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys

import pytest

from longhot_mjx import files
from longhot_mjx.errors import OutputError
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


def test_files_and_folders_follow_the_umask(tmp_path):
    from longhot_mjx.files import staged_folder

    old = os.umask(0o027)
    try:
        f = write_json(tmp_path / "a" / "metrics.json", {"x": 1})
        with staged_folder(tmp_path / "ck") as tmp:
            (tmp / "meta.json").write_text("{}")
        assert stat.S_IMODE(f.stat().st_mode) == 0o640
        assert stat.S_IMODE((tmp_path / "ck").stat().st_mode) == 0o750
        os.umask(0o022)
        f = write_json(tmp_path / "b.json", {})
        assert stat.S_IMODE(f.stat().st_mode) == 0o644  # readable by others, as open() would make it
    finally:
        os.umask(old)


def test_temporaries_of_dead_writers_are_removed_by_the_next_write(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True)
    dead_pid = int(dead.stdout)
    host = files.temp_prefix("x").split("-", 1)[1].rstrip(".")
    stale = tmp_path / f".metrics.json.{dead_pid}-{host}.k2j4h5g6.tmp"
    stale.write_text("half")
    live = tmp_path / f".metrics.json.{os.getppid()}-{host}.a1b2c3d4.tmp"  # a writer still running
    live.write_text("half")
    stale_dir = tmp_path / f".ck.{dead_pid}-{host}.z9y8x7w6.tmp"
    stale_dir.mkdir()
    write_json(tmp_path / "metrics.json", {"done": True})
    assert not stale.exists() and live.exists() and stale_dir.exists()  # only the file's own
    assert files.remove_stale_temporaries(tmp_path) == [stale_dir]
    assert files.remove_stale_temporaries(tmp_path, every_process=True) == [live]


def test_a_folder_is_replaced_whole_and_removed_whole(tmp_path):
    from longhot_mjx.files import remove_tree, staged_folder

    for i in range(2):
        with staged_folder(tmp_path / "ck") as tmp:
            (tmp / "step").write_text(str(i))
    assert (tmp_path / "ck" / "step").read_text() == "1"
    remove_tree(tmp_path / "ck")
    assert list(tmp_path.iterdir()) == []


def test_json_reader_caps_and_refusals(tmp_path):
    from longhot_mjx.errors import ConfigError

    cases = {
        "deep.json": ("[" * 100_000 + "]" * 100_000, "nested too deeply"),
        "nan.json": ('{"a": NaN}', "NaN is not a JSON number"),
        "bad.json": ("{oops", "not a valid JSON file"),
        "bin.json": (b"\xff\xfe", "not UTF-8"),
    }
    for name, (text, words) in cases.items():
        p = tmp_path / name
        p.write_bytes(text.encode() if isinstance(text, str) else text)
        with pytest.raises(ConfigError, match=words):
            files.read_json(p, ConfigError)
    big = tmp_path / "big.json"
    with big.open("wb") as f:
        f.truncate(2000)
    with pytest.raises(ConfigError, match="larger than"):
        files.read_json(big, ConfigError, max_bytes=1000)


def test_json_writer_names_a_nan_instead_of_writing_it(tmp_path):
    with pytest.raises(OutputError, match=r"records\[1\]\.spl is nan"):
        write_json(tmp_path / "m.json", {"records": [{"spl": 1.0}, {"spl": float("nan")}]})
    assert list(tmp_path.iterdir()) == []


def test_output_checks_before_any_work(tmp_path, monkeypatch):
    (tmp_path / "f").write_text("x")
    with pytest.raises(OutputError, match="is a file, not a folder"):
        files.check_output_folder(tmp_path / "f" / "out")
    with pytest.raises(OutputError, match="--out is empty"):
        files.check_output_folder("")
    assert files.check_output_folder(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["f"]  # nothing created by the check
    monkeypatch.setattr(files.shutil, "disk_usage", lambda p: shutil._ntuple_diskusage(10**9, 10**9, 4096))
    with pytest.raises(OutputError, match="is full"):
        files.check_output_folder(tmp_path / "out")
