"""Every code block of README.md and docs/**/*.md that claims to run, runs.

The blocks of one page are executed in order, in one temporary working directory, the Python
blocks in one namespace (a tutorial builds on its earlier blocks). The fence's info string
says what happens to a block (MkDocs renders all of these; ``attr_list`` syntax in braces):

* ```` ```python ````                   executed;
* ```` ```python title="NAME.py" ````   written to that file (a module later blocks import; the
                                        page's folder is on ``sys.path``), not executed;
* ```` ```{.python .skip} ````          illustrative only, never executed (a fragment, or
                                        needing files a reader has and the tests do not);
* ```` ```{.python .needs-data} ````    executed only when the data folder ($OCPKIT_DATA,
                                        ../shared/data) exists; a block that mentions ``runmad``
                                        is treated the same way. Without the data, the rest of
                                        the page is skipped from there on;
* ```` ```toml title="NAME" ````        written to the file NAME (relative to the page's working
                                        directory) and parsed as TOML;
* ```` ```toml ````                     parsed as TOML (a fragment of a task file must be valid
                                        TOML on its own);
* ```` ```{.sh .run} ````               run with ``bash -e`` in the page's working directory, with
                                        the ``ocpkit`` command of this interpreter first on PATH;
* ```` ```sh ````, other languages      shown only (``make demo``, long solves).

``.skip`` also works on ``toml`` blocks. ``KNOWN_FAILURES`` lists pages (``doc``) or blocks
(``doc#index``) of docs this file does not own that fail today, with the reason (reported,
xfail non-strict) — remove an entry when it is fixed.
"""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FENCE = re.compile(r"^(?P<indent>[ \t]*)```(?P<info>[^\n`]*)\n(?P<body>.*?)^(?P=indent)```[ \t]*$", re.S | re.M)
ATTR = re.compile(r'(\.[\w-]+)|([\w-]+)="([^"]*)"|([\w+-]+)')
RUNNABLE = {"python", "toml", "sh", "bash"}

KNOWN_FAILURES: dict[str, str] = {}


@dataclass
class Block:
    doc: str
    index: int
    lang: str
    classes: set[str] = field(default_factory=set)
    attrs: dict[str, str] = field(default_factory=dict)
    code: str = ""
    info: str = ""
    line: int = 0


def parse_info(info: str) -> tuple[str, set[str], dict[str, str], list[str]]:
    """(language, classes, key="value" attributes, stray words) of a fence's info string."""
    s = info.strip()
    braced = s.startswith("{") and s.endswith("}")
    if braced:
        s = s[1:-1]
    lang, classes, attrs, stray = "", set(), {}, []
    for m in ATTR.finditer(s):
        cls, key, val, word = m.groups()
        if cls:
            if braced and not lang:
                lang = cls[1:]
            else:
                classes.add(cls[1:])
        elif key:
            attrs[key] = val
        elif word:
            if not braced and not lang:
                lang = word
            else:
                stray.append(word)
    return lang, classes, attrs, stray


def doc_files() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]


def blocks(path: Path) -> list[Block]:
    text = path.read_text()
    rel = path.relative_to(ROOT).as_posix()
    out = []
    for i, m in enumerate(FENCE.finditer(text)):
        lang, classes, attrs, _ = parse_info(m.group("info"))
        ind = len(m.group("indent"))
        code = (
            "\n".join(line[ind:] if line[:ind].strip() == "" else line for line in m.group("body").splitlines()) + "\n"
        )
        out.append(Block(rel, i, lang, classes, attrs, code, m.group("info"), text[: m.start()].count("\n") + 1))
    return out


def _have_data() -> bool:
    from ocpkit.data import data_dir

    try:
        return data_dir(must_exist=True).is_dir()
    except Exception:  # noqa: BLE001
        return False


def _runs(b: Block) -> bool:
    if "skip" in b.classes:
        return False
    return b.lang in ("python", "toml") or (b.lang in ("sh", "bash") and "run" in b.classes)


