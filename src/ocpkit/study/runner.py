"""Running a study: its task graph — the ``first`` task, the tasks its cases take their guess
from, the cases (a fan-out, chained or not) — run by the engine's scheduler, then the summary."""

from __future__ import annotations

import concurrent.futures as cf
import json
import signal
import sys
import threading
from pathlib import Path
from typing import Any

from ..engine.cases import CASE_JSON, PROGRESS_LOG, CaseJob, build_case, case_nodes, changed_fields, resumable
from ..engine.executors import Pool
from ..engine.graph import Graph, Node, Outcome
from ..engine.scheduler import Scheduler
from ..engine.store import Store
from ..guess import guess_offset, guess_table, guess_time_scale
from ..results import INTERRUPTED, RESULT_JSON, Result, atomic_write_bytes, ensure_writable_dir
from .files import FIRST, Study, _first_spec, _is_result, load_study
from .summary import plot_pairs, plot_summary, row_from_folder, write_summary

__all__ = ["CASE_JSON", "PROGRESS_LOG", "interrupted_in", "run_study"]

_build = build_case  # the task of a case (used by the tests)


def interrupted_in(folder: Path) -> bool:
    """Whether ``folder`` holds the iterate of an interrupted solve (status INTERRUPTED)."""
    try:
        return json.loads((Path(folder) / RESULT_JSON).read_text()).get("status") == INTERRUPTED
    except (OSError, json.JSONDecodeError):
        return False


def _sigterm(sig, frame):
    raise KeyboardInterrupt


def run_study(
    study_path: str | Path,
    out: str | Path | None = None,
    executor: cf.Executor | str | None = None,
    quiet: bool = False,
    stream=None,
    continue_limited: bool = False,
) -> list[dict]:
    """Run a study file; returns the summary rows (also in ``OUT/summary.csv``).

    Parameters
    ----------
    out : folder, optional
        Default: the study's ``[output] folder``, else ``results/<study name>``.
    executor : Executor or spec string, optional
        A :class:`concurrent.futures.Executor`, or a spec for :func:`make_executor` (default
        ``"local"``).  Executors made here are shut down at the end.
    continue_limited : bool
        A case (or ``first``) that stopped at its iteration or CPU-time limit in an earlier run
        continues from its own last iterate (another ``max_iter`` iterations) instead of being
        solved again from its source (the default, which repeats the first run's path).

    Raises
    ------
    KeyboardInterrupt
        After Ctrl-C or SIGTERM: every running case (forked workers) stops after its current
        IPOPT iteration and saves its iterate; the summary is written (those cases
        ``interrupted``, cases not started ``pending``) before the exception is raised.  A
        rerun continues each interrupted case from its saved iterate.
    """
    stream = stream or sys.stderr
    st = load_study(study_path)
    old = None
    if threading.current_thread() is threading.main_thread():
        old = signal.signal(signal.SIGTERM, _sigterm)  # SIGTERM: as Ctrl-C (iterates saved)
    try:
        return _run(st, out, executor, quiet, stream, continue_limited)
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)


def study_graph(st: Study, out: Path, saved: dict, continue_limited: bool = False) -> Graph:
    """The task graph of study ``st`` in ``out``: the ``first`` task (a node when it is a task
    to solve, a done node when it is a result folder or converged), the tasks the cases' initial
    guesses name (unchained), and the cases (:func:`~ocpkit.engine.cases.case_nodes`);
    ``continue_limited``: see :func:`run_study`."""
    base_ref = str(st.base_path)
    nodes: list[Node] = []
    sources: tuple = ()
    offsets: dict[str, Any] = {}
    time_scales: dict[str, float] = {}
    if st.first is not None:
        if _is_result(st.first):
            res = Result.load(Path(st.first).resolve())
            nodes.append(Node(FIRST, None, done=Outcome(res, True, {"outside": True})))
            offsets[FIRST] = None  # an outside result: offsets and advances apply in full
        else:
            fref, fspec = _first_spec(st)
            prev = saved.get(FIRST)
            job = CaseJob(fref, fspec, st.plugins, (), {}, resumable(prev, continue_limited), {}, seed=True)
            node = Node(FIRST, job, retries=1)
            if prev is not None and prev.success:
                node.done = Outcome(prev, True, {"state": "reused"})
            else:
                node.note = f"first: solving {st.first} into {out / FIRST}" + (" (resumed)" if job.resumed else "")
            nodes.append(node)
            offsets[FIRST] = guess_offset(fspec)
            time_scales[FIRST] = guess_time_scale(fspec)
        sources = (FIRST,)
    after: tuple = ()
    if not st.chain:  # initial guesses from other tasks: solved once, before the cases
        needed: list[str] = []
        for c in st.cases:
            g = guess_table(c.spec)
            if (
                g.get("type") == "task"
                and g.get("task") not in needed
                and not (out / g["task"] / RESULT_JSON).is_file()
            ):
                needed.append(g["task"])
        for name in needed:
            from ..task import load_task

            job = CaseJob(name, load_task(name, build=False).spec, st.plugins)
            nodes.append(
                Node(
                    name, job, after=sources, retries=1, note=f"initial guess: solving task {name!r} into {out / name}"
                )
            )
        after = tuple(needed)
    rec = {"study": str(st.path), "base": base_ref}
    nodes += case_nodes(
        st.cases, base_ref, st.plugins, "", sources, offsets, st.chain, after, saved, rec, time_scales, continue_limited
    )
    return Graph(st.name, nodes)


