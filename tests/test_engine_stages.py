"""Continuation stages and distinct coarse starts as nodes of the task graph (ocpkit.engine.stages).

A task with ``[continuation] nodes`` is a chain of nodes — one per coarse stage, then the task
— pinned to the process its task runs in; the distinct starts of its first stage are a fan-out
whose fan-in (the stage's node) picks the best (tests/test_engine.py: test_distinct_starts_fan_in_picks_the_best).  Each stage is written when its node ends, so
a run stopped between stages resumes from the converged stage without solving it again.
"""

from __future__ import annotations

import io
import os
import signal
import threading

import numpy as np
import pytest

from ocpkit.engine.build import pipeline_graph
from ocpkit.engine.scheduler import Scheduler
from ocpkit.engine.stages import StageJob, StageStartJob
from ocpkit.engine.store import Store
from ocpkit.pipeline import parse_pipeline, run_pipeline
from ocpkit.results import RESULT_JSON, Result
from ocpkit.run import solve_graph
from ocpkit.task import load_task

RANDOM = {"nodes": 31, "initial_guess": {"type": "random"}}


def _pipeline(*tasks: dict):
    return parse_pipeline({"name": "st", "tasks": list(tasks)}, "st.toml")


def test_a_stage_chain_becomes_nodes_pinned_where_its_task_runs(tmp_path):
    pl = _pipeline(
        {"name": "ms", "task": "pendulum-swingup", "starts": 2, "overrides": RANDOM},
        {"name": "cont", "task": "pendulum-swingup", "from": "ms", "distinct": 2, "overrides": {"nodes": 41, "continuation": {"nodes": [11, 21]}}},
        {"name": "a", "task": "pendulum-swingup", "from": "cont", "group": "g", "overrides": {"nodes": 21, "continuation": {"nodes": [11]}}},
        {"name": "b", "task": "pendulum-swingup", "from": "cont", "group": "g", "overrides": {"nodes": 21}},
    )  # fmt: skip
    g = pipeline_graph(pl, tmp_path / "o", cpus=2)
    starts = ["cont/continuation/11/start_0", "cont/continuation/11/start_1"]
    chain = [*starts, "cont/continuation/11", "cont/continuation/21", "cont"]
    assert [n.name for n in g if n.pin == "cont"] == chain
    assert all(g[n].place == "here" for n in chain)  # cont is alone in its stage: the scheduler's process
    assert [type(g[n].job) for n in starts] == [StageStartJob, StageStartJob]
    assert {g[n].batch for n in starts} == {"cont: 2 coarse starts"}
    fan_in = g["cont/continuation/11"]
    assert isinstance(fan_in.job, StageJob) and fan_in.needs == ("ms", *starts)
    assert g["cont/continuation/21"].needs == ("ms", "cont/continuation/11")
    assert g["cont"].needs == ("ms", "cont/continuation/11", "cont/continuation/21")
    assert g["cont"].job.stages == ("cont/continuation/11", "cont/continuation/21")
    assert g[starts[0]].note == "cont …" and g["cont"].note == ""  # the chain's first node says it starts
    # a task of a pool: its chain runs in its worker; a task without stages is one node
    assert [n.name for n in g if n.pin == "a"] == ["a/continuation/11", "a"]
    assert g["a/continuation/11"].place == g["a"].place == "pool"
    assert g["b"].pin == "" and not any(n.name.startswith("b/") for n in g)
    # without continuation (--no-continuation) the task is one node again
    g = pipeline_graph(pl, tmp_path / "p", cpus=2, continuation=False)
    assert not any("/continuation/" in n.name for n in g)
    # ocpkit solve: the same chain, in this process
    task = load_task("pendulum-swingup", overrides={"nodes": 21, "continuation": {"nodes": [11]}})
    g = solve_graph(task, tmp_path / "s" / "out")
    assert [(n.name, n.place, n.pin) for n in g] == [("out/continuation/11", "here", "out"), ("out", "here", "out")]


class _StopAfter:
    """``on_end`` that raises KeyboardInterrupt once node ``name`` has ended and been written:
    a Ctrl-C between two stages."""

    def __init__(self, name: str) -> None:
        self.name, self.ended = name, []

    def __call__(self, node, outcome) -> None:
        self.ended.append(node.name)
        if node.name == self.name:
            raise KeyboardInterrupt


