"""Every ```python snippet of README.md and docs/*.md runs.

Conventions (docs/studies.md and mkdocs' rendering are unaffected by them):

* ```python            — executed, each snippet on its own, in a fresh namespace with a
                          temporary working directory;
* ```python skip       — illustrative only, never executed (a fragment, pseudo-code, or
                          needing files a reader has and the tests do not);
* ```python needs-data — executed only when the data folder ($OCPKIT_DATA, ../shared/data)
                          exists; snippets that mention ``runmad`` are treated the same way.

``KNOWN_FAILURES`` lists snippets of docs this file does not own that fail today, with the
reason (reported, xfail non-strict) — remove an entry when its snippet is fixed.
"""
from __future__ import annotations

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"^```python([^\n`]*)\n(.*?)^```[ \t]*$", re.S | re.M)

KNOWN_FAILURES: dict[str, str] = {}


def _snippets():
    files = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    out = []
    for f in files:
        for i, m in enumerate(FENCE.finditer(f.read_text())):
            flags = set(m.group(1).split())
            rel = f.relative_to(ROOT).as_posix()
            out.append(pytest.param(rel, i, flags, m.group(2), id=f"{rel}#{i}"))
    return out


def _have_data() -> bool:
    from ocpkit.data import data_dir
    try:
        return data_dir(must_exist=True).is_dir()
    except Exception:  # noqa: BLE001
        return False


SNIPPETS = _snippets()


def test_there_are_snippets():
    assert len(SNIPPETS) >= 3


@pytest.mark.parametrize("doc, index, flags, code", SNIPPETS)
def test_snippet_runs(doc, index, flags, code, tmp_path, monkeypatch, request):
    if "skip" in flags:
        pytest.skip("marked ```python skip (illustrative)")
    if ("needs-data" in flags or "runmad" in code) and not _have_data():
        pytest.skip("needs the data folder")
    key = f"{doc}#{index}"
    if key in KNOWN_FAILURES:
        request.applymarker(pytest.mark.xfail(reason=KNOWN_FAILURES[key], strict=False))
    monkeypatch.chdir(tmp_path)
    import matplotlib
    matplotlib.use("Agg", force=True)
    exec(compile(code, f"{doc} (snippet {index})", "exec"), {"__name__": f"doc_snippet_{index}"})
