"""The run engine (ocpkit.engine): task graphs run by one scheduler give the results the
separate engines gave before.

The expected iteration counts and objectives below were recorded with the code before the
engine (the commit before it, on this suite's small pendulum graphs, and on the Moco 2-D early
start in a fresh process: its L-BFGS path depends on the process's heap): a multi-start batch, distinct coarse starts into a continuation, ``from_params``,
``from_guess``, a group solved side by side, ``restart_from``, an early start, chained and
unchained studies and ``ocpkit solve`` with a coarse stage.  Each graph's result is also held
bit for bit against a solve of the same task from the same parent by :func:`ocpkit.solver.solve`
alone (a path the engine does not touch).
"""

from __future__ import annotations

import copy
import importlib.util
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import ocpkit
from ocpkit.engine.graph import Graph, Node, Outcome
from ocpkit.engine.scheduler import Scheduler
from ocpkit.engine.store import Store
from ocpkit.guess import initial_guess
from ocpkit.pipeline import parse_pipeline, run_pipeline
from ocpkit.plugins import get_plugin_manager, registry
from ocpkit.results import INTERRUPTED, Result
from ocpkit.run import run_task
from ocpkit.solver import solve
from ocpkit.task import load_task

needs_dask = pytest.mark.skipif(importlib.util.find_spec("distributed") is None, reason="needs dask[distributed]")


class Builders:
    @ocpkit.hookimpl
    def ocpkit_guesses(self):
        def record(task, result, nlp, tag="none"):
            return initial_guess(nlp, result)

        return {"toy-record": record}


@pytest.fixture
def builders():
    ocpkit.register(Builders(), name="engine-guesses")
    yield
    if get_plugin_manager().get_plugin("engine-guesses") is not None:
        ocpkit.unregister("engine-guesses")
    registry()


def _got(out: Path, name: str) -> tuple[int, int, float]:
    r = Result.load(out / name)
    return r.status, r.iterations, r.objective


GRAPH = {
    "name": "equiv",
    "report": True,
    "tasks": [
        {
            "name": "ms",
            "task": "pendulum-swingup",
            "starts": 6,
            "overrides": {"nodes": 31, "initial_guess": {"type": "random"}},
        },
        {
            "name": "cont",
            "task": "pendulum-swingup",
            "from": "ms",
            "distinct": 2,
            "from_guess": {"type": "toy-record", "tag": "x"},
            "overrides": {"nodes": 41, "continuation": {"nodes": [21]}},
        },
        {
            "name": "fp",
            "task": "pendulum-swingup",
            "from": "cont",
            "from_params": {"model_options.gravity": "duration"},
            "overrides": {"nodes": 41},
            "group": "g",
        },
        {
            "name": "slow",
            "task": "pendulum-swingup",
            "from": "cont",
            "overrides": {"nodes": 41, "duration": {"value": 3.5}},
            "group": "g",
            "restart_from": "fp",
        },
    ],
}

#: (status, iterations, objective) of every folder, recorded before the engine
BEFORE = {
    "ms/starts/000": (0, 66, 0.22723414885263649),
    "ms/starts/001": (2, 56, 0.3380844172381141),
    "ms/starts/002": (0, 54, 0.2272341488526323),
    "ms/starts/003": (0, 53, 0.22723414885264778),
    "ms/starts/004": (2, 89, 0.3380844172381213),
    "ms/starts/005": (0, 65, 0.2272341488526327),
    "ms": (0, 54, 0.2272341488526323),
    "cont/continuation/21": (2, 17, 0.3268721081672762),
    "cont": (0, 52, 0.19432619987571337),
    "fp": (0, 39, 0.04561978563896394),
    "slow/restart": (0, 75, 0.17288197991905008),
    "slow": (0, 138, 0.172881979918961),
}


