"""Property-based fuzzing of the command line (Hypothesis).

Valid task files (double integrator, pendulum swing-up), tracking-data files and result folders
are mutated — fields replaced by values of the wrong type, out of range, non-finite, deleted or
added, bytes flipped, files truncated — and ``ocpkit solve`` is run on them.  The property:
every run either succeeds (exit 0, or 1 = not converged) and leaves a result folder that loads
(both files from one save), or exits 2 (bad input) / 3 (internal error) with exactly one line on
stderr and nothing written.  Commands run in-process (``ocpkit.cli.main``) for speed; a few
run as subprocesses.  ``derandomize=True``: the same examples on every CI run.
"""

from __future__ import annotations

import copy
import json
import math
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ocpkit.cli import main
from ocpkit.results import Result
from ocpkit.task import find_task

SETTINGS = dict(
    deadline=None,
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
BASES = {n: tomllib.loads(find_task(n).read_text()) for n in ("double-integrator", "pendulum-swingup")}

WEIRD = [
    0,
    -1,
    1,
    2,
    3,
    105,
    -200,
    10**9,
    0.0,
    -0.5,
    0.5,
    1e308,
    math.inf,
    -math.inf,
    math.nan,
    "",
    "x",
    "two",
    "theta",
    True,
    [],
    [1, "x"],
    ["theta"],
    [0, -1],
    {},
    {"a": 1},
    {"value": 0},
]


# ----------------------------------------------------------------------------- TOML writing
def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v == math.inf else "-inf" if v == -math.inf else repr(v))
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def toml_text(spec: dict) -> str:
    """Every key at the top level, tables inline (valid TOML for any nesting)."""
    return "".join(f"{json.dumps(str(k))} = {toml_value(v)}\n" for k, v in spec.items())


def paths(obj, prefix=()):
    """Every (container path, key) in a nested dict/list."""
    items = obj.items() if isinstance(obj, dict) else enumerate(obj) if isinstance(obj, list) else []
    for k, v in items:
        yield prefix + (k,)
        yield from paths(v, prefix + (k,))


def get_parent(obj, path):
    for k in path[:-1]:
        obj = obj[k]
    return obj


@st.composite
def mutated_task(draw):
    """(base task name, mutated spec as TOML bytes)."""
    base = draw(st.sampled_from(sorted(BASES)))
    spec = copy.deepcopy(BASES[base])
    for _ in range(draw(st.integers(1, 3))):
        ps = list(paths(spec))
        op = draw(st.sampled_from(["set", "set", "set", "delete", "add"]))
        if not ps:
            break
        path = draw(st.sampled_from(ps))
        parent = get_parent(spec, path)
        if op == "set":
            parent[path[-1]] = copy.deepcopy(draw(st.sampled_from(WEIRD)))
        elif op == "delete":
            del parent[path[-1]]
        else:
            target = parent[path[-1]] if isinstance(parent[path[-1]], dict) else spec
            target[
                draw(
                    st.sampled_from(
                        ["extra", "nodes", "value", "lower", "upper", "type", "seed", "time_scale", "options", "weight"]
                    )
                )
            ] = copy.deepcopy(draw(st.sampled_from(WEIRD)))
    text = toml_text(spec).encode()
    if draw(st.integers(0, 4)) == 0:  # byte-level damage: flip, truncate or insert
        i = draw(st.integers(0, max(len(text) - 1, 0)))
        kind = draw(st.sampled_from(["flip", "truncate", "insert"]))
        if kind == "flip":
            text = text[:i] + bytes([text[i] ^ draw(st.integers(1, 255))]) + text[i + 1 :]
        elif kind == "truncate":
            text = text[:i]
        else:
            text = text[:i] + draw(st.binary(min_size=1, max_size=4)) + text[i:]
    return base, text


def run(capsys, *args) -> tuple[int, list[str]]:
    capsys.readouterr()
    rc = main([str(a) for a in args])
    return rc, [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]


