"""Parameter studies (ocpkit.study): sweeps, executors, chaining, reruns, worker deaths, errors.

Small pendulum problems only (31 nodes, well under a second per case).
"""
from __future__ import annotations

import csv
import json
import time
from pathlib import Path

import pytest

from ocpkit import study as studymod
from ocpkit import cli
from ocpkit.errors import OcpkitError, TaskError
from ocpkit.study import load_study, make_executor, run_study

import importlib.util

needs_dask = pytest.mark.skipif(importlib.util.find_spec("distributed") is None,
                                reason="the dask executor needs dask[distributed] (extra 'studies')")

LIST_STUDY = """
base = "pendulum-swingup"
chain = {chain}
[overrides]
nodes = 31
[sweep]
mode = "list"
"duration.value" = [3.0, 3.05, 3.1]
"""

GRID_STUDY = """
base = "pendulum-swingup"
[overrides]
nodes = 31
[sweep]
mode = "grid"
"duration.value" = [3.0, 3.5]
"objectives.effort.weight" = [1.0, 2.0]
"""

CRASH_PLUGIN = '''
import os
from pathlib import Path
import numpy as np
import ocpkit
from ocpkit import Objective

class Crash(Objective):
    """Zero objective whose construction kills the worker process (test only)."""
    name = "crash"
    def __init__(self, mode="never", log=""):
        if mode != "never" and log:
            with open(log, "a") as fh:
                fh.write("attempt\\n")
        if mode == "always" or (mode == "once" and len(Path(log).read_text().split()) == 1):
            os._exit(1)
    def bind(self, problem):
        return ocpkit.Binding(self, problem.layout.x[:1, :1])
    def evaluate(self, binding, V, grad):
        return 0.0, (np.zeros_like(V) if grad else None)

@ocpkit.hookimpl
def ocpkit_objectives():
    return {"crash": Crash}
'''


def main(argv):
    """``ocpkit`` with the study subcommands (added here too until cli.py registers them)."""
    import argparse
    from ocpkit import study_cli
    orig = cli._parser

    def parser():
        p = orig()
        sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
        if "study" not in sub.choices:
            study_cli.add_parsers(sub)
        return p
    cli._parser = parser
    try:
        return cli.main(argv)
    finally:
        cli._parser = orig


def _write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _rows(out: Path) -> list[dict]:
    with open(out / "summary.csv", newline="") as fh:
        return list(csv.DictReader(fh))


@needs_dask
def test_grid_and_list_local_vs_dask(tmp_path):
    grid = _write(tmp_path / "grid.toml", GRID_STUDY)
    lst = _write(tmp_path / "list.toml", LIST_STUDY.format(chain="false"))
    local = {k: run_study(p, tmp_path / f"{k}-local", executor="local", quiet=True)
             for k, p in (("grid", grid), ("list", lst))}
    ex = make_executor("dask")
    try:
        assert type(ex).__name__ == "DaskExecutor"
        remote = {k: run_study(p, tmp_path / f"{k}-dask", executor=ex, quiet=True)
                  for k, p in (("grid", grid), ("list", lst))}
    finally:
        ex.shutdown()
    for k in ("grid", "list"):
        a, b = local[k], remote[k]
        assert [r["case"] for r in a] == [r["case"] for r in b]
        assert len(a) == (4 if k == "grid" else 3)
        for ra, rb in zip(a, b):
            assert ra["state"] == rb["state"] == "converged"
            assert rb["objective"] == pytest.approx(ra["objective"], rel=1e-8)
    g = _rows(tmp_path / "grid-local")
    assert [r["case"] for r in g] == ["case_000_duration.value=3_effort_weight=1",
                                      "case_001_duration.value=3_effort_weight=2",
                                      "case_002_duration.value=3.5_effort_weight=1",
                                      "case_003_duration.value=3.5_effort_weight=2"]
    assert {"duration.value", "effort_weight", "state", "status", "iterations", "objective", "wall_time",
            "duration"} <= set(g[0])
    # the weight scales the objective and leaves the optimum alone
    assert float(g[1]["objective"]) == pytest.approx(2 * float(g[0]["objective"]), rel=1e-5)
    # each term's unweighted value is a column, and the weighted terms sum to the objective
    terms = json.loads((Path(g[1]["folder"]) / "result.json").read_text())["terms"]
    assert {f"J_{t}" for t in terms} <= set(g[1])
    assert sum(t["weight"] * float(g[1][f"J_{n}"]) for n, t in terms.items()) == \
        pytest.approx(float(g[1]["objective"]), rel=1e-9)
    assert float(g[1]["J_effort"]) == pytest.approx(float(g[0]["J_effort"]), rel=1e-4)
    assert (tmp_path / "grid-local" / "summary.png").stat().st_size > 1000
    for r in g:
        assert (Path(r["folder"]) / "result.json").is_file()


