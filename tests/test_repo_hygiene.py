"""The repository speaks of the product, not of how it was made.

No work-log numbering (a numbered work session), no run ordinals (a run named by its place in
a series), no paths into one machine's temporary folder, anywhere in the repository (code, docs, comments, task files); and
the docs cite published sources or their own pages, not a specification outside the
repository. The patterns are assembled from pieces so that this file does not match itself.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

ORDINALS = (
    "third fourth fifth sixth seventh eighth ninth tenth eleventh twelfth thirteenth "
    "fourteenth fifteenth sixteenth seventeenth eighteenth nineteenth twentieth"
).split()
TMP = "/" + "tmp" + "/"
PATTERNS = {
    "work-log numbering": re.compile(r"\b[Ss]ession" + r" [0-9]"),
    "a run ordinal": re.compile(r"\b(?:" + "|".join(ORDINALS) + r")" + r" runs?\b", re.I),
    "a temporary path": re.compile(r"(?:^|[^\w.~])" + re.escape(TMP) + r"[\w.-]"),
}
DOC_PATTERNS = {
    "a citation of a specification outside the repository": re.compile("spec" + r" §|shared/" + "spec"),
}
TEXT_SUFFIXES = {
    ".py",
    ".md",
    ".toml",
    ".txt",
    ".yml",
    ".yaml",
    ".cfg",
    ".ini",
    ".json",
    ".c",
    ".h",
    ".sh",
    ".in",
    ".rst",
    "",
}

# Occurrences in files other branches own, kept until their owners rewrite those lines: each
# (file, text) must still be there — a test below fails when one is gone, so the entry is removed.
PENDING: dict[str, str] = {}


def repo_files() -> list[Path]:
    try:
        out = subprocess.run(
            ["git", "-C", str(ROOT), "ls-files", "--cached", "--others", "--exclude-standard"],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.split("\n")
        files = [ROOT / f for f in out if f]
    except (OSError, subprocess.CalledProcessError):
        files = [p for p in ROOT.rglob("*") if ".git" not in p.parts and ".venv" not in p.parts]
    return [f for f in files if f.is_file() and (f.suffix in TEXT_SUFFIXES or f.name == "Makefile")]


def _hits(path: Path, patterns: dict) -> list[str]:
    try:
        text = path.read_text()
    except (UnicodeDecodeError, OSError):
        return []
    rel = path.relative_to(ROOT).as_posix()
    out = []
    for no, line in enumerate(text.splitlines(), 1):
        if rel in PENDING and PENDING[rel] in line:
            continue
        for what, pat in patterns.items():
            if pat.search(line):
                out.append(f"{rel}:{no}: {what}: {line.strip()[:120]}")
    return out


def test_no_work_log_numbering_run_ordinals_or_temporary_paths():
    hits = [h for f in repo_files() for h in _hits(f, PATTERNS)]
    assert not hits, "\n".join(hits)


def test_docs_cite_no_outside_specification():
    docs = [ROOT / "README.md", ROOT / "CHANGELOG.md", *(ROOT / "docs").rglob("*.md")]
    hits = [h for f in docs if f.is_file() for h in _hits(f, DOC_PATTERNS)]
    assert not hits, "\n".join(hits)


@pytest.mark.parametrize("rel", sorted(PENDING))
def test_pending_entries_are_still_needed(rel):
    path = ROOT / rel
    assert path.is_file() and PENDING[rel] in path.read_text(), (
        f"{rel} no longer contains {PENDING[rel]!r}: remove its entry from PENDING"
    )


@pytest.mark.parametrize(
    "line, what",
    [
        ("measured in sess" + "ion 7", "work-log numbering"),
        ("the twelfth" + " run took 8 min", "a run ordinal"),
        ("ocpkit paper --out " + TMP + "paper-s14", "a temporary path"),
    ],
)
def test_patterns_catch_what_they_should(line, what, tmp_path):
    assert PATTERNS[what].search(line)


@pytest.mark.parametrize(
    "line",
    [
        "the first run builds the model; a second run reuses it",
        "tmp_path / 'results'",
        "tempfile.mkdtemp()",
        "os.path.join(tmp, 'x')",
        "a session of IPOPT",
        "the fifth element",
    ],
)
def test_patterns_leave_ordinary_prose_alone(line):
    assert not any(p.search(line) for p in PATTERNS.values())


def test_readme_is_a_front_page():
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) < 200, f"README.md has {len(lines)} lines (a front page: < 200)"
    text = "\n".join(lines)
    for cmd in ("make demo", "make test"):
        assert cmd in text
    makefile = (ROOT / "Makefile").read_text()
    assert re.search(r"^demo:", makefile, re.M) and re.search(r"^test:", makefile, re.M)
    for m in re.finditer(r"\]\(((?:docs/)?[\w./-]+\.(?:md|png))\)", text):
        assert (ROOT / m.group(1)).is_file(), f"README links to a missing file {m.group(1)}"
