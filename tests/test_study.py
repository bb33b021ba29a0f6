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

needs_dask = pytest.mark.skipif(
    importlib.util.find_spec("distributed") is None,
    reason="the dask executor needs dask[distributed] (extra 'studies')",
)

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

class Slow(Crash):
    """Zero objective that sleeps on every evaluation (a solve that takes seconds; test only)."""
    name = "slow"
    def __init__(self, seconds=0.01):
        self.seconds = float(seconds)
    def evaluate(self, binding, V, grad):
        import time
        time.sleep(self.seconds)
        return super().evaluate(binding, V, grad)

@ocpkit.hookimpl
def ocpkit_objectives():
    return {"crash": Crash, "slow": Slow}
'''


def install_test_plugin(root: Path, monkeypatch) -> None:
    """Install CRASH_PLUGIN as the entry point ``crashplugin`` (group ``ocpkit``) of a
    distribution in ``root``, put ``root`` on the path of this process and of processes it
    starts (Dask workers), and reload the plugin manager."""
    import ocpkit.plugins as plugins

    from conftest import make_plugin_site

    env = make_plugin_site(root, CRASH_PLUGIN, "crashplugin")
    monkeypatch.syspath_prepend(str(root))
    monkeypatch.setenv("PYTHONPATH", env["PYTHONPATH"])
    monkeypatch.setattr(plugins, "_pm", None)
    monkeypatch.setattr(plugins, "_registry", None)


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
    local = {
        k: run_study(p, tmp_path / f"{k}-local", executor="local", quiet=True)
        for k, p in (("grid", grid), ("list", lst))
    }
    ex = make_executor("dask")
    try:
        assert type(ex).__name__ == "DaskExecutor"
        remote = {
            k: run_study(p, tmp_path / f"{k}-dask", executor=ex, quiet=True) for k, p in (("grid", grid), ("list", lst))
        }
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
    assert [r["case"] for r in g] == [
        "case_000_duration.value=3_effort_weight=1",
        "case_001_duration.value=3_effort_weight=2",
        "case_002_duration.value=3.5_effort_weight=1",
        "case_003_duration.value=3.5_effort_weight=2",
    ]
    assert {
        "duration.value",
        "effort_weight",
        "state",
        "status",
        "iterations",
        "objective",
        "wall_time",
        "duration",
    } <= set(g[0])
    # the weight scales the objective and leaves the optimum alone
    assert float(g[1]["objective"]) == pytest.approx(2 * float(g[0]["objective"]), rel=1e-5)
    # each term's unweighted value is a column, and the weighted terms sum to the objective
    terms = json.loads((Path(g[1]["folder"]) / "result.json").read_text())["terms"]
    assert {f"J_{t}" for t in terms} <= set(g[1])
    assert sum(t["weight"] * float(g[1][f"J_{n}"]) for n, t in terms.items()) == pytest.approx(
        float(g[1]["objective"]), rel=1e-9
    )
    assert float(g[1]["J_effort"]) == pytest.approx(float(g[0]["J_effort"]), rel=1e-4)
    assert (tmp_path / "grid-local" / "summary.png").stat().st_size > 1000
    for r in g:
        assert (Path(r["folder"]) / "result.json").is_file()


def test_a_reused_case_whose_task_changed_is_named(tmp_path):
    """A rerun reuses converged cases by folder name; when the study's file has changed the
    task under a case (here its mesh), the rerun says which fields changed and how to solve it
    again, and still reuses it (the documented behaviour)."""
    import io

    st = _write(tmp_path / "s.toml", LIST_STUDY.format(chain="false"))
    first = run_study(st, tmp_path / "o", quiet=True)
    assert all(r["state"] == "converged" for r in first)
    buf = io.StringIO()
    run_study(st, tmp_path / "o", stream=buf)
    assert "changed" not in buf.getvalue() and buf.getvalue().count(": reused") == 3
    _write(st, LIST_STUDY.format(chain="false").replace("nodes = 31", "nodes = 33"))
    buf = io.StringIO()
    again = run_study(st, tmp_path / "o", stream=buf)
    assert [r["state"] for r in again] == ["reused"] * 3
    lines = [ln for ln in buf.getvalue().splitlines() if ": reused" in ln]
    assert len(lines) == 3 and all("(nodes changed); delete its folder to solve it again" in ln for ln in lines)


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
    for r in rc:  # each case's live progress, one line per 10 IPOPT iterations
        lines = (Path(r["folder"]) / "progress.log").read_text().splitlines()
        assert len(lines) == r["iterations"] // 10 + 1 and all(" iter " in ln for ln in lines)
    before = {r["case"]: (Path(r["folder"]) / "result.json").stat().st_mtime_ns for r in rc}
    again = run_study(chained, tmp_path / "c", quiet=True)
    assert [r["state"] for r in again] == ["reused"] * 3
    assert [r["objective"] for r in again] == [r["objective"] for r in rc]
    assert {r["case"]: (Path(r["folder"]) / "result.json").stat().st_mtime_ns for r in again} == before
    assert len(_rows(tmp_path / "c")) == 3


def _crash_study(tmp_path: Path, monkeypatch) -> Path:
    base = (Path(__file__).parents[1] / "plugins/ocpkit_pendulum/tasks/pendulum-swingup.toml").read_text()
    base = base.replace("nodes = 101", "nodes = 31")
    base += '\n[[objectives]]\nterm = "crash"\nweight = 0.0\noptions = { mode = "never", log = "" }\n'
    _write(tmp_path / "crashbase.toml", base)
    install_test_plugin(tmp_path, monkeypatch)
    modes = ["never", "once", "always", "never"]
    logs = [str(tmp_path / f"log{i}") for i in range(4)]
    for p in logs:
        Path(p).write_text("")
    return _write(
        tmp_path / "crash.toml",
        f"""
base = "crashbase.toml"
plugins = ["crashplugin"]
[sweep]
mode = "list"
"objectives.crash.options.mode" = {json.dumps(modes)}
"objectives.crash.options.log" = {json.dumps(logs)}
""",
    )


@pytest.mark.parametrize("executor", ["local", pytest.param("dask", marks=needs_dask)])
def test_worker_death_retried_once_then_failed(tmp_path, executor, monkeypatch):
    st = _crash_study(tmp_path, monkeypatch)
    rows = run_study(st, tmp_path / "out", executor=executor, quiet=True)
    csv_rows = _rows(tmp_path / "out")
    assert [r["case"] for r in csv_rows] == [r["case"] for r in rows]
    assert len(csv_rows) == 4 and len({r["case"] for r in csv_rows}) == 4
    states = [r["state"] for r in csv_rows]
    assert states == ["converged", "converged", "failed", "converged"]
    assert "worker died" in csv_rows[2]["error"]
    assert csv_rows[1]["attempts"] == "2"  # died once, then solved: submitted twice
    n1 = len((tmp_path / "log1").read_text().split())
    if executor == "local":
        assert n1 == 2  # one forked process per submission
    else:
        # Dask runs a task at least once per submission: a worker it loses contact with under
        # load has its task run again elsewhere without a new submission
        assert n1 >= 2
    # died twice in a row: failed (each case has its own process, so a death is that case's)
    n = len((tmp_path / "log2").read_text().split())
    assert csv_rows[2]["attempts"] == "2"
    assert n == 2 if executor == "local" else n >= 2
    # a rerun solves only the failed case again (and it dies again), rows stay unique
    rows2 = run_study(st, tmp_path / "out", executor=executor, quiet=True)
    assert [r["state"] for r in rows2] == ["reused", "reused", "failed", "reused"]
    assert len(_rows(tmp_path / "out")) == 4


def test_unknown_swept_field_names_file_and_field(tmp_path, capsys):
    bad = _write(tmp_path / "bad.toml", GRID_STUDY.replace("objectives.effort.weight", "objectives.effort.wieght"))
    with pytest.raises(TaskError, match=r"bad\.toml: field sweep\.'objectives\.effort\.wieght'.*no field 'wieght'"):
        load_study(bad)
    bad2 = _write(
        tmp_path / "bad2.toml", GRID_STUDY.replace("objectives.effort.weight", "constraints.circle.options.radius")
    )
    with pytest.raises(TaskError, match=r"bad2\.toml: field sweep\.'constraints\.circle\.options\.radius'"):
        load_study(bad2)
    assert main(["study", str(bad), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ocpkit: error: ") and "wieght" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


@needs_dask
def test_unreachable_scheduler_is_a_quick_clear_error(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(studymod.executors, "CONNECT_TIMEOUT", "2s")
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
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".p.")]  # no temp file left
    assert main(["animate", str(case), "--out", str(tmp_path / "p.avi")]) == 2


def test_shipped_example_study_is_valid():
    from importlib.resources import files

    p = Path(str(files("ocpkit_nitschke2020") / "studies" / "curved-radius.toml"))
    st = load_study(p)
    assert st.chain and st.mode == "list" and st.first == "curved-running"
    radii = [c.values.get("radius") for c in st.cases]
    assert radii == [10.0, 5.0, 3.7, 2.5]
    for c in st.cases:
        circle = [k for k in c.spec["constraints"] if k.get("name") == "circle"][0]
        assert circle["options"]["radius"] == c.spec["initial_guess"]["offset"]["pelvis_tz"]
        assert c.spec["parameters"][0]["value"] == 2.7


def test_study_files_run_no_code_and_name_installed_plugins(tmp_path, monkeypatch):
    """``plugins`` names installed entry points; a .py file is refused, never executed."""
    marker = tmp_path / "executed"
    _write(tmp_path / "evil.py", f"open({str(marker)!r}, 'w').write('x')\n")
    bad = _write(tmp_path / "bad.toml", 'plugins = ["evil.py"]\n' + GRID_STUDY)
    with pytest.raises(TaskError, match=r"bad\.toml: field plugins: 'evil\.py' is a file; .*installed packages"):
        load_study(bad)
    assert not marker.exists()
    missing = _write(tmp_path / "missing.toml", 'plugins = ["nosuchplugin"]\n' + GRID_STUDY)
    with pytest.raises(TaskError, match=r"missing\.toml: field plugins: plugin 'nosuchplugin' is not installed"):
        load_study(missing)
    assert main(["study", str(missing), "--out", str(tmp_path / "o")]) == 2
    ok = _write(tmp_path / "ok.toml", 'plugins = ["pendulum", "ocpkit"]\n' + GRID_STUDY)  # entry point, distribution
    assert load_study(ok).plugins == ["pendulum", "ocpkit"]
    install_test_plugin(tmp_path, monkeypatch)
    assert "crashplugin" in studymod.installed_plugins()
    assert load_study(_write(tmp_path / "crash.toml", 'plugins = ["crashplugin"]\n' + GRID_STUDY)).plugins


SLOW_STUDY = """
base = "slowbase.toml"
plugins = ["crashplugin"]
chain = {chain}
[sweep]
mode = "list"
"duration.value" = [3.0, 3.1]
"""


@pytest.mark.parametrize("chain", [False, True])
def test_sigterm_saves_running_cases_and_a_rerun_resumes_each(tmp_path, monkeypatch, chain):
    """SIGTERM to ``ocpkit study``: every running case (both unchained; the first when
    chained) stops after its current iteration and saves its iterate (exit 130, rows
    ``interrupted``, the case not started ``pending``); the rerun continues each interrupted
    case from its own iterate and reaches the optimum of an uninterrupted study."""
    import os
    import signal
    import subprocess
    import sys

    install_test_plugin(tmp_path, monkeypatch)
    base = (Path(__file__).parents[1] / "plugins/ocpkit_pendulum/tasks/pendulum-swingup.toml").read_text()
    base = base.replace("nodes = 101", "nodes = 31")
    base += '\n[[objectives]]\nterm = "slow"\nweight = 0.0\noptions = { seconds = 0.05 }\n'
    _write(tmp_path / "slowbase.toml", base)
    st = _write(tmp_path / "slow.toml", SLOW_STUDY.format(chain=str(chain).lower()))
    out = tmp_path / "out"
    cmd = [
        sys.executable,
        "-c",
        "import sys; from ocpkit.cli import main; sys.exit(main(sys.argv[1:]))",
        "study",
        str(st),
        "--out",
        str(out),
        "--quiet",
    ]
    proc = subprocess.Popen(cmd, env=os.environ.copy(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    logs = [out / f"case_00{i}_duration.value={d}" / "progress.log" for i, d in ((0, "3"), (1, "3.1"))]
    running = logs[:1] if chain else logs
    t0 = time.time()
    while not all(p.is_file() and "iter    10" in p.read_text() for p in running):  # the cases are solving
        assert proc.poll() is None, proc.communicate()
        assert time.time() - t0 < 120
        time.sleep(0.2)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    rows = _rows(out)
    assert [r["state"] for r in rows] == (["interrupted", "pending"] if chain else ["interrupted"] * 2), err
    for r in rows[: 1 if chain else 2]:
        res = json.loads((Path(r["folder"]) / "result.json").read_text())
        assert res["status"] == -100 and 10 <= res["iterations"] < 60
    again = run_study(st, out, quiet=True)
    assert [r["state"] for r in again] == ["converged", "converged"]
    cases = [json.loads((Path(r["folder"]) / "case.json").read_text()) for r in again]
    for r, case in zip(again, cases if not chain else cases[:1]):
        assert case["resumed"] and case["spec"]["initial_guess"] == {"type": "result", "path": r["folder"]}
    if chain:  # the second case was never started: it chains from the resumed first
        assert not cases[1]["resumed"] and cases[1]["spec"]["initial_guess"]["path"] == again[0]["folder"]
    fresh = run_study(st, tmp_path / "fresh", quiet=True)
    for a, b in zip(again, fresh):
        assert a["objective"] == pytest.approx(b["objective"], rel=1e-6)


def test_summary_rows_take_metrics_from_the_result_metrics_hook(tmp_path):
    """No metric is built into the study engine: the summary has what plugins' hooks return."""
    import ocpkit
    from ocpkit.study import row_from_folder

    class Swing:
        @ocpkit.hookimpl
        def ocpkit_result_metrics(self, result, spec):
            th = result.state("theta")
            return {"max_theta": float(th.max()), "reached_top": bool(abs(th[-1] - 3.141592653589793) < 1e-6)}

    st = _write(tmp_path / "list.toml", LIST_STUDY.format(chain="false"))
    name = ocpkit.register(Swing(), name="test-swing-metrics")
    try:
        rows = run_study(st, tmp_path / "o", quiet=True)
        row = row_from_folder(Path(rows[0]["folder"]))
    finally:
        ocpkit.unregister(name)
    assert row["metrics"] == ["max_theta", "reached_top"] and row["reached_top"] is True
    assert row["max_theta"] == pytest.approx(3.141592653589793, rel=1e-6)
    csv_rows = _rows(tmp_path / "o")
    assert [r["reached_top"] for r in csv_rows] == ["true"] * 3
    assert float(csv_rows[0]["max_theta"]) == pytest.approx(row["max_theta"], rel=1e-12)
    assert "peak_vgrf_r" not in csv_rows[0]
    plain = row_from_folder(Path(rows[0]["folder"]))  # without the plugin: no metric columns
    assert plain["metrics"] == [] and "max_theta" not in plain


LIMITED_STUDY = """
base = "pendulum-swingup"
chain = true
[overrides]
nodes = 31
solver = {{ max_iter = {max_iter} }}
[sweep]
mode = "list"
"duration.value" = [3.0, 3.1]
"""


def test_continue_limited_continues_a_case_from_its_own_iterate(tmp_path, capsys):
    """A case that stopped at its iteration limit is solved again from its source on a plain rerun
    (the first run's path: the same iterate again), and continued from its own last iterate with
    ``--continue-limited`` (the CLI flag), which then reaches the optimum of an unlimited study."""
    st = _write(tmp_path / "lim.toml", LIMITED_STUDY.format(max_iter=8))
    out = tmp_path / "out"
    first = run_study(st, out, quiet=True)
    assert [r["state"] for r in first] == ["not-converged"] * 2
    assert all(int(r["status"]) == -1 and int(r["iterations"]) == 8 for r in first)
    plain = run_study(st, out, quiet=True)  # from the source again: the same 8 iterations, same end
    assert [r["objective"] for r in plain] == [r["objective"] for r in first]
    case0 = json.loads((Path(first[0]["folder"]) / "case.json").read_text())
    assert not case0["resumed"] and case0["spec"].get("initial_guess", {}).get("type") != "result"
    ref = run_study(_write(tmp_path / "ref.toml", LIMITED_STUDY.format(max_iter=3000)), tmp_path / "ref", quiet=True)
    assert [r["state"] for r in ref] == ["converged"] * 2
    st_long = _write(tmp_path / "lim.toml", LIMITED_STUDY.format(max_iter=3000))
    capsys.readouterr()
    rc = main(["study", str(st_long), "--out", str(out), "--continue-limited", "--quiet"])
    assert rc == 0, capsys.readouterr()
    again = _rows(out)
    assert [r["state"] for r in again] == ["converged"] * 2
    case0 = json.loads((Path(again[0]["folder"]) / "case.json").read_text())
    assert case0["resumed"] and case0["spec"]["initial_guess"] == {"type": "result", "path": again[0]["folder"]}
    for a, b in zip(again, ref):
        assert float(a["objective"]) == pytest.approx(b["objective"], rel=1e-5)