def test_ctrl_c_between_stages_leaves_whole_folders_and_resume_skips_the_converged_stage(tmp_path):
    out = tmp_path / "o"
    pl = _pipeline(
        {"name": "t", "task": "pendulum-swingup", "overrides": {"nodes": 41, "continuation": {"nodes": [26, 31]}}}
    )
    g = pipeline_graph(pl, out, cpus=1)
    stop = _StopAfter("t/continuation/26")
    with pytest.raises(KeyboardInterrupt):
        Scheduler(Store(out), g, cap=1, quiet=True, on_end=stop).run()
    assert stop.ended == ["t/continuation/26"]  # the next stage was not started
    first = out / "t" / "continuation" / "26"
    assert Result.load(first).success
    for folder in [p for p in out.rglob("*") if p.is_dir()]:  # every folder with files holds a whole result
        files = {f.name for f in folder.iterdir() if f.is_file()}
        assert not files or RESULT_JSON in files, folder
    assert not (out / "t" / RESULT_JSON).exists() and not (out / "t" / "continuation" / "31").exists()
    before = (first / RESULT_JSON).read_bytes()
    said = io.StringIO()
    assert run_pipeline(pl, out, resume=True, quiet=True, stream=said) == 0
    assert "t/continuation/26: already converged" in said.getvalue()
    assert (first / RESULT_JSON).read_bytes() == before  # not solved again
    final, coarse = Result.load(out / "t"), Result.load(first)
    assert final.success and [s.nodes for s in final.stages] == [26, 31, 41]
    assert final.stages[0].iterations == coarse.iterations  # the resumed stage is counted once
    second = Result.load(out / "t" / "continuation" / "31")
    assert final.iterations == coarse.iterations + second.iterations + final.stages[-1].iterations


def test_an_interrupted_stage_keeps_its_iterate_and_resume_continues_it(tmp_path, monkeypatch):
    """A stage stopped inside its solve by Ctrl-C writes its iterate into its own folder; a
    resumed run continues that stage from it (the stage before, converged, is not solved again)."""
    from ocpkit.engine.solve import Staged

    def ctrl_c_at_3(self, label):  # SIGINT to this process at iteration 3 of the 31-node stage
        if "@ 31 nodes" not in label:
            return None
        return lambda it, *a: os.kill(os.getpid(), signal.SIGINT) if it == 3 else None

    out = tmp_path / "o"
    pl = _pipeline(
        {"name": "t", "task": "pendulum-swingup", "overrides": {"nodes": 41, "continuation": {"nodes": [26, 31]}}}
    )
    with monkeypatch.context() as m:
        m.setattr(Staged, "progress", ctrl_c_at_3)
        with pytest.raises(KeyboardInterrupt):
            run_pipeline(pl, out, quiet=True, stream=io.StringIO())
    stopped = Result.load(out / "t" / "continuation" / "31")
    assert stopped.interrupted and not (out / "t" / RESULT_JSON).exists()
    kept = (out / "t" / "continuation" / "26" / RESULT_JSON).read_bytes()
    started, solve_start = [], Staged.solve_start

    def recorded(self, sub, sopts, zk, *a, **kw):
        started.append((sub.spec["nodes"], zk))
        return solve_start(self, sub, sopts, zk, *a, **kw)

    monkeypatch.setattr(Staged, "solve_start", recorded)
    assert run_pipeline(pl, out, resume=True, quiet=True, stream=io.StringIO()) == 0
    assert (out / "t" / "continuation" / "26" / RESULT_JSON).read_bytes() == kept
    assert [n for n, _ in started] == [31]  # only the interrupted stage is solved, from its iterate
    assert isinstance(started[0][1], Result) and started[0][1].interrupted
    assert np.array_equal(started[0][1].z, stopped.z)
    assert Result.load(out / "t" / "continuation" / "31").success and Result.load(out / "t").success


def test_a_chain_in_a_pool_worker_runs_its_stages_there_and_shows_each_as_its_line(tmp_path):
    """Two tasks side by side: the one with a coarse stage runs it in its own worker, the stage
    written as its node; the live view gets each stage's iterations under its own name."""
    out = tmp_path / "o"
    pl = _pipeline(
        {"name": "a", "task": "pendulum-swingup", "group": "g", "overrides": {"nodes": 41, "continuation": {"nodes": [26]}}},
        {"name": "b", "task": "pendulum-swingup", "group": "g", "overrides": {"nodes": 21}},
    )  # fmt: skip
    g = pipeline_graph(pl, out, cpus=2)
    assert g["a/continuation/26"].place == "pool"
    r, w = os.pipe()
    got = bytearray()
    reader = threading.Thread(target=lambda: [got.extend(c) for c in iter(lambda: os.read(r, 4096), b"")])
    reader.start()

    class View:  # the LiveView's interface, its pipe read here
        fd = w

        def start(self, graph):
            return self

        def stop(self):
            os.close(w)

        def say(self, line):
            pass

        def started(self, name):
            pass

        def ended(self, name, batch=""):
            pass

        def callback(self, name):
            from ocpkit.engine.view import PipeProgress

            return PipeProgress(w, name)

    Scheduler(Store(out), g, cap=2, view=View()).run()
    reader.join(timeout=30)
    lines = [ln.split("\t") for ln in got.decode().splitlines()]
    names = {f[1] for f in lines if f[0] == "it"}
    assert {"a/continuation/26", "a", "b"} <= names
    assert ["done", "a/continuation/26"] in lines  # the stage's line ends when the stage does
    coarse, final = Result.load(out / "a" / "continuation" / "26"), Result.load(out / "a")
    assert coarse.success and final.success and [s.nodes for s in final.stages] == [26, 41]
    assert final.iterations == coarse.iterations + final.stages[-1].iterations