def test_a_pipeline_graph_reaches_the_results_of_the_engines_before_it(builders, tmp_path):
    out = tmp_path / "out"
    log = io.StringIO()
    assert run_pipeline(parse_pipeline(GRAPH, "equiv.toml"), out, quiet=True, stream=log) == 0
    for name, (status, iterations, objective) in BEFORE.items():
        got = _got(out, name)
        assert got[:2] == (status, iterations), name
        assert got[2] == pytest.approx(objective, rel=1e-12, abs=0), name
    # the fine solve of `fp` bit for bit as solve() alone from the same parent gives it
    fp = Result.load(out / "fp")
    task = load_task("pendulum-swingup", overrides={"nodes": 41, "model_options": {"gravity": 3.0}})
    alone = solve(
        task.problem, task.transcription, task.solver_options, guess=Result.load(out / "cont"), task=task.name
    )
    np.testing.assert_array_equal(fp.z, alone.z)
    assert fp.iterations == alone.iterations
    # the log, the report and the records of the edges
    pj = json.loads((out / "pipeline.json").read_text())
    assert list(pj["tasks"]) == ["ms", "cont", "fp", "slow", "slow restart"]
    assert pj["tasks"]["slow restart"]["kept"] == "first"
    assert Result.load(out / "fp").provenance.from_params == {"model_options.gravity": 3.0}
    assert Result.load(out / "cont").provenance.from_guess == {"type": "toy-record", "tag": "x", "from": "ms"}
    assert [s["kept"] for s in Result.load(out / "slow").provenance.solves] == [True, False]
    assert (out / "report.md").read_text().startswith("# equiv report")
    assert "fp and slow at once" in log.getvalue()


def _batch_of_two(tmp_path: Path) -> tuple[Path, float]:
    """A multi-start folder of two converged starts: a solution and a scaled copy of it."""
    sol = run_task(load_task("pendulum-swingup", overrides={"nodes": 31}), tmp_path / "src", quiet=True)
    out = tmp_path / "run"
    ms = out / "ms"
    runs = []
    for i, (f, obj) in enumerate(((1.0, sol.objective), (0.8, 1.3 * sol.objective))):
        r = copy.deepcopy(sol)
        r.x, r.u = f * r.x, f * r.u
        r.save(ms / "starts" / f"{i:03d}")
        runs.append({"seed": i, "folder": str(ms / "starts" / f"{i:03d}"), "success": True, "objective": obj, "metrics": {}})  # fmt: skip
    sol.save(ms)
    (ms / "multistart.json").write_text(json.dumps({"runs": runs, "starts": 2, "converged": 2}))
    return out, sol.objective


def test_distinct_coarse_starts_continue_the_best_as_before(tmp_path):
    """Two distinct starts of a batch each start the coarse stage; the better continues."""
    out, _ = _batch_of_two(tmp_path)
    spec = {
        "name": "d",
        "tasks": [
            {"name": "ms", "task": "pendulum-swingup", "starts": 2, "overrides": {"nodes": 31, "initial_guess": {"type": "random"}}},
            {"name": "cont", "task": "pendulum-swingup", "from": "ms", "distinct": 2, "overrides": {"nodes": 41, "continuation": {"nodes": [21]}}},
            {"name": "fp", "task": "pendulum-swingup", "from": "cont", "from_params": {"model_options.gravity": "duration"}, "overrides": {"nodes": 41}},
        ],
    }  # fmt: skip
    assert run_pipeline(parse_pipeline(spec, "d.toml"), out, tasks=["cont", "fp"], resume=True, quiet=True) == 0
    assert _got(out, "cont/continuation/21/start_0")[:2] == (2, 20)
    assert _got(out, "cont/continuation/21/start_1")[:2] == (2, 41)
    assert _got(out, "cont")[:2] == (0, 100)
    assert _got(out, "cont")[2] == pytest.approx(0.19432619987604433, rel=1e-12)
    assert _got(out, "fp")[:2] == (0, 39) and _got(out, "fp")[2] == pytest.approx(0.045619785638973856, rel=1e-12)
    stage = Result.load(out / "cont").stages[0]
    assert stage.chosen == 1 and [s.iterations for s in stage.starts] == [20, 41]


