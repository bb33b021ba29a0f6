"""Task graphs of pipelines, and running them (``ocpkit run``).

:func:`pipeline_graph` turns a :class:`~ocpkit.engine.pipelines.Pipeline` into a
:class:`~ocpkit.engine.graph.Graph`:

* a task is a node (:class:`~ocpkit.engine.jobs.TaskJob`) that needs its ``from`` task; the
  pipeline's stages (one task, or consecutive tasks of one ``group``) are ``after`` edges, so a
  stage starts when the one before it has ended; a stage of several tasks is a pool;
* a multi-start task is a fan-out of its random starts and a fan-in picking the best
  (:func:`~ocpkit.engine.batch.add_multistart`);
* a study stage (``sweep``) is a fan-out of its cases and a fan-in writing ``summary.csv``
  (:func:`ocpkit.engine.cases.add_sweep`);
* ``early`` is an early edge, ``restart_from`` a node after all the others that may replace a
  task's result;
* with ``--resume`` a converged task is done from its checkpoint, an unconverged one continues
  from its saved iterate.

:func:`run_pipeline` runs that graph with the :class:`~ocpkit.engine.scheduler.Scheduler`,
writes ``pipeline.json`` and (``report = true``) ``report.md``.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..errors import OcpkitError
from ..results import Result
from .batch import multistart_nodes
from .graph import Early, Graph, Node, Outcome
from .jobs import ReportPart, RestartJob, TaskJob
from .pipelines import PIPELINE_JSON, Pipeline
from .scheduler import Scheduler
from .stages import task_chain
from .store import Store


def pipeline_graph(
    pl: Pipeline,
    out: Path,
    starts: int | None = None,
    seed: int | None = None,
    resume: bool = False,
    tasks: list[str] | None = None,
    continuation: bool = True,
    early_start: bool = True,
    cpus: int | None = None,
    report: bool = False,
    store: Store | None = None,
    log: Any = None,
) -> Graph:
    """The task graph of ``pl`` in the output folder ``out`` (module notes); the arguments are
    those of :func:`run_pipeline`."""
    cpus = cpus or os.cpu_count() or 1
    if out.exists() and any(out.iterdir()) and not resume:
        raise OcpkitError(f"output folder {out} is not empty; use --resume to continue it or choose another --out")
    store = store or Store(out)
    saved, parents = store.checkpoints(pl.names())  # what the output folder already holds, read once
    # the selected tasks in stages; unknown names, unreadable task files: errors before a solve
    stages = pl.plan(tasks, converged={n for n, r in saved.items() if r.success})
    selected = [t.name for st in stages for t in st]
    excludes = {t.name: t.exclude for t in pl.tasks if t.exclude}
    nodes: list[Node] = []
    have: set[str] = set()
    before: tuple = ()
    t0 = time.perf_counter()
    for stage in stages:
        here: list[Node] = []
        for pt in stage:
            if pt.parent is not None and pt.parent not in have:  # a parent not solved in this run
                done = parents.get(pt.parent)
                if done is None:
                    raise OcpkitError(f"{pt.name}: needs the result of {pt.parent} in {out / pt.parent}")
                nodes.append(Node(pt.parent, None, done=done))
                have.add(pt.parent)
            if pt.sweep is not None:  # a study stage: its cases, and their summary
                nodes += sweep_nodes(pt, out, before, saved)
                here.append(nodes[-1])
                continue
            if pt.starts is not None:
                n = starts if starts is not None else pt.starts
                s = seed if seed is not None else pt.seed
                batch = multistart_nodes(pt.name, pt.task, n, out, s, pt.overrides or None, before, saved, t0)
                batch[0].note = f"{pt.name}: {n} random starts …"
                batch[-1].row_extra = {"starts": n, "seed": s}  # type: ignore[attr-defined]
                nodes += batch
                here.append(batch[-1])
                continue
            prev = saved.get(pt.name)
            job = TaskJob(pt, str(out), continuation, excludes.get(pt.parent) if pt.parent else None, prev)
            node = Node(pt.name, job, needs=(pt.parent,) if pt.parent else (), after=before)
            if prev is not None and prev.success:
                node.done = Outcome(prev, True, {"status": prev.status, "skipped": True})
                node.done.lines = [f"{pt.name}: already converged in {out / pt.name}, skipped"]
            elif continuation and prev is None and pt.early is None:
                nodes += task_chain(pt, job, node, pl.specs.get(pt.name) or {}, nodes, store, out)
            nodes.append(node)
            here.append(node)
        _place(here, cpus)
        for task_node in here:  # a stage chain runs where its task runs; its first node says it starts
            chain = [c for c in nodes if c.pin == task_node.name and c is not task_node and c.done is None]
            for c in chain:
                c.place = task_node.place
            if chain:
                chain[0].note, task_node.note = task_node.note, ""
        have.update(n.name for n in here)
        before = tuple(n.name for n in here)
    by = {n.name: n for n in nodes}
    for pt in pl.tasks:  # early edges: a task started from its parent's settled iterate
        child, parent = by.get(pt.name), by.get(str(pt.parent))
        if pt.early is None or pt.parent is None or child is None or parent is None or parent.done is not None:
            continue
        if early_start and cpus > 1 and pt.parent not in saved and pt.name not in saved:
            child.early = Early(pt.parent, **pt.early)
    last = tuple(n.name for n in nodes if "/" not in n.name)  # the tasks, not the starts of a batch
    for pt in pl.tasks:
        if pt.restart_from is None or pt.name not in selected or pt.restart_from not in selected:
            continue
        again = RestartJob(pt, pt.restart_from, str(out))
        node = Node(f"{pt.name} restart", again, needs=last, after=last, place="here", quiet_skip=True, folder=pt.name)
        nodes.append(node)
    if report:
        names = {n.name for n in nodes}
        for name in selected:
            dep = f"{name} restart" if f"{name} restart" in names else name
            part = ReportPart(str(out), name)
            nodes.append(Node(f"{name} report", part, needs=(dep,), soft=True, background=True, folder=name))
    if log is not None:  # the run's log, written when everything else has ended
        ends = tuple(n.name for n in nodes if not n.background)
        nodes.append(Node(".", log, needs=ends, after=ends, soft=True, place="here", quiet_skip=True))  # DIR itself
    return Graph(pl.name, nodes, store)


def sweep_nodes(pt, out: Path, after: tuple, saved: dict) -> list[Node]:
    """The nodes of a pipeline's study stage ``pt`` (``sweep``): one case per value of the
    sweep (each from ``pt``'s ``from`` task, when it has one), and the fan-in ``pt.name``
    writing ``summary.csv``."""
    from types import SimpleNamespace

    from ..sweeps import expand
    from .cases import SweepSummary, case_nodes

    sweep = dict(pt.sweep)
    mode = sweep.pop("mode", "grid")
    params, cases = expand(pt.load(build=False).spec, sweep, mode, pt.source, pt.task)
    sources = (pt.parent,) if pt.parent else ()
    offsets = {pt.parent: None} if pt.parent else {}  # another task's result: offsets in full
    record = {"pipeline": pt.source, "task": pt.name}
    nodes = case_nodes(cases, pt.task, [], pt.name, sources, offsets, False, after, saved, record)
    if nodes:
        nodes[0].note = f"{pt.name}: {len(cases)} cases …"
    summary = SweepSummary(SimpleNamespace(params=params), tuple((n.name, c) for n, c in zip(nodes, cases)))
    return nodes + [Node(pt.name, summary, needs=tuple(n.name for n in nodes), soft=True, place="here")]


def _place(stage: list[Node], cpus: int) -> None:
    """A stage's tasks to solve: one alone runs here, several are a pool (≥ 2 CPUs)."""
    todo = [n for n in stage if n.done is None and isinstance(n.job, TaskJob)]
    pool = len(todo) > 1 and cpus > 1
    for n in todo:
        n.place = "pool" if pool else "here"
        n.note = "" if pool else f"{n.name} …"
    if pool:
        names = [n.name for n in todo]
        many = f"{', '.join(names)}: {cpus} at a time" if len(names) > cpus else f"{' and '.join(names)} at once"
        todo[0].note = many + " …"


@dataclass
class LogJob:
    """The last node of a pipeline's graph: ``pipeline.json`` (what was run, wall times), from
    the rows the run collected (it runs in the scheduler's process)."""

    log: dict
    names: list
    t0: float

    def __call__(self, inputs, ctx) -> Outcome:
        log = self.log
        order = {n: i for i, n in enumerate(self.names)}  # the file's order (a pool ends in any order)
        log["tasks"] = dict(sorted(log["tasks"].items(), key=lambda kv: order.get(kv[0], len(order))))
        log["wall_time"] = time.perf_counter() - self.t0
        return Outcome(None, True, {}, files={PIPELINE_JSON: (json.dumps(log, indent=1) + "\n").encode()})


def run_pipeline(
    pl: Pipeline,
    out: Path,
    starts: int | None = None,
    seed: int | None = None,
    resume: bool = False,
    quiet: bool = False,
    tasks: list[str] | None = None,
    stream=None,
    continuation: bool = True,
    early_start: bool = True,
    report: bool | None = None,
    executor: cf.Executor | str | None = None,
) -> int:
    """Run the pipeline ``pl`` into ``out``; returns the number of tasks that did not converge.

    ``starts``/``seed`` replace those of every multi-start task; ``tasks`` selects pipeline
    tasks (a parent not selected must have its result in ``out``); ``report`` (default: the
    pipeline's ``report``) writes ``out/report.md`` at the end (:func:`ocpkit.report.write_report`).
    ``executor``: where pool nodes run — ``"local"`` (default: forked processes, one per CPU),
    ``"dask"``, ``"dask://HOST:PORT"`` or an Executor of your own (not shut down here).
    Raises KeyboardInterrupt after saving the current iterates when a solve was interrupted.
    """
    stream = stream or sys.stderr
    out = Path(out)
    want_report = report if report is not None else pl.report
    log: dict[str, Any] = {"pipeline": pl.name, "source": pl.source, "starts": starts, "seed": seed, "tasks": {}}
    failures = 0
    reported: dict = {}
    t0 = time.perf_counter()
    said = f"[{pl.name}] "
    view = None  # the live view, once the run has one (its lines go there)

    def tell(line: str) -> None:
        if view is not None and view.fd >= 0:
            view.say(line)
        else:
            print(line, file=stream, flush=True)

    def on_end(node: Node, o: Outcome) -> None:
        nonlocal failures
        if node.name.endswith(" report"):
            if o.row.get("report") is not None:
                reported[node.name[: -len(" report")]] = o.row["report"]
            return
        if "/" in node.name or node.name == ".":  # a start of a batch; the log
            return
        if node.name.endswith(" restart"):
            if o.row:
                log["tasks"][node.name] = o.row
            reported.pop(node.name[: -len(" restart")], None)
            return
        extra = getattr(node, "row_extra", None)
        if extra is not None:  # a multi-start's fan-in
            log["tasks"][node.name] = {
                "converged": o.row.get("converged", 0),
                **extra,
                "wall_time": o.row.get("wall_time"),
            }
            if not o.ok:
                failures += 1
                tell(f"{said}{node.name}: none of {extra['starts']} starts converged")
            return
        if o.row.get("skipped"):
            log["tasks"][node.name] = o.row
            return
        if "rows" in o.row:  # a study stage's fan-in
            states = [r["state"] for r in o.row["rows"]]
            conv = sum(s in ("converged", "reused") for s in states)
            log["tasks"][node.name] = {"cases": len(states), "converged": conv}
            tell(f"{said}{node.name}: {conv} of {len(states)} cases converged")
            failures += len(states) - conv
            return
        r = o.row
        log["tasks"][node.name] = {"status": r["status"], "iterations": r["iterations"], "wall_time": r["wall_time"]}
        tell(f"{said}{node.name}: {r['message']} ({r['iterations']} iterations, {r['wall_time']:.1f} s)")
        if not r["success"]:
            failures += 1
            tell(f"{said}{node.name} did not converge; its best iterate is in {out / node.name}")

    g = pipeline_graph(
        pl, out, starts, seed, resume, tasks, continuation, early_start, report=want_report,
        log=LogJob(log, pl.names(), t0),
    )  # fmt: skip
    for node in g:  # what the checkpoints hold: said (a task's and a converged stage's) and logged as before
        if node.done is not None and node.job is not None and (node.name in pl.names() or node.pin):
            for line in node.done.lines:
                print(said + line, file=stream, flush=True)
            if getattr(node, "row_extra", None) is None and node.name in pl.names():
                log["tasks"][node.name] = node.done.row
    from .executors import Pool

    from .view import LiveView, wanted

    pool = Pool(executor)
    view = LiveView(stream) if wanted(stream, quiet) else None
    store = Store(out)
    sched = Scheduler(store, g, executor=pool.ex, stream=stream, quiet=quiet, on_end=on_end, view=view)
    try:
        sched.run()
    except KeyboardInterrupt:
        saved = [str(out / n) for n, o in sched.st.outcomes.items() if o.interrupted]
        print(f"{said}interrupted; iterates saved in {', '.join(saved)}; rerun with --resume", file=stream)
        raise
    finally:
        pool.close(cancel=sched.st.interrupted or sched.st.error is not None)
    if want_report:
        from ..report import write_report

        write_report(out, tasks=pl.names(), done=reported, results=store.saved_results(pl.names()))
    return failures


__all__ = ["LogJob", "Result", "pipeline_graph", "run_pipeline"]
