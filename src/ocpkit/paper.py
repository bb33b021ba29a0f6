"""``ocpkit paper``: the three tasks of Nitschke et al. (2020) in one command.

standing × N random starts → straight running (from the best standing) → curved running (from
straight running) → curved running with leg clearance, each into ``OUT/<task>/``; curved
running is then solved once more from the clearance solution and the lower objective kept
(:data:`RESTART`); then ``OUT/report.md``.  A task whose result already converged is skipped
with ``--resume``; a task with an unconverged or interrupted result is continued from its saved
iterate.
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from .errors import OcpkitError
from .results import RESULT_JSON, Result, ensure_writable_dir
from .run import distinct_results, multistart, run_task
from .task import load_task

PIPELINE = [
    ("standing", None),
    ("straight-running", "standing"),
    ("curved-running", "straight-running"),
    ("curved-running-clear", "curved-running"),
]


#: Curved running has several local optima: after the pipeline, the task is solved once more
#: from the converged clearance solution (feasible for it) and the lower objective is kept.
RESTART = ("curved-running", "curved-running-clear")


def restart_from(out: Path, name: str, parent: str, quiet: bool = False, stream=None) -> dict:
    """Solve ``name`` again from ``parent``'s converged result (used as is) into
    ``out/name/restart``; if it converges to a lower objective (by more than 1e-6 relative)
    it replaces ``out/name``.

    The kept result counts both solves (iterations, wall, CPU and callback time) and records
    both in ``extra["solves"]``; a result that already has them is left alone (``--resume``).
    """
    stream = stream or sys.stderr
    first = Result.load(out / name)
    if "solves" in first.extra:
        return {"skipped": True}
    task = load_task(name)
    task.guess = {"type": "result"}
    print(f"[paper] {name}: solving again from {parent} …", file=stream, flush=True)
    again = run_task(task, out / name / "restart", guess=Result.load(out / parent), quiet=quiet)
    if again.status == -100:
        raise KeyboardInterrupt
    better = again.success and again.objective < first.objective - 1e-6 * abs(first.objective)   # not rounding
    kept, other = (again, first) if better else (first, again)
    kept.extra["solves"] = [
        {"from": dict(PIPELINE).get(name) if s is first else parent, "status": s.status, "iterations": s.iterations,
         "objective": s.objective, "wall_time": s.wall_time, "kept": s is kept} for s in (first, again)]
    kept.iterations += other.iterations
    kept.wall_time += other.wall_time
    kept.cpu_time += other.cpu_time
    kept.callback_time += other.callback_time
    kept.save(out / name)
    print(f"[paper] {name}: from {parent}: {again.message} objective {again.objective:.6g} "
          f"(first {first.objective:.6g}); kept the {'restart' if better else 'first solve'}", file=stream)
    return {"status": again.status, "objective": again.objective, "kept": "restart" if better else "first"}


def run_paper(out: Path, starts: int = 50, seed: int = 0, resume: bool = False, quiet: bool = False,
              tasks: list[str] | None = None, stream=None, continuation: bool = True) -> int:
    """Run the pipeline; returns the number of tasks that did not converge.

    Raises KeyboardInterrupt after saving the current iterate when a solve was interrupted.
    """
    stream = stream or sys.stderr
    out = Path(out)
    marker = out / "paper.json"
    if out.exists() and any(out.iterdir()) and not resume:
        raise OcpkitError(f"output folder {out} is not empty; use --resume to continue it or choose another --out")
    ensure_writable_dir(out)
    selected = [t for t, _ in PIPELINE if tasks is None or t in tasks]
    failures = 0
    t0 = time.perf_counter()
    log = {"starts": starts, "seed": seed, "tasks": {}}
    for name, parent in PIPELINE:
        if name not in selected:
            continue
        folder = out / name
        prev = Result.load(folder) if (folder / RESULT_JSON).exists() else None
        if prev is not None and prev.success and name != "standing":
            print(f"[paper] {name}: already converged in {folder}, skipped", file=stream)
            log["tasks"][name] = {"status": prev.status, "skipped": True}
            continue
        print(f"[paper] {name} …", file=stream, flush=True)
        if name == "standing":
            summary = multistart("standing", starts, folder, seed=seed, quiet=quiet, stream=stream)
            ok = summary["best"] is not None
            log["tasks"][name] = {"converged": summary["converged"], "starts": starts, "on_toes": summary["on_toes"],
                                  "wall_time": summary["wall_time"]}
            if not ok:
                failures += 1
                print(f"[paper] standing: none of {starts} starts converged", file=stream)
                break
            continue
        task = load_task(name)
        if parent is not None and not (out / parent / RESULT_JSON).exists():
            raise OcpkitError(f"{name}: needs the result of {parent} in {out / parent}")
        guess = prev if prev is not None else Result.load(out / parent)
        if prev is not None:
            # continue from the saved iterate: no offsets (they were applied the first time)
            task.guess = {"type": "result"}
        guesses = None
        k = int(task.spec.get("continuation", {}).get("starts", 1))
        if prev is None and continuation and k > 1 and (out / parent / "multistart.json").exists():
            guesses = distinct_results(out / parent, k)     # the best first
            print(f"[paper] {name}: coarse stage from {len(guesses)} distinct {parent} solutions: "
                  + ", ".join(g.extra["source"] for g in guesses), file=stream, flush=True)
        res = run_task(task, folder, guess=guess if not guesses else None, guesses=guesses, quiet=quiet,
                       continuation=continuation and prev is None, workers=os.cpu_count() or 1)
        log["tasks"][name] = {"status": res.status, "iterations": res.iterations, "wall_time": res.wall_time}
        print(f"[paper] {name}: {res.message} ({res.iterations} iterations, {res.wall_time:.1f} s)", file=stream)
        if res.status == -100:
            print(f"[paper] interrupted; iterate saved in {folder}; rerun with --resume", file=stream)
            raise KeyboardInterrupt   # the CLI exits 130, as for an interrupted `ocpkit solve`
        if not res.success:
            failures += 1
            print(f"[paper] {name} did not converge; its best iterate is in {folder}", file=stream)
    task_name, parent = RESTART
    if task_name in selected and parent in selected and not failures:
        log["tasks"][task_name + " restart"] = restart_from(out, task_name, parent, quiet=quiet, stream=stream)
    log["wall_time"] = time.perf_counter() - t0
    (marker).write_text(json.dumps(log, indent=1) + "\n")
    try:
        from .report import write_report
        write_report(out)
    except ImportError:
        pass
    return failures