def test_distinct_starts_fan_in_picks_the_best(tmp_path):
    """Both distinct starts are nodes (written in their folders); the stage's node keeps the
    usable one with the lower objective, and that one starts the task's own mesh."""
    out, _ = _batch_of_two(tmp_path)
    tasks = [
        {"name": "ms", "task": "pendulum-swingup", "starts": 2, "overrides": {"nodes": 31, "initial_guess": {"type": "random"}}},
        {"name": "cont", "task": "pendulum-swingup", "from": "ms", "distinct": 2, "overrides": {"nodes": 41, "continuation": {"nodes": [21], "options": {"max_iter": 15}}}},
    ]  # fmt: skip
    pl = parse_pipeline({"name": "d", "tasks": tasks}, "d.toml")
    assert run_pipeline(pl, out, tasks=["cont"], resume=True, quiet=True, stream=io.StringIO()) == 0
    tried = [Result.load(out / "cont" / "continuation" / "21" / f"start_{k}") for k in (0, 1)]
    stage = Result.load(out / "cont" / "continuation" / "21")
    usable = [t.success or t.constraint_violation <= 1e-2 for t in tried]
    best = min((0, 1), key=lambda k: (not usable[k], tried[k].objective))
    assert tried[0].objective != tried[1].objective
    assert [t.task_spec.get("nodes") for t in tried] == [21, 21]  # each start records its mesh's task
    assert np.array_equal(stage.z, tried[best].z) and stage.objective == tried[best].objective
    rec = stage.stages[0]
    assert rec.chosen == best and [s.iterations for s in rec.starts] == [t.iterations for t in tried]
    assert rec.iterations == sum(t.iterations for t in tried)
    final = Result.load(out / "cont")
    assert final.success and [s.nodes for s in final.stages] == [21, 41]
    assert final.stages[0].chosen == best


STUDY = 'base = "pendulum-swingup"\nchain = {chain}\n[overrides]\nnodes = 31\n[sweep]\nmode = "list"\n"duration.value" = [3.0, 3.05, 3.1]\n'


@pytest.mark.parametrize(
    "chain, iterations, objectives",
    [
        ("true", [59, 18, 23], [0.22723414885271673, 0.22370546877408606, 0.22062233635393314]),
        ("false", [59, 51, 50], [0.22723414885271673, 0.2237054687740178, 0.22062233635397005]),
    ],
)
def test_a_study_graph_reaches_the_results_of_the_study_engine_before_it(tmp_path, chain, iterations, objectives):
    from ocpkit.study import run_study

    f = tmp_path / "s.toml"
    f.write_text(STUDY.format(chain=chain))
    rows = run_study(f, tmp_path / "o", quiet=True)
    assert [r["iterations"] for r in rows] == iterations
    assert [r["objective"] for r in rows] == pytest.approx(objectives, rel=1e-12)


def test_ocpkit_solve_with_a_coarse_stage_as_before(tmp_path):
    t = tmp_path / "cont.toml"
    base = (Path(__file__).parents[1] / "plugins/ocpkit_pendulum/tasks/pendulum-swingup.toml").read_text()
    t.write_text(base.replace("nodes = 101", "nodes = 51") + "\n[continuation]\nnodes = [26]\n")
    p = subprocess.run([sys.executable, "-m", "ocpkit.cli", "solve", str(t), "--out", str(tmp_path / "o"), "--quiet"], capture_output=True, text=True)  # fmt: skip
    assert p.returncode == 0, p.stderr
    assert _got(tmp_path / "o", "continuation/26")[:2] == (0, 54)
    assert _got(tmp_path / "o", ".")[:2] == (0, 95)
    assert _got(tmp_path / "o", ".")[2] == pytest.approx(0.17834068052755053, rel=1e-12)


EARLY_SCRIPT = """
import io, json, sys
from pathlib import Path
from ocpkit.pipeline import parse_pipeline, run_pipeline
from ocpkit.results import Result
from ocpkit.run import run_task
from ocpkit.task import load_task

out = Path(sys.argv[1])
seed = run_task(load_task("moco2d-tracking"), out / "seed", quiet=True)
seed.x = 0.9 * seed.x
seed.save(out / "seed")
early = {"window": 5, "settle": 1e9, "feasible": float("inf")}
tasks = [{"name": "seed"}, {"name": "moco2d-tracking", "from": "seed"}, {"name": "moco2d-prediction", "from": "moco2d-tracking", "early": early}]
assert run_pipeline(parse_pipeline({"name": "two", "tasks": tasks}), out, resume=True, quiet=True, stream=io.StringIO()) == 0
got = {}
for name in ("seed", "moco2d-tracking/early-iterate", "moco2d-tracking", "moco2d-prediction"):
    r = Result.load(out / name)
    got[name] = [r.status, r.iterations, r.objective]
print(json.dumps(got))
"""