def _run(st: Study, out, executor, quiet, stream, continue_limited=False) -> list[dict]:
    pool = Pool(executor)  # first: a bad executor spec writes nothing
    try:
        out = ensure_writable_dir(Path(out) if out else (st.output or Path("results") / st.name)).resolve()
        atomic_write_bytes(out / "study.toml", Path(st.path).read_bytes())
    except BaseException:
        pool.close()
        raise
    store = Store(out)
    saved, _ = store.checkpoints([FIRST, *(c.name for c in st.cases)])
    g = study_graph(st, out, saved, continue_limited)
    rows: dict[Any, dict] = {}
    index = {c.name: c for c in st.cases}

    def say(msg):
        if not quiet:
            print(f"[{st.name}] {msg}", file=stream, flush=True)

    def record(node: Node, o: Outcome) -> None:
        case = index.get(node.name)
        if case is None and node.name != FIRST:
            return
        folder = out / node.name
        row: dict[str, Any] = {
            "case": node.name,
            "values": case.values if case else {},
            "folder": str(folder),
            "attempts": attempts.get(node.name, 0),
        }
        if o.result is not None and (folder / RESULT_JSON).is_file():
            row.update(row_from_folder(folder, o.row.get("state")))
        elif o.row.get("skipped"):
            row.update({"state": "pending", "error": "not run"})
        else:
            row.update({"state": "failed", "error": o.row.get("error", "")})
        rows[node.name] = row
        changed = changed_fields(folder, case.spec) if case is not None and row["state"] == "reused" else []
        say(
            f"{row['case']}: {row['state']}"
            + (
                f" (status {row.get('status')}, {row.get('iterations')} iterations, objective {row.get('objective'):.6g})"
                if row.get("objective") is not None
                else f" ({row.get('error')})"
            )
            + (
                f" — solved with another task than the study now gives it ({', '.join(changed)} changed); "
                "delete its folder to solve it again"
                if changed
                else ""
            )
        )

    sched = Scheduler(store, g, executor=pool.ex, quiet=True, stream=stream, on_end=record)
    attempts = sched.st.attempts  # submissions per node (a died worker's case: two)
    for node in g:  # converged in an earlier run
        if node.done is not None and node.job is not None:
            record(node, node.done)
    interrupted = False
    try:
        sched.run()
    except KeyboardInterrupt:
        interrupted = True
    except Exception as e:  # noqa: BLE001 - a case's own error fails that case, not the study
        say(f"{type(e).__name__}: {e}")
    finally:
        pool.close(cancel=interrupted)
        ordered = ([rows[FIRST]] if FIRST in rows else []) + [
            rows.get(c.name)
            or {
                "case": c.name,
                "values": c.values,
                "folder": str(out / c.name),
                "state": "pending",
                "attempts": 0,
                "error": "not run",
            }
            for c in st.cases
        ]
        if ordered:
            write_summary(out, st, ordered)
    if interrupted:
        saved_ = [r["case"] for r in ordered if r.get("state") == "interrupted"]
        say(
            "interrupted; "
            + (f"iterates saved in {', '.join(saved_)}; " if saved_ else "")
            + "rerun the study to continue"
        )
        raise KeyboardInterrupt
    try:
        plot_summary(out, st, ordered)
        plot_pairs(out, st, ordered)
    except Exception as e:  # noqa: BLE001 - a figure problem must not lose the study
        say(f"summary plot not written: {type(e).__name__}: {e}")
    return ordered
