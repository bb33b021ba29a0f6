"""The core (src/ocpkit) knows no biomechanics, and ``ocpkit --help`` stays light.

Applications (the runMaD model, the paper of Nitschke et al. 2020, OpenSim files) are plugins;
the core's *code* — identifiers and string literals, not comments or docstrings — must not name
them.  And building the command line (every command, ``--help`` included) must not import
SymPy, cyipopt, OpenSim or matplotlib: plugin modules loaded at start-up import them lazily.
"""

from __future__ import annotations

import ast
import io
import json
import re
import subprocess
import sys
import tokenize
from pathlib import Path

import pytest

CORE = Path(__file__).resolve().parents[1] / "src" / "ocpkit"
#: Words the core's code must not contain (case-insensitive, inside identifiers and strings).
FORBIDDEN = re.compile(r"runmad|grf|muscles?|pelvis|calcaneus|calcn|contact[ _]?points?|body[ _]?weight", re.IGNORECASE)


def _docstrings(tree: ast.AST) -> set[tuple[int, int]]:
    """(line, column) of every docstring's string token."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if (
                body
                and isinstance(body[0], ast.Expr)
                and isinstance(body[0].value, ast.Constant)
                and isinstance(body[0].value.value, str)
            ):
                out.add((body[0].lineno, body[0].col_offset))
        # attribute docstrings (a bare string after an assignment) are documentation too
        for field in ("body", "orelse"):
            stmts = getattr(node, field, None)
            if not isinstance(stmts, list):
                continue
            for prev, st in zip(stmts, stmts[1:]):
                if (
                    isinstance(st, ast.Expr)
                    and isinstance(st.value, ast.Constant)
                    and isinstance(st.value.value, str)
                    and isinstance(prev, (ast.Assign, ast.AnnAssign))
                ):
                    out.add((st.lineno, st.col_offset))
    return out


def code_words(source: str) -> list[tuple[int, str]]:
    """(line, text) of every identifier and string literal of ``source`` that is code: comments
    and docstrings are left out."""
    docs = _docstrings(ast.parse(source))
    out = []
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.NAME:
            out.append((tok.start[0], tok.string))
        elif tok.type == tokenize.STRING and tok.start not in docs:
            out.append((tok.start[0], tok.string))
        elif tok.type == getattr(tokenize, "FSTRING_MIDDLE", -1):
            out.append((tok.start[0], tok.string))
    return out


def violations(source: str) -> list[str]:
    return [f"line {line}: {text[:60]}" for line, text in code_words(source) if FORBIDDEN.search(text)]


def test_the_checker_sees_code_and_ignores_comments_and_docstrings():
    src = '''"""runMaD docstring."""
# the pelvis in a comment
def f(muscle_count):
    """The GRF of a foot."""
    x = "calcn_r"
    return x
'''
    assert violations(src) == ["line 3: muscle_count", 'line 5: "calcn_r"']
    assert violations("def f():\n    '''body_weight'''\n    return 1\n") == []
    assert violations("w = 1\n'''Body weight, attribute docstring.'''\n") == []
    assert violations("def g():\n    return 'RunMaD'\n") == ["line 2: 'RunMaD'"]


@pytest.mark.parametrize("path", sorted(CORE.rglob("*.py")), ids=lambda p: str(p.relative_to(CORE)))
def test_core_code_names_no_biomechanics(path):
    bad = violations(path.read_text(encoding="utf-8"))
    assert not bad, f"{path.relative_to(CORE.parent)} names an application: {bad[:5]}"


def test_help_imports_no_heavy_module():
    """``ocpkit --help`` (every plugin's commands registered) imports neither SymPy, cyipopt,
    OpenSim nor matplotlib (checked in a fresh interpreter, by sys.modules, not by timing)."""
    code = (
        "import sys, contextlib, io\n"
        "from ocpkit.cli import main\n"
        "buf = io.StringIO()\n"
        "with contextlib.redirect_stdout(buf):\n"
        "    try:\n        main(['--help'])\n    except SystemExit as e:\n        code = e.code\n"
        "import json\n"
        "print(json.dumps({'code': code, 'help': buf.getvalue(), 'heavy': sorted(m for m in "
        "('sympy', 'cyipopt', 'opensim', 'matplotlib') if m in sys.modules)}))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["code"] == 0
    for cmd in ("solve", "run", "report", "paper", "fit-paths", "study", "animate"):
        assert cmd in got["help"], cmd
    assert got["heavy"] == []
