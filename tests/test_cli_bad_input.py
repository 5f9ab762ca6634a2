"""Bad input to every `longhot` sub-command: refused with exit 2 and one line naming the problem, no
traceback, nothing left behind (the table of tests/badinput_cases.py, run in-process by tests/badinput.py),
and random mutations of valid episode files and metrics parts, which load or merge, or fail in one line.
"""

from __future__ import annotations

import copy
import errno
import gzip
import json
import re
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from badinput import build_sandbox, run_case
from badinput_cases import CASES
from longhot_mjx import cli, files
from longhot_mjx.errors import EpisodeError


@pytest.fixture(scope="module")
def sandbox(tmp_path_factory):
    return build_sandbox(tmp_path_factory.mktemp("badinput"))


def test_the_table_covers_every_sub_command():
    assert set(cli.COMMANDS) <= {c.command for c in CASES}
    assert len(CASES) >= 150 and len({(c.command, c.kind) for c in CASES}) == len(CASES)


@pytest.mark.parametrize("command", sorted({c.command for c in CASES}))
def test_bad_input_is_refused_in_one_line_leaving_nothing(command, sandbox, tmp_path):
    mine = [(i, case) for i, case in enumerate(CASES) if case.command == command]
    results = [run_case(case, sandbox, tmp_path / f"{i:03d}") for i, case in mine]
    failed = [r.describe() for r in results if not r.ok]
    assert not failed, f"{len(failed)} of {len(results)} cases:\n" + "\n".join(failed)


# -- mutations of valid files -------------------------------------------------------------------

JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(min_value=-(2**70), max_value=2**70)
    | st.floats(allow_nan=False, allow_infinity=False)
    | st.text(max_size=6),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=5,
)


def _key_paths(doc, prefix=()):
    """Every path (tuple of keys and indices) of a value inside `doc`."""
    out = []
    items = doc.items() if isinstance(doc, dict) else enumerate(doc) if isinstance(doc, list) else ()
    for k, v in items:
        out.append((*prefix, k))
        out += _key_paths(v, (*prefix, k))
    return out


def _mutate(doc, data):
    """`doc` (a copy) with one value replaced, removed, or a key added, drawn by hypothesis."""
    doc = copy.deepcopy(doc)
    paths = _key_paths(doc)
    path = paths[data.draw(st.integers(0, len(paths) - 1), label="path")]
    parent = doc
    for k in path[:-1]:
        parent = parent[k]
    action = data.draw(st.sampled_from(["replace", "remove", "add"]), label="action")
    if action == "replace":
        parent[path[-1]] = data.draw(JSON_VALUES, label="value")
    elif action == "remove":
        del parent[path[-1]]
    elif isinstance(parent, dict):
        parent[data.draw(st.text(min_size=1, max_size=5), label="key")] = data.draw(JSON_VALUES)
    else:
        parent.append(data.draw(JSON_VALUES, label="value"))
    return doc, path, action


@settings(max_examples=40, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_mutated_episode_files_load_or_fail_in_one_error(sandbox, data):
    from longhot_mjx.scenes.dataset import load_dataset

    raw = (sandbox / "eps.json.gz").read_bytes()
    if data.draw(st.booleans(), label="bytes"):  # damage the compressed bytes
        cut = data.draw(st.integers(0, len(raw) - 1), label="at")
        flip = data.draw(st.integers(1, 255), label="xor")
        raw = raw[:cut] + bytes([raw[cut] ^ flip]) + raw[cut + 1 :]
        if data.draw(st.booleans(), label="truncate"):
            raw = raw[:cut]
    else:
        doc, _, _ = _mutate(json.loads(gzip.decompress(raw)), data)
        raw = gzip.compress(json.dumps(doc).encode(), mtime=0)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "e.json.gz"
        path.write_bytes(raw)
        try:
            loaded = load_dataset(path, validate=True)
        except EpisodeError as err:
            assert "\n" not in str(err) and str(path) in str(err)
        else:
            assert len(loaded) == len(loaded.episodes) >= 1


@settings(max_examples=150, deadline=None, database=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_mutated_metrics_parts_merge_or_fail_in_one_line(sandbox, data, capsys):
    part, path, action = _mutate(json.loads((sandbox / "b" / "metrics.json").read_text()), data)
    with tempfile.TemporaryDirectory() as tmp:
        p, out = Path(tmp) / "p", Path(tmp) / "m"
        p.mkdir()
        (p / "metrics.json").write_text(json.dumps(part))
        capsys.readouterr()
        code = cli.main(["merge", str(sandbox / "a"), str(p), "--out", str(out)])
        err = capsys.readouterr().err
        if code == 2:
            assert len(err.strip().splitlines()) == 1 and err.startswith("longhot merge: error: ")
            assert not out.exists()
        else:
            assert code == 0, (path, action, err)
            merged = files.read_json(out / "metrics.json")  # strict JSON: no NaN
            assert merged["episodes"] == len(merged["records"]) == 2


# -- output problems found late -----------------------------------------------------------------


def test_a_failed_write_after_an_evaluation_keeps_its_results(tmp_path, monkeypatch, capsys):
    # The same episodes and settings as test_cli_evaluate's file test: its compiled rollout is reused.
    gen = ["generate", "--split", "val", "--level", "default", "--episodes", "2", "--objects", "2"]
    assert cli.main([*gen, "--out", str(tmp_path), "--no-progress"]) == 0
    real = files.write_bytes

    def full_disk(path, data):
        if Path(path).name == "metrics.json":
            raise OSError(errno.ENOSPC, "No space left on device", str(path))
        return real(path, data)

    monkeypatch.setattr(files, "write_bytes", full_disk)
    out = tmp_path / "ev"
    argv = ["evaluate", "--method", "scripted", "--episodes-file", str(tmp_path / "val" / "val.json.gz")]
    capsys.readouterr()
    assert cli.main([*argv, "--set", "max_steps=5", "--workers", "1", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "No space left on device" in err
    kept = Path(re.search(r"the results are kept in (\S+\.json)$", err).group(1))
    try:
        doc = files.read_json(kept)
        assert doc["method"] == "scripted" and len(doc["records"]) == 2 and doc["settings"]["seed"] == 0
    finally:
        kept.unlink()
    assert not (out / "metrics.json").exists()