@pytest.mark.skipif((os.cpu_count() or 1) < 2, reason="an early start needs 2 CPUs")
def test_an_early_start_as_before(tmp_path):
    """Moco 2-D tracking from a perturbed solution, prediction started from its 5th iterate,
    in a fresh process: the L-BFGS paths of these solves depend on the state of the process's
    heap (ocpkit.forking), so the script runs alone, as it ran before the engine."""
    script = tmp_path / "early.py"
    script.write_text(EARLY_SCRIPT)
    p = subprocess.run(
        [sys.executable, str(script), str(tmp_path / "out")], capture_output=True, text=True, timeout=900
    )
    assert p.returncode == 0, p.stderr
    got = json.loads(p.stdout.strip().splitlines()[-1])
    before = {
        "seed": [0, 270, 1.5607941188731767],
        "moco2d-tracking/early-iterate": [5, 5, 520755.47359814215],
        "moco2d-tracking": [0, 397, 1.5608678628362957],
        "moco2d-prediction": [0, 429, 0.14197151823254492],
    }
    for name, (status, iterations, objective) in before.items():
        assert got[name][:2] == [status, iterations], name
        assert got[name][2] == pytest.approx(objective, rel=1e-12), name


SWEEP = {
    "name": "sweep",
    "tasks": [
        {"name": "a", "task": "pendulum-swingup", "overrides": {"nodes": 31}},
        {"name": "durations", "task": "pendulum-swingup", "from": "a", "overrides": {"nodes": 31}, "sweep": {"mode": "list", "duration.value": [3.0, 3.5]}},
    ],
}  # fmt: skip


@needs_dask
def test_a_study_stage_of_a_pipeline_runs_on_the_dask_executor(tmp_path):
    """The cases of a pipeline's study stage (a fan-out over a parameter) run on Dask's
    workers as on forked processes: the same iterations and objectives, one summary row each."""
    import csv

    from ocpkit.engine.executors import make_executor

    got = {}
    for kind in ("local", "dask"):
        ex = make_executor(kind)
        try:
            out = tmp_path / kind
            assert (
                run_pipeline(parse_pipeline(SWEEP, "sweep.toml"), out, quiet=True, executor=ex, stream=io.StringIO())
                == 0
            )
        finally:
            ex.shutdown()
        with open(out / "durations" / "summary.csv", newline="") as fh:
            rows = list(csv.DictReader(fh))
        assert [r["case"] for r in rows] == ["case_000_duration.value=3", "case_001_duration.value=3.5"]
        assert [r["state"] for r in rows] == ["converged", "converged"]
        got[kind] = [(int(r["iterations"]), float(r["objective"])) for r in rows]
        for r in rows:  # each case started from `a` in memory; its case.json names the folder
            case = json.loads((Path(r["folder"]) / "case.json").read_text())
            assert case["spec"]["initial_guess"]["path"] == str(out / "a")
        assert json.loads((out / "pipeline.json").read_text())["tasks"]["durations"] == {"cases": 2, "converged": 2}
    assert [i for i, _ in got["dask"]] == [i for i, _ in got["local"]]
    assert [o for _, o in got["dask"]] == pytest.approx([o for _, o in got["local"]], rel=1e-8)
    # the first case has a's duration: it converges at once from a's solution
    assert got["local"][0][0] < 5


# ------------------------------------------------------------------ the scheduler alone
class Job:
    """A toy job: its value, or an error; records the order it ran in."""

    def __init__(self, value, seen, fail=False):
        self.value, self.seen, self.fail = value, seen, fail

    def __call__(self, inputs, ctx):
        self.seen.append(self.value)
        if self.fail:
            raise ValueError(f"job {self.value} failed")
        total = self.value + sum(o.row["value"] for o in inputs.values() if o is not None)
        return Outcome(None, self.value >= 0, {"value": total})