def assert_contract(rc: int, err: list[str], out: Path, what: str):
    """Success leaves a loadable result; an error one stderr line and nothing written."""
    assert rc in (0, 1, 2, 3), (what, rc, err)
    if rc in (0, 1):
        Result.load(out)  # raises on a corrupt or mismatched pair
    else:
        assert len(err) == 1, (what, err)
        assert err[0].startswith(("ocpkit: error: ", "ocpkit: internal error: ")), (what, err)
        assert not out.exists(), (what, err, sorted(p.name for p in out.rglob("*")))


# ----------------------------------------------------------------------------- task files
@settings(max_examples=60, **SETTINGS)
@given(case=mutated_task())
def test_fuzz_task_files(capsys, case):
    base, text = case
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "task.toml"
        f.write_bytes(text)
        out = Path(d) / "out"
        rc, err = run(capsys, "solve", f, "--out", out, "--quiet", "--max-iter", "15")
        assert_contract(rc, err, out, text[:2000])


# ----------------------------------------------------------------------------- result folders
@pytest.fixture(scope="module")
def result_folder(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("fuzz") / "di"
    assert main(["solve", "double-integrator", "--out", str(d), "--quiet"]) == 0
    return d


ARRAYS = st.sampled_from(["x", "u", "xdot", "z", "time", "run_id"])
BAD_ARRAYS = st.sampled_from(
    [
        np.zeros(5),
        np.zeros((101, 3)),
        np.zeros((0, 2)),
        np.full((101, 2), np.nan),
        np.zeros((101, 2, 1)),
        np.array(["a", "b"]),
        np.array(3.0),
        np.zeros((50, 1)),
        np.array("other-run"),
    ]
)


@st.composite
def result_mutation(draw):
    ops = []
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(
            st.sampled_from(
                ["json-set", "json-delete", "json-replace", "npz-set", "npz-delete", "npz-bytes", "json-bytes"]
            )
        )
        if kind == "json-set":
            ops.append(
                (
                    kind,
                    draw(
                        st.sampled_from(
                            [
                                "status",
                                "message",
                                "iterations",
                                "objective",
                                "params",
                                "state_names",
                                "control_names",
                                "terms",
                                "extra",
                                "run_id",
                                "wall_time",
                            ]
                        )
                    ),
                    draw(st.sampled_from(WEIRD[:-1] + [None])),
                )
            )
        elif kind == "json-delete":
            ops.append((kind, draw(st.sampled_from(["status", "params", "state_names", "run_id", "objective"])), None))
        elif kind == "json-replace":
            ops.append((kind, None, draw(st.sampled_from(WEIRD))))
        elif kind in ("npz-set", "npz-delete"):
            ops.append((kind, draw(ARRAYS), draw(BAD_ARRAYS)))
        else:
            ops.append((kind, draw(st.integers(0, 10**6)), draw(st.sampled_from(["truncate", "flip"]))))
    return ops


def apply_result_mutation(g: Path, ops):
    for kind, key, val in ops:
        jp, npz = g / "result.json", g / "trajectories.npz"
        if kind.startswith("json") and kind != "json-bytes" and not jp.exists():
            continue
        if kind in ("json-set", "json-delete"):
            try:
                meta = json.loads(jp.read_text())
            except (ValueError, UnicodeDecodeError):
                continue
            if not isinstance(meta, dict):
                continue
            if kind == "json-set":
                meta[key] = val if not (isinstance(val, float) and not math.isfinite(val)) else str(val)
            else:
                meta.pop(key, None)
            jp.write_text(json.dumps(meta))
        elif kind == "json-replace":
            jp.write_text(json.dumps(val if not (isinstance(val, float) and not math.isfinite(val)) else None))
        elif kind in ("npz-set", "npz-delete"):
            try:
                with np.load(npz) as a:
                    arrays = {k: a[k] for k in a.files}
            except Exception:  # noqa: BLE001 - already damaged by an earlier op
                continue
            if kind == "npz-set":
                arrays[key] = val
            else:
                arrays.pop(key, None)
            np.savez(npz, **arrays)
        else:
            p = npz if kind == "npz-bytes" else jp
            if not p.exists():
                continue
            b = p.read_bytes()
            i = key % max(len(b), 1)
            p.write_bytes(b[:i] if val == "truncate" else b[:i] + bytes([b[i] ^ 0x5A]) + b[i + 1 :] if b else b)


@settings(max_examples=40, **SETTINGS)
@given(ops=result_mutation())
def test_fuzz_result_folders_as_guess(capsys, result_folder, ops):
    with tempfile.TemporaryDirectory() as d:
        g = Path(d) / "guess"
        shutil.copytree(result_folder, g)
        apply_result_mutation(g, ops)
        out = Path(d) / "out"
        rc, err = run(capsys, "solve", "double-integrator", "--guess", g, "--out", out, "--quiet", "--max-iter", "15")
        assert_contract(rc, err, out, repr(ops))


# ----------------------------------------------------------------------------- data files
STO = (
    "tracking\nversion=1\nnRows=5\nnColumns=2\ninDegrees=no\nendheader\ntime\ttheta\n"
    "0\t0\n0.25\t0.2\n0.5\t0.5\n0.75\t0.8\n1\t1\n"
)


@st.composite
def mutated_sto(draw):
    lines = STO.splitlines()
    for _ in range(draw(st.integers(1, 3))):
        i = draw(st.integers(0, len(lines) - 1)) if lines else 0
        op = draw(st.sampled_from(["delete", "replace", "duplicate", "field"]))
        if not lines:
            break
        if op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "replace":
            lines[i] = draw(
                st.sampled_from(
                    [
                        "",
                        "endheader",
                        "nRows=x",
                        "nRows=0",
                        "inDegrees=maybe",
                        "time\ttime",
                        "time\ttheta\textra",
                        "0\tnan",
                        "x\t1",
                        "1e400\t0",
                        "0.1\t0.2\t0.3",
                        "theta\ttime",
                    ]
                )
            )
        else:
            parts = lines[i].split("\t")
            parts[draw(st.integers(0, len(parts) - 1))] = draw(st.sampled_from(["", "inf", "-0", "1e-300", "é"]))
            lines[i] = "\t".join(parts)
    body = ("\n".join(lines) + "\n").encode()
    if draw(st.booleans()) and body:
        i = draw(st.integers(0, len(body) - 1))
        body = body[:i] + draw(st.sampled_from([b"\xff", b"\xc3", b"\x00", b""])) + body[i:]
    typ = draw(st.sampled_from(["angle", "angle", "GRF"]))
    return body, typ


@settings(max_examples=30, **SETTINGS)
@given(case=mutated_sto())
def test_fuzz_tracking_data_files(capsys, case):
    body, typ = case
    with tempfile.TemporaryDirectory() as d:
        data = Path(d) / "data.sto"
        data.write_bytes(body)
        f = Path(d) / "task.toml"
        f.write_text(
            find_task("double-integrator").read_text() + f'\n[[objectives]]\nterm = "track-data"\n'
            f'options = {{ file = "{data}", type = "{typ}", nodes = "all" }}\n'
        )
        out = Path(d) / "out"
        rc, err = run(capsys, "solve", f, "--out", out, "--quiet", "--max-iter", "15")
        assert_contract(rc, err, out, body.decode(errors="replace"))


# ----------------------------------------------------------------------------- subprocesses
@settings(max_examples=3, **SETTINGS)
@given(case=mutated_task())
def test_fuzz_task_files_subprocess(case):
    """The same property through the installed entry point (a separate interpreter)."""
    base, text = case
    with tempfile.TemporaryDirectory() as d:
        f = Path(d) / "task.toml"
        f.write_bytes(text)
        out = Path(d) / "out"
        p = subprocess.run(
            [sys.executable, "-m", "ocpkit.cli", "solve", str(f), "--out", str(out), "--quiet", "--max-iter", "15"],
            capture_output=True,
            text=True,
            timeout=300,
        )
        assert "Traceback" not in p.stderr
        assert_contract(p.returncode, [ln for ln in p.stderr.splitlines() if ln.strip()], out, text[:2000])
