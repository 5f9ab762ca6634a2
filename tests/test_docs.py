"""Citations of the task specification: every ``docs/task.md §N`` in the repository names a section of it.

Code, configs, tests, notebooks and documents cite the task's rules as ``docs/task.md §N`` (``§3-5`` and
``§3 and §7`` cite several); inside ``docs/`` the short form ``task.md §N`` is used. Section N exists when
``docs/task.md`` has a heading numbered N (``## 3. ...`` or ``### 3.2 ...``). Host-only, no JAX: a scan of
the repository's text files, well under a second.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterable, Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TASK = ROOT / "docs" / "task.md"
#: Files scanned for citations, by suffix (plus the CI script, which has none).
SUFFIXES = {".py", ".md", ".yaml", ".yml", ".toml", ".ipynb", ".sh", ".txt", ".cfg", ".ini"}
EXTRA_FILES = {Path(".ci") / "run"}
#: Folders never scanned: caches and packaging output (and every hidden folder but .ci).
SKIP_DIRS = {"__pycache__", "node_modules", "build", "dist"}

_REF = r"\d+(?:\.\d+)*"
#: A citation: ``task.md §3``, ``§3.2``, ``§3-5``, ``§3–4``, ``§3 and §7``; it may wrap after "task.md", also
#: inside a comment (``task.md`` at the end of one ``#`` line, ``§3`` at the start of the next).
CITATION = re.compile(rf"\btask\.md[\s#]+§\s?({_REF}(?:\s*[-–]\s*{_REF}|\s*(?:,|and|or)\s*§\s?{_REF})*)")
#: A numbered heading of docs/task.md.
HEADING = re.compile(rf"^#{{2,6}}\s+({_REF})\.?\s", re.MULTILINE)
#: A citation of the task's rules by a name that no document of the repository has.
FORMER = re.compile(r"\bSPEC\s*§")


def section_numbers(text: str) -> set[str]:
    """The section numbers of a document's numbered headings ("3", "3.2", ...)."""
    return set(HEADING.findall(text))


def expand(refs: str) -> list[str]:
    """The sections of one citation's references: "3-5" -> 3, 4, 5; "3 and §7" -> 3, 7; "3.2" -> 3.2."""
    tokens = re.findall(rf"{_REF}|[-–]", refs)
    out: list[str] = []
    for i, tok in enumerate(tokens):
        if tok in "-–":
            continue
        prev = tokens[i - 2] if i >= 2 and tokens[i - 1] in "-–" else None
        if prev is not None and prev.isdigit() and tok.isdigit():
            out.extend(str(n) for n in range(int(prev) + 1, int(tok) + 1))
        else:
            out.append(tok)
    return out


def citations(text: str) -> list[tuple[int, str]]:
    """(line number, section) of every section that `text` cites, ranges expanded."""
    found = []
    for m in CITATION.finditer(text):
        line = text.count("\n", 0, m.start()) + 1
        found.extend((line, sec) for sec in expand(m.group(1)))
    return found


def citation_problems(texts: Iterable[tuple[str, str]], sections: set[str]) -> list[str]:
    """One line per citation of a missing section, and per citation of the former name, in `texts`."""
    problems = []
    for name, text in texts:
        for line, sec in citations(text):
            if sec not in sections:
                problems.append(f"{name}:{line}: cites docs/task.md §{sec}, which has no such section")
        for m in FORMER.finditer(text):
            line = text.count("\n", 0, m.start()) + 1
            problems.append(f"{name}:{line}: cites a document that is not in the repository")
    return problems


def repository_texts() -> Iterator[tuple[str, str]]:
    """(relative path, text) of every scanned file of the repository, this test file excepted (its
    examples cite missing sections on purpose)."""
    for folder, dirs, files in os.walk(ROOT):
        rel_dir = Path(folder).relative_to(ROOT)
        dirs[:] = sorted(
            d
            for d in dirs
            if d not in SKIP_DIRS and not d.endswith(".egg-info") and (not d.startswith(".") or d == ".ci")
        )
        for f in sorted(files):
            rel = rel_dir / f
            if (Path(f).suffix in SUFFIXES or rel in EXTRA_FILES) and ROOT / rel != Path(__file__).resolve():
                yield str(rel), (ROOT / rel).read_text(encoding="utf-8", errors="replace")


def test_task_document_has_sections_1_to_9():
    top = {s for s in section_numbers(TASK.read_text(encoding="utf-8")) if "." not in s}
    assert top == {str(n) for n in range(1, 10)}


def test_every_citation_names_a_section_of_the_task_document():
    sections = section_numbers(TASK.read_text(encoding="utf-8"))
    texts = list(repository_texts())
    assert citation_problems(texts, sections) == []
    # The scan reached the citing files (a wrong root or suffix list would pass vacuously).
    cited = {name for name, text in texts if citations(text)}
    assert {"README.md", "configs/env/transport.yaml", "longhot_mjx/env/rules.py"} <= cited
    assert sum(len(citations(text)) for _, text in texts) >= 36


def test_task_document_cross_references_resolve():
    text = TASK.read_text(encoding="utf-8")
    sections = section_numbers(text)
    refs = set(re.findall(rf"§({_REF})", text))
    assert refs and refs <= sections, sorted(refs - sections)


def test_readme_links_the_task_document():
    assert "](docs/task.md)" in (ROOT / "README.md").read_text(encoding="utf-8")


def test_a_citation_of_a_missing_section_is_reported():
    sections = {"1", "2", "3", "3.1", "7"}
    texts = [
        ("good.py", "rules (docs/task.md §3 and §7), levels (task.md §1-2), camera (docs/task.md §3.1, 2 m)"),
        ("bad.py", "x\nsee docs/task.md §9 for it"),
        ("range.yaml", "# docs/task.md §2–4"),
        ("sub.md", "docs/task.md §3.4"),
        ("wrapped.py", "    the rules of docs/task.md\n    §8)."),
        ("comment.yaml", "x\n# the rules of docs/task.md\n# §9."),
        ("old.py", "# the rules (SPEC §4)"),
    ]
    problems = citation_problems(texts, sections)
    assert problems == [
        "bad.py:2: cites docs/task.md §9, which has no such section",
        "range.yaml:1: cites docs/task.md §4, which has no such section",
        "sub.md:1: cites docs/task.md §3.4, which has no such section",
        "wrapped.py:1: cites docs/task.md §8, which has no such section",
        "comment.yaml:2: cites docs/task.md §9, which has no such section",
        "old.py:1: cites a document that is not in the repository",
    ]
    assert expand("3–5") == ["3", "4", "5"] and expand("3 and §7.2") == ["3", "7.2"]