def test_chain_uses_previous_result_and_rerun_skips(tmp_path):
    chained = _write(tmp_path / "chained.toml", LIST_STUDY.format(chain="true"))
    free = _write(tmp_path / "free.toml", LIST_STUDY.format(chain="false"))
    rc = run_study(chained, tmp_path / "c", quiet=True)
    rf = run_study(free, tmp_path / "f", executor="local", quiet=True)
    assert all(r["state"] == "converged" for r in rc + rf)
    for i, r in enumerate(rc[1:], start=1):
        case = json.loads((Path(r["folder"]) / "case.json").read_text())
        assert case["spec"]["initial_guess"] == {"type": "result", "path": rc[i - 1]["folder"]}
        assert r["iterations"] < rf[i]["iterations"]
        assert r["objective"] == pytest.approx(rf[i]["objective"], rel=1e-4)
    for r in rc:   # each case's live progress, one line per 10 IPOPT iterations
        lines = (Path(r["folder"]) / "progress.log").read_text().splitlines()
        assert len(lines) == r["iterations"] // 10 + 1 and all(" iter " in ln for ln in lines)
    before = {r["case"]: (Path(r["folder"]) / "result.json").stat().st_mtime_ns for r in rc}
    again = run_study(chained, tmp_path / "c", quiet=True)
    assert [r["state"] for r in again] == ["reused"] * 3
    assert [r["objective"] for r in again] == [r["objective"] for r in rc]
    assert {r["case"]: (Path(r["folder"]) / "result.json").stat().st_mtime_ns for r in again} == before
    assert len(_rows(tmp_path / "c")) == 3


def _crash_study(tmp_path: Path) -> Path:
    base = (Path(__file__).parents[1] / "plugins/ocpkit_pendulum/tasks/pendulum-swingup.toml").read_text()
    base = base.replace("nodes = 101", "nodes = 31")
    base += '\n[[objectives]]\nterm = "crash"\nweight = 0.0\noptions = { mode = "never", log = "" }\n'
    _write(tmp_path / "crashbase.toml", base)
    _write(tmp_path / "crash_plugin.py", CRASH_PLUGIN)
    modes = ["never", "once", "always", "never"]
    logs = [str(tmp_path / f"log{i}") for i in range(4)]
    for p in logs:
        Path(p).write_text("")
    return _write(tmp_path / "crash.toml", f"""
base = "crashbase.toml"
plugins = ["crash_plugin.py"]
[sweep]
mode = "list"
"objectives.crash.options.mode" = {json.dumps(modes)}
"objectives.crash.options.log" = {json.dumps(logs)}
""")