def test_the_scheduler_passes_outcomes_in_memory_and_skips_what_a_failure_starts(tmp_path):
    seen: list = []
    g = Graph(
        "toy",
        [
            Node("a", Job(1, seen), place="here"),
            Node("b", Job(-2, seen), needs=("a",), place="here"),  # not ok: its children are skipped
            Node("c", Job(10, seen), needs=("b",), place="here"),
            Node("d", Job(5, seen), needs=("a", "b"), soft=True, place="here"),  # a fan-in takes what there is
        ],
    )
    out = io.StringIO()
    done = Scheduler(Store(tmp_path), g, stream=out).run()
    assert seen == [1, -2, 5]
    assert done["d"].row["value"] == 5 + 1 + (1 - 2)
    assert "c" not in done and "[toy] c: skipped, b did not converge" in out.getvalue()


def test_an_error_stops_the_run_and_the_waiting_nodes_are_not_started(tmp_path):
    from ocpkit.forking import ForkExecutor

    seen: list = []
    g = Graph("toy", [Node("a", Job(1, seen, fail=True)), Node("b", Job(2, seen))])
    ex = ForkExecutor(max_workers=1)
    try:
        with pytest.raises(ValueError, match="job 1 failed"):
            Scheduler(Store(tmp_path), g, executor=ex, cap=1).run()
    finally:
        ex.shutdown()
    assert not (tmp_path / "b").exists()


def test_an_interrupted_solve_is_written_and_raised(tmp_path):
    """A here-node whose solve returns its iterate after Ctrl-C: the outcome is written, and
    the run raises KeyboardInterrupt (or returns it, for ``ocpkit solve``)."""

    class Stopped:
        def __call__(self, inputs, ctx):
            t = load_task("double-integrator", overrides={"solver": {"max_iter": 2}})
            r = solve(t.problem, t.transcription, t.solver_options)
            r.status = INTERRUPTED
            return Outcome(r, False, {}, {".": r})

    g = Graph("", [Node("x", Stopped(), place="here"), Node("y", Job(1, []), needs=("x",), soft=True, place="here")])
    with pytest.raises(KeyboardInterrupt):
        Scheduler(Store(tmp_path), g, stream=io.StringIO()).run()
    assert Result.load(tmp_path / "x").interrupted
    done = Scheduler(Store(tmp_path / "2"), g, stream=io.StringIO(), raise_interrupted=False).run()
    assert done["x"].interrupted and "y" not in done  # nothing starts after an interrupted solve


