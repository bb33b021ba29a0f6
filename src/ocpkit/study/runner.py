"""Running a study: the case workers, resuming, interrupts, and the order cases run in."""

from __future__ import annotations

import concurrent.futures as cf
import copy
import json
import os
import signal
import sys
import threading
from pathlib import Path
from typing import Any

from ..guess import guess_offset, guess_table, spec_from_result
from ..results import RESULT_JSON, Result, atomic_write_bytes, ensure_writable_dir
from .executors import _died, _Pool
from .files import FIRST, Case, Study, _first_spec, _fmt, _is_result, load_study, require_plugins
from .summary import INTERRUPTED, converged, plot_summary, row_from_folder, write_summary

CASE_JSON = "case.json"
PROGRESS_LOG = "progress.log"  #: live IPOPT progress of a case (tail -f it)


def interrupted_in(folder: Path) -> bool:
    """Whether ``folder`` holds the iterate of an interrupted solve (status -100)."""
    try:
        return json.loads((Path(folder) / RESULT_JSON).read_text()).get("status") == INTERRUPTED
    except (OSError, json.JSONDecodeError):
        return False


def _sigterm(sig, frame):
    raise KeyboardInterrupt


def _build(task_ref: str, spec: dict):
    """The task of a case: the base file's validation, then exactly ``spec``."""
    from ..task import build_task, load_task

    task = load_task(task_ref, overrides=spec, build=False)
    task.spec = spec
    task.name = str(spec.get("name", task.name))
    return build_task(task)


def _stop_signals() -> bool:
    """In a worker's main thread: SIGINT stops the running IPOPT solve (which saves its iterate)
    and is ignored outside it; SIGTERM does the same as SIGINT.  Returns whether installed."""
    if threading.current_thread() is not threading.main_thread():
        return False  # e.g. a Dask worker thread: the executor cancels instead
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda sig, frame: signal.raise_signal(signal.SIGINT))
    return True


def _solve_case(task_ref: str, spec: dict, folder: str, plugins: list[str]) -> dict:
    """Worker: solve one case into ``folder`` (top-level, plain arguments, so it pickles).

    SIGINT or SIGTERM stops the solve after its current iteration; the iterate is saved in
    ``folder`` (status -100), and a rerun of the study continues the case from it.
    """
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from ..run import run_task
    from ..task import load_task

    require_plugins(plugins)
    own = _stop_signals()

    def solve_missing(name: str, other: Path) -> Result:
        return run_task(load_task(name), other, quiet=True, handle_sigint=own, solve_missing=solve_missing)

    task = _build(task_ref, spec)
    res = run_task(
        task, Path(folder), quiet=True, handle_sigint=own, solve_missing=solve_missing, log=Path(folder) / PROGRESS_LOG
    )
    return {"status": res.status, "success": res.success}


def _solve_named(task_ref: str, folder: str, plugins: list[str]) -> dict:
    """Worker: solve a task (a prerequisite initial guess) into ``folder``."""
    from ..task import load_task

    require_plugins(plugins)
    task = load_task(task_ref)
    return _solve_case(task_ref, task.spec, folder, plugins)