PAGES = [p.relative_to(ROOT).as_posix() for p in doc_files() if any(_runs(b) for b in blocks(p))]


def test_there_are_runnable_blocks():
    kinds = {b.lang for p in doc_files() for b in blocks(p) if _runs(b)}
    assert {"python", "toml", "sh"} <= kinds, kinds
    assert len(PAGES) >= 5


def test_fences_are_rendered_as_code():
    """A fence like ```` ```python skip ```` is not code to MkDocs (it shows the backticks as
    text); every marker must be in the braces syntax, or a key="value" attribute."""
    bad = []
    for p in doc_files():
        for b in blocks(p):
            lang, classes, attrs, stray = parse_info(b.info)
            if stray or (classes and not b.info.strip().startswith("{")):
                bad.append(f"{b.doc}:{b.line}: ```{b.info}")
    assert not bad, "fence markers MkDocs does not understand (use ```{.python .skip}):\n" + "\n".join(bad)


def test_parse_info():
    assert parse_info("python") == ("python", set(), {}, [])
    assert parse_info("{.python .skip}") == ("python", {"skip"}, {}, [])
    assert parse_info('toml title="my_task.toml"') == ("toml", set(), {"title": "my_task.toml"}, [])
    assert parse_info("python skip")[3] == ["skip"]


def _run_block(b: Block, cwd: Path, ns: dict) -> None:
    if "title" in b.attrs and b.lang not in ("sh", "bash"):
        target = cwd / b.attrs["title"]
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(b.code)
    if b.lang == "python" and "title" in b.attrs:
        compile(b.code, b.attrs["title"], "exec")  # a module: must at least compile
    elif b.lang == "python":
        exec(compile(b.code, f"{b.doc} (block {b.index}, line {b.line})", "exec"), ns)
    elif b.lang == "toml":
        data = tomllib.loads(b.code)  # raises on invalid TOML
        assert isinstance(data, dict)
    else:
        env = dict(os.environ)
        env["PATH"] = str(Path(sys.executable).parent) + os.pathsep + env.get("PATH", "")
        env.setdefault("MPLBACKEND", "Agg")
        p = subprocess.run(["bash", "-e", "-c", b.code], cwd=cwd, env=env, capture_output=True, text=True, timeout=900)
        assert p.returncode == 0, (
            f"{b.doc}:{b.line}: `{shlex.quote(b.code.strip())}` exited {p.returncode}\n"
            f"{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
        )


@pytest.fixture
def isolated_plugins(tmp_path, monkeypatch):
    """The page's folder on sys.path; plugins a page registers and modules it imports from its
    folder are removed afterwards, so later tests see the installed plugins only."""
    from ocpkit.plugins import get_plugin_manager, unregister

    monkeypatch.syspath_prepend(str(tmp_path))
    before = {name for name, _ in get_plugin_manager().list_name_plugin()}
    mods = set(sys.modules)
    yield
    for name, _ in list(get_plugin_manager().list_name_plugin()):
        if name not in before:
            unregister(name)
    for m in set(sys.modules) - mods:
        f = getattr(sys.modules[m], "__file__", None) or ""
        if f.startswith(str(tmp_path)):
            del sys.modules[m]


@pytest.mark.parametrize("doc", PAGES)
def test_page_blocks_run(doc, tmp_path, monkeypatch, request, isolated_plugins):
    if doc in KNOWN_FAILURES:
        request.applymarker(pytest.mark.xfail(reason=KNOWN_FAILURES[doc], strict=False))
    monkeypatch.chdir(tmp_path)
    import matplotlib

    matplotlib.use("Agg", force=True)
    ns: dict = {"__name__": f"doc_{Path(doc).stem}"}
    have_data = None
    for b in blocks(ROOT / doc):
        if not _runs(b):
            continue
        if "needs-data" in b.classes or "runmad" in b.code:
            have_data = _have_data() if have_data is None else have_data
            if not have_data:
                pytest.skip(f"{doc}: block at line {b.line} and later need the data folder")
        key = f"{doc}#{b.index}"
        if key in KNOWN_FAILURES:
            request.applymarker(pytest.mark.xfail(reason=KNOWN_FAILURES[key], strict=False))
        _run_block(b, tmp_path, ns)