def test_a_crashed_run_resumes_from_the_iterate_its_snapshots_left(tmp_path):
    """``[solver] snapshot_every = N`` leaves the solve's iterate in its folder (ocpkit.snapshots,
    the viewer's); a run that died before the result was written continues the task from it
    with ``--resume``, as a solve from that iterate does."""
    from ocpkit.snapshots import read_iterate

    spec = {
        "name": "snap",
        "tasks": [
            {"name": "p", "task": "pendulum-swingup", "overrides": {"nodes": 31, "solver": {"snapshot_every": 10}}}
        ],
    }
    out = tmp_path / "out"
    assert run_pipeline(parse_pipeline(spec, "s.toml"), out, quiet=True, stream=io.StringIO()) == 0
    full = Result.load(out / "p")
    it = read_iterate(out / "p")
    assert it.status == 5 and it.iterations == (full.iterations // 10) * 10
    for f in ("result.json", "trajectories.npz", "pipeline.json"):  # "crashed" before these were written
        (out / ("p/" + f if f != "pipeline.json" else f)).unlink()
    assert run_pipeline(parse_pipeline(spec, "s.toml"), out, quiet=True, resume=True, stream=io.StringIO()) == 0
    again = Result.load(out / "p")
    assert again.success and again.objective == pytest.approx(full.objective, rel=1e-6)
    assert again.task_spec["initial_guess"] == {"type": "result", "path": str(out / "p")}
    task = load_task("pendulum-swingup", overrides={"nodes": 31})
    alone = solve(task.problem, task.transcription, task.solver_options, guess=it, task=task.name)
    assert again.iterations == alone.iterations and np.array_equal(again.z, alone.z)


def test_the_live_view_on_a_terminal_and_the_same_results_off_it(tmp_path):
    """On a terminal a run draws its live view (a bar for the batch of starts, a line per
    solve); off it, plain lines.  The results are the same bit for bit either way: the view is
    drawn by a process of its own."""
    import pty

    example = Path(__file__).parents[1] / "docs" / "examples" / "pendulum-pipeline.toml"
    cmd = [sys.executable, "-m", "ocpkit.cli", "run", str(example)]
    plain = subprocess.run([*cmd, "--out", str(tmp_path / "plain")], capture_output=True, text=True, timeout=600)
    assert plain.returncode == 0, plain.stderr
    assert "[pendulum-demo] swingup: Algorithm terminated successfully" in plain.stderr
    assert "━" not in plain.stderr and " iter " in plain.stderr  # plain lines, the solver's every 10 iterations
    seen = bytearray()

    def read(fd):
        data = os.read(fd, 4096)
        seen.extend(data)
        return data

    code = pty.spawn([*cmd, "--out", str(tmp_path / "tty")], read)
    assert os.waitstatus_to_exitcode(code) == 0
    text = seen.decode(errors="replace")
    assert "coarse: 3 starts" in text and "3/3" in text and "━" in text  # the batch's bar
    assert "swingup: iter" in text  # a solve's line
    for name in ("coarse", "swingup", "slow", "double-integrator"):
        a, b = Result.load(tmp_path / "plain" / name), Result.load(tmp_path / "tty" / name)
        assert a.iterations == b.iterations and np.array_equal(a.z, b.z), name


def test_the_typed_task_spec_is_the_one_field_list_and_takes_option_declarations():
    from ocpkit import spec as specmod
    from ocpkit.errors import TaskError
    from ocpkit.task import TOP_KEYS, task_spec

    assert TOP_KEYS == set(specmod.FIELDS)
    t = load_task("pendulum-swingup", overrides={"nodes": 31})
    saved = task_spec(t)
    assert list(saved) == ["name", "source", *specmod.SAVED]
    back = specmod.TaskSpec.from_dict({k: v for k, v in saved.items() if k != "source"}, "saved")
    assert back.to_dict() == {**saved, "source": "saved"}  # the serialisation round-trips
    with pytest.raises(TaskError, match=r"^t\.toml: unknown field 'nodez'$"):
        specmod.TaskSpec.from_dict({"model": "pendulum", "nodes": 3, "nodez": 4}, "t.toml")
    with pytest.raises(TaskError, match=r"^t\.toml: field objectives\[0\] must be a table"):
        specmod.TaskSpec.from_dict({"model": "pendulum", "nodes": 3, "objectives": [3]}, "t.toml")

    def effort(kind, name, options, where):  # a declaration: exponent an integer ≥ 1
        if name == "effort" and not (isinstance(options.get("exponent", 2), int) and options.get("exponent", 2) >= 1):
            raise TaskError(f"{where}: exponent must be an integer ≥ 1; got {options['exponent']!r}")
        return {"exponent": 2, **options}

    kept = specmod._checks.get("objectives")  # the option declarations of the factories (ocpkit.options)
    specmod.declare_options("objectives", effort)
    try:
        with pytest.raises(
            TaskError, match=r"pendulum-swingup\.toml: field objectives\[0\]\.options: exponent must be"
        ):
            load_task("pendulum-swingup", overrides={"objectives": [{"term": "effort", "options": {"exponent": 0.5}}]})
        s = specmod.TaskSpec.from_dict(
            {"model": "pendulum", "nodes": 3, "objectives": [{"term": "effort", "options": {}}]}
        )
        assert s.objectives[0]["options"] == {"exponent": 2}  # the declaration's default filled in
    finally:
        specmod._checks["objectives"] = kept
    with pytest.raises(TaskError, match=r"field objectives\[0\]\.options: unknown option 'exponant' of term 'effort'"):
        specmod.TaskSpec.from_dict(
            {"model": "pendulum", "nodes": 3, "objectives": [{"term": "effort", "options": {"exponant": 2}}]}, "t.toml"
        )