def run_study(
    study_path: str | Path,
    out: str | Path | None = None,
    executor: cf.Executor | str | None = None,
    quiet: bool = False,
    stream=None,
) -> list[dict]:
    """Run a study file; returns the summary rows (also in ``OUT/summary.csv``).

    Parameters
    ----------
    out : folder, optional
        Default: the study's ``[output] folder``, else ``results/<study name>``.
    executor : Executor or spec string, optional
        A :class:`concurrent.futures.Executor`, or a spec for :func:`make_executor` (default
        ``"local"``).  Executors made here are shut down at the end.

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
        return _run(st, out, executor, quiet, stream)
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)


def _run(st: Study, out, executor, quiet, stream) -> list[dict]:
    pool = _Pool(executor)  # first: a bad executor spec writes nothing
    try:
        out = ensure_writable_dir(Path(out) if out else (st.output or Path("results") / st.name)).resolve()
        atomic_write_bytes(out / "study.toml", Path(st.path).read_bytes())
    except BaseException:
        pool.close()
        raise
    rows: dict[Any, dict] = {}
    base_ref = str(st.base_path)

    def say(msg):
        if not quiet:
            print(f"[{st.name}] {msg}", file=stream, flush=True)

    def record(key, case: Case | None, outcome: dict):
        folder = out / (case.name if case else FIRST)
        row = {
            "case": case.name if case else FIRST,
            "values": case.values if case else {},
            "folder": str(folder),
            "attempts": outcome.get("attempts", 0),
        }
        if outcome.get("ok") and (folder / RESULT_JSON).is_file():
            row.update(row_from_folder(folder, outcome.get("state")))
        elif outcome.get("pending"):
            row.update({"state": "pending", "error": outcome.get("error", "")})
        else:
            row.update({"state": "failed", "error": outcome.get("error", "")})
        rows[key] = row
        say(
            f"{row['case']}: {row['state']}"
            + (
                f" (status {row.get('status')}, {row.get('iterations')} iterations, objective {row.get('objective'):.6g})"
                if row.get("objective") is not None
                else f" ({row.get('error')})"
            )
        )
        return row

    def attempt(fn, *args) -> dict:
        """One attempt: ok / error (not retried) / died (retry)."""
        try:
            fut = pool.submit(fn, *args)
            try:
                fut.result()
            except KeyboardInterrupt:
                interrupted.append(True)
                pool.interrupt([fut])
                if fut.cancelled():
                    return {"ok": False, "died": False, "pending": True, "error": "not run (interrupted)"}
                fut.result()  # the case has saved its iterate (its own error: below)
            return {"ok": True}
        except Exception as e:
            if _died(e):
                return {"ok": False, "died": True, "error": f"worker died ({type(e).__name__})"}
            return {
                "ok": False,
                "died": False,
                "error": f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}",
            }

    def run_one(fn, *args, attempts_done: int = 0) -> dict:
        o = attempt(fn, *args) if attempts_done == 0 else {"died": True}
        n = 1 if attempts_done == 0 else attempts_done
        if o.get("died") and not interrupted:
            o = attempt(fn, *args)
            n += 1
        o["attempts"] = n
        return o

    def case_job(case: Case, spec: dict):
        folder = out / case.name
        resumed = interrupted_in(folder)
        if resumed:  # continue the saved iterate (it already has the offsets applied)
            spec = copy.deepcopy(spec)
            spec["initial_guess"] = {"type": "result", "path": str(folder)}
        ensure_writable_dir(folder)
        atomic_write_bytes(
            folder / CASE_JSON,
            (
                json.dumps(
                    {"study": str(st.path), "base": base_ref, "values": case.values, "spec": spec, "resumed": resumed},
                    indent=1,
                    default=_fmt,
                )
                + "\n"
            ).encode(),
        )
        return (_solve_case, base_ref, spec, str(folder), st.plugins)

    interrupted: list[bool] = []

    try:
        # the seed: a result folder, or a task solved into OUT/first
        seed_folder, seed_offset = None, None
        if st.first is not None:
            if _is_result(st.first):
                seed_folder = Path(st.first).resolve()
            else:
                fref, fspec = _first_spec(st)
                ff = out / FIRST
                if converged(ff):
                    record(FIRST, None, {"ok": True, "state": "reused"})
                else:
                    run_spec = fspec
                    if interrupted_in(ff):  # continue its saved iterate
                        run_spec = copy.deepcopy(fspec)
                        run_spec["initial_guess"] = {"type": "result", "path": str(ff)}
                    say(f"first: solving {st.first} into {ff}" + (" (resumed)" if run_spec is not fspec else ""))
                    ensure_writable_dir(ff)
                    record(FIRST, None, run_one(_solve_case, fref, run_spec, str(ff), st.plugins))
                    if interrupted:
                        raise KeyboardInterrupt
                if rows[FIRST]["state"] != "failed":
                    seed_folder, seed_offset = ff, guess_offset(fspec)
        todo = []
        for case in st.cases:
            if converged(out / case.name):
                record(case.index, case, {"ok": True, "state": "reused"})
            else:
                todo.append(case)
        if st.chain:
            src_folder, src_offset = seed_folder, seed_offset
            for case in st.cases:
                if case in todo:
                    spec = case.spec if src_folder is None else spec_from_result(case.spec, src_folder, src_offset)
                    record(case.index, case, run_one(*case_job(case, spec)))
                    if interrupted:
                        break
                if rows[case.index]["state"] == "converged" or rows[case.index]["state"] == "reused":
                    src_folder, src_offset = out / case.name, guess_offset(case.spec)
        else:
            specs = {
                c.index: (c.spec if seed_folder is None else spec_from_result(c.spec, seed_folder, seed_offset))
                for c in todo
            }
            # initial guesses from other tasks: solved once, before the cases, beside them
            needed = []
            for c in todo:
                g = guess_table(specs[c.index])
                if g.get("type") == "task" and g.get("task") not in needed:
                    needed.append(g["task"])
            for name in needed:
                if not (out / name / RESULT_JSON).is_file():
                    say(f"initial guess: solving task {name!r} into {out / name}")
                    o = run_one(_solve_named, name, str(out / name), st.plugins)
                    if interrupted:
                        raise KeyboardInterrupt
                    if not o.get("ok"):
                        say(f"initial guess task {name!r} failed: {o.get('error')}")
            futs: dict[cf.Future, Case] = {}
            retry: list[tuple[Case, bool]] = []
            for c in todo:
                try:
                    futs[pool.submit(*case_job(c, specs[c.index]))] = c
                except Exception as e:  # noqa: BLE001 - an unusable executor fails the case, loudly
                    record(c.index, c, {"ok": False, "attempts": 1, "error": f"{type(e).__name__}: {e}"})
            try:
                finished = list(cf.as_completed(futs))
            except KeyboardInterrupt:  # stop the running cases (they save their iterates)
                interrupted.append(True)
                pool.interrupt(list(futs))
                finished = [f for f in futs if f.done() and not f.cancelled()]
            for f in finished:
                c = futs[f]
                try:
                    f.result()
                    record(c.index, c, {"ok": True, "attempts": 1})
                except Exception as e:
                    if _died(e):  # a broken process pool cannot tell whose worker died
                        retry.append((c, not isinstance(e, cf.BrokenExecutor)))
                    else:
                        record(
                            c.index,
                            c,
                            {
                                "ok": False,
                                "attempts": 1,
                                "error": f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}",
                            },
                        )
            for c, own in (
                sorted(retry, key=lambda r: r[0].index) if not interrupted else ()
            ):  # alone: a death is this case's
                say(f"{c.name}: worker died; retrying")
                record(c.index, c, run_one(*case_job(c, specs[c.index]), attempts_done=1 if own else 0))
    except KeyboardInterrupt:
        interrupted.append(True)
    finally:
        pool.close()
        for c in st.cases:  # never drop a case: not run (interrupted, or an error above)
            if c.index not in rows:
                rows[c.index] = {
                    "case": c.name,
                    "values": c.values,
                    "folder": str(out / c.name),
                    "state": "pending",
                    "attempts": 0,
                    "error": "not run",
                }
        ordered = ([rows[FIRST]] if FIRST in rows else []) + [rows[c.index] for c in st.cases if c.index in rows]
        if ordered:
            write_summary(out, st, ordered)
    if interrupted:
        saved = [r["case"] for r in ordered if r.get("state") == "interrupted"]
        say(
            "interrupted; "
            + (f"iterates saved in {', '.join(saved)}; " if saved else "")
            + "rerun the study to continue"
        )
        raise KeyboardInterrupt
    if ordered:
        try:
            plot_summary(out, st, ordered)
        except Exception as e:  # noqa: BLE001 - a figure problem must not lose the study
            say(f"summary plot not written: {type(e).__name__}: {e}")
    return ordered