# ---------------------------------------------------------------------------------------------
# the reference pages cover what is registered


HEADING = re.compile(r"^(#{2,4})\s+`([^`]+)`\s*$", re.M)


def doc_sections(files=None) -> dict[str, str]:
    """``{code name: section text}`` for every heading that is one code span (``### `name` ``)."""
    out: dict[str, str] = {}
    for f in files or doc_files():
        text = f.read_text()
        heads = list(HEADING.finditer(text))
        for k, h in enumerate(heads):
            end = len(text)
            for later in heads[k + 1 :]:
                if len(later.group(1)) <= len(h.group(1)):
                    end = later.start()
                    break
            out.setdefault(h.group(2), text[h.end() : end])
    return out


def _options(factory) -> list[str]:
    import inspect

    try:
        params = inspect.signature(factory).parameters.values()
    except (TypeError, ValueError):
        return []
    return [
        p.name for p in params if p.name not in ("self", "name") and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
    ]


def test_every_builtin_item_and_option_is_documented():
    """Every model, objective, constraint and transcription the ocpkit distribution registers
    has a section headed by its name in docs/, and the section names each of its options."""
    from ocpkit.plugins import registry

    reg, sections = registry(), doc_sections()
    missing = []
    for kind in ("models", "objectives", "constraints", "transcriptions"):
        for name, e in sorted(reg.entries[kind].items()):
            if e.distribution != "ocpkit":
                continue  # a third party's plugin installed here (the example plugin)
            sec = sections.get(name)
            if sec is None:
                missing.append(f"{kind[:-1]} {name!r}: no section headed `{name}` (docs/builtins.md)")
                continue
            missing += [
                f"{kind[:-1]} {name!r}: option `{opt}` not in its section"
                for opt in _options(e.factory)
                if f"`{opt}`" not in sec
            ]
    assert not missing, "\n".join(missing)


def test_every_cli_command_and_option_is_documented():
    import argparse

    from ocpkit import plugins

    # the commands of the ocpkit distribution's plugins (and the core's own), not a third party's
    # installed here (the example plugin's `final-state`)
    parser = argparse.ArgumentParser(prog="ocpkit")
    sub = parser.add_subparsers(dest="command")
    for impl in plugins.get_plugin_manager().hook.ocpkit_add_commands.get_hookimpls():
        if plugins._dists.get(impl.plugin_name, ("ocpkit",))[0] == "ocpkit":
            impl.function(subparsers=sub)
    sections = doc_sections([ROOT / "docs" / "cli.md"])
    missing = []
    for cmd, sp in sub.choices.items():
        sec = sections.get(f"ocpkit {cmd}")
        if sec is None:
            missing.append(f"`ocpkit {cmd}`: no section in docs/cli.md")
            continue
        for a in sp._actions:
            longs = [o for o in a.option_strings if o.startswith("--") and o != "--help"]
            if longs and not any(f"`{o}" in sec for o in longs):
                missing.append(f"`ocpkit {cmd}`: option {longs[0]} not in its section")
    assert not missing, "\n".join(missing)


def test_every_task_field_is_documented():
    from ocpkit.task import TOP_KEYS

    text = (ROOT / "docs" / "tasks.md").read_text()
    missing = sorted(k for k in TOP_KEYS if f"`{k}`" not in text)
    assert not missing, f"task fields not described in docs/tasks.md: {missing}"


def test_reference_checks_can_fail():
    """The coverage checks above see a missing section and a missing option."""
    sections = doc_sections()
    assert "effort" in sections and "`exponent`" in sections["effort"]
    assert "no-such-term" not in sections

    def factory(alpha, beta=1.0, name=None, **kw):
        return None

    assert _options(factory) == ["alpha", "beta"]