@pytest.mark.parametrize("executor", ["local", pytest.param("dask", marks=needs_dask)])
def test_worker_death_retried_once_then_failed(tmp_path, executor):
    st = _crash_study(tmp_path)
    rows = run_study(st, tmp_path / "out", executor=executor, quiet=True)
    csv_rows = _rows(tmp_path / "out")
    assert [r["case"] for r in csv_rows] == [r["case"] for r in rows]
    assert len(csv_rows) == 4 and len({r["case"] for r in csv_rows}) == 4
    states = [r["state"] for r in csv_rows]
    assert states == ["converged", "converged", "failed", "converged"]
    assert "worker died" in csv_rows[2]["error"]
    assert (tmp_path / "log1").read_text().split() == ["attempt"] * 2      # died once, then solved
    # died twice in a row: failed (each case has its own process, so a death is that case's)
    n = len((tmp_path / "log2").read_text().split())
    assert n == 2
    assert csv_rows[2]["attempts"] == str(n)
    # a rerun solves only the failed case again (and it dies again), rows stay unique
    rows2 = run_study(st, tmp_path / "out", executor=executor, quiet=True)
    assert [r["state"] for r in rows2] == ["reused", "reused", "failed", "reused"]
    assert len(_rows(tmp_path / "out")) == 4


def test_unknown_swept_field_names_file_and_field(tmp_path, capsys):
    bad = _write(tmp_path / "bad.toml", GRID_STUDY.replace("objectives.effort.weight", "objectives.effort.wieght"))
    with pytest.raises(TaskError, match=r"bad\.toml: field sweep\.'objectives\.effort\.wieght'.*no field 'wieght'"):
        load_study(bad)
    bad2 = _write(tmp_path / "bad2.toml", GRID_STUDY.replace("objectives.effort.weight", "constraints.circle.options.radius"))
    with pytest.raises(TaskError, match=r"bad2\.toml: field sweep\.'constraints\.circle\.options\.radius'"):
        load_study(bad2)
    assert main(["study", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ocpkit: error: ") and "wieght" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


@needs_dask
def test_unreachable_scheduler_is_a_quick_clear_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(studymod, "CONNECT_TIMEOUT", "2s")
    st = _write(tmp_path / "grid.toml", GRID_STUDY)
    t0 = time.perf_counter()
    with pytest.raises(OcpkitError, match=r"cannot connect to the Dask scheduler at tcp://127\.0\.0\.1:9"):
        make_executor("dask://127.0.0.1:9")
    assert main(["study", str(st), "--out", str(tmp_path / "o"), "--executor", "dask://127.0.0.1:9"]) == 2
    assert time.perf_counter() - t0 < 15
    err = capsys.readouterr().err
    assert err.startswith("ocpkit: error: cannot connect") and len(err.strip().splitlines()) == 1
    assert main(["study", str(st), "--executor", "spark"]) == 2


def test_cli_study_and_animate(tmp_path, capsys):
    st = _write(tmp_path / "list.toml", LIST_STUDY.format(chain="true"))
    assert main(["study", str(st), "--out", str(tmp_path / "o"), "--quiet"]) == 0
    assert "3 of 3 converged" in capsys.readouterr().out
    case = sorted((tmp_path / "o").glob("case_000*"))[0]
    assert main(["animate", str(case), "--out", str(tmp_path / "p.gif"), "--fps", "10"]) == 0
    from PIL import Image
    with Image.open(tmp_path / "p.gif") as im:
        assert im.n_frames == 31
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".p.")]   # no temp file left
    assert main(["animate", str(case), "--out", str(tmp_path / "p.avi")]) == 2


def test_shipped_example_study_is_valid():
    from importlib.resources import files
    p = Path(str(files("ocpkit") / "tasks" / "studies" / "curved-radius.toml"))
    st = load_study(p)
    assert st.chain and st.mode == "list" and st.first == "curved-running"
    radii = [c.values.get("radius") for c in st.cases]
    assert radii == [10.0, 5.0, 3.7, 2.5]
    for c in st.cases:
        circle = [k for k in c.spec["constraints"] if k.get("name") == "circle"][0]
        assert circle["options"]["radius"] == c.spec["initial_guess"]["offset"]["pelvis_tz"]
        assert c.spec["parameters"][0]["value"] == 2.7
