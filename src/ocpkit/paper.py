"""``ocpkit paper``: the three tasks of Nitschke et al. (2020) in one command.

standing × N random starts → straight running (from the best standing) → curved running and
curved running with leg clearance (both from straight running, each in its own forked process),
each into ``OUT/<task>/``; if the clearance solution has the lower objective, curved running is
solved once more from it (:data:`RESTART`); then ``OUT/report.md``.  A task whose result
already converged is skipped with ``--resume``; a task with an unconverged or interrupted
result is continued from its saved iterate.

With two or more CPUs, curved running does not wait for straight running to meet its
tolerance: it starts from straight running's iterate once that has settled (:class:`EarlyStart`,
:data:`EARLY`), on the core the 50-interval straight solve leaves idle; the clearance task
starts from the converged straight-running solution.
"""
from __future__ import annotations

import concurrent.futures as cf
import json
import os
import signal
import sys
import time
from pathlib import Path

from .errors import OcpkitError
from .forking import ForkExecutor
from .results import RESULT_JSON, Result, ensure_writable_dir
from .run import distinct_results, multistart, run_task
from .task import load_task

PIPELINE = [
    ("standing", None),
    ("straight-running", "standing"),
    ("curved-running", "straight-running"),
    ("curved-running-clear", "straight-running"),
]


#: ``(task, parent)``: with two or more CPUs ``task`` starts from ``parent``'s settled iterate
#: while ``parent`` is still being solved (see :class:`EarlyStart`); ``ocpkit paper
#: --no-early-start`` waits for the converged ``parent`` instead.
EARLY = ("curved-running", "straight-running")
#: Where the iterate that started :data:`EARLY`'s task is saved, inside the parent's folder.
EARLY_FOLDER = "early-iterate"
#: When :data:`EARLY`'s parent iterate has settled (:class:`EarlyStart`'s keyword arguments).
EARLY_CRITERION = {"window": 50, "settle": 5e-3, "feasible": 1e-3}


#: Curved running has several local optima.  The clearance solution is feasible for curved
#: running, so when its objective is the lower one, curved running sits in a worse optimum and
#: is solved once more from it (the lower objective is kept; see :func:`restart_from`).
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


def _solve_task(out: Path, name: str, parent: str, quiet: bool, continuation: bool, workers: int,
                stream, watch=None) -> Result:
    """Solve pipeline task ``name`` into ``out/name`` from ``out/parent`` (or continue its saved
    unconverged iterate)."""
    folder = out / name
    prev = Result.load(folder) if (folder / RESULT_JSON).exists() else None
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
                   continuation=continuation and prev is None, workers=workers, watch=watch)
    if prev is None and parent is not None and Path(parent).name == EARLY_FOLDER:
        g = Result.load(out / parent)      # say where the initial guess came from
        res.extra["initial_guess"] = {"task": str(Path(parent).parent), "iteration": g.iterations,
                                      "objective": g.objective, "constraint_violation": g.constraint_violation,
                                      "folder": str(out / parent)}
        res.save(folder)
    return res


class EarlyStart:
    """Start a dependent task from a running solve's iterate once that iterate has settled.

    Passed as ``watch`` to the parent's final solve (:func:`ocpkit.solver.solve`).  After each
    iteration it checks whether the iterate is feasible to ``feasible`` (IPOPT's ``inf_pr``)
    and the objective fell by less than ``settle`` (relative) over the last ``window``
    iterations.  The first iterate that is saves itself into ``out/parent/EARLY_FOLDER`` and
    ``name`` is solved from it in a forked process (:class:`~ocpkit.forking.ForkExecutor`,
    :attr:`executor`, two workers), while the parent's solve goes on.  The fork happens inside
    IPOPT's callback; the child runs only its own solve and exits.

    The criterion depends only on the parent's iterations, so the same run starts the task
    from the same iterate.  For straight running → curved running in ``ocpkit paper``: the
    iterate within 0.5 % of an objective that no longer falls, and feasible to the tolerance
    the converged solution meets (``constr_viol_tol`` 1e-3), differs from the solution by less
    than the move onto the circle changes it (docs/runmad.md).
    """

    def __init__(self, out: Path, name: str, parent: str, quiet: bool = False, continuation: bool = True,
                 window: int = 50, settle: float = 5e-3, feasible: float = 1e-3, stream=None):
        self.out, self.name, self.parent = Path(out), name, parent
        self.quiet, self.continuation, self.stream = quiet, continuation, stream or sys.stderr
        self.window, self.settle, self.feasible = int(window), float(settle), float(feasible)
        self.objectives: dict[int, float] = {}
        self.executor: ForkExecutor | None = None
        self.future: cf.Future | None = None
        self.iteration: int | None = None

    def __call__(self, it: int, obj: float, inf_pr: float, inf_du: float, iterate) -> None:
        if self.future is not None:
            return
        self.objectives[it] = obj
        back = self.objectives.get(it - self.window)
        if back is None or inf_pr > self.feasible or (back - obj) > self.settle * abs(obj):
            return
        res = iterate()
        res.message = (f"iterate {it} of {self.parent}, taken while it went on (settled: objective fell "
                       f"{(back - obj) / abs(obj):.2%} in {self.window} iterations, inf_pr {inf_pr:.1e}); "
                       f"{self.name} started from it")
        res.save(self.out / self.parent / EARLY_FOLDER)
        self.iteration = it
        print(f"[paper] {self.name}: starting from {self.parent}'s iterate {it} (objective {obj:.6g}, "
              f"inf_pr {inf_pr:.1e}) while {self.parent} goes on", file=self.stream, flush=True)
        self.executor = ForkExecutor(max_workers=2)
        self.future = self.executor.submit(_task_child, str(self.out), self.name,
                                           f"{self.parent}/{EARLY_FOLDER}", self.quiet, self.continuation)

    def stop(self) -> None:
        """Interrupt the started solve (it saves its iterate) and wait for it."""
        if self.executor is None:
            return
        try:
            while self.future is not None and not self.future.done():
                self.executor.send_signal(signal.SIGINT)
                try:
                    self.future.result(timeout=1.0)
                except (cf.TimeoutError, KeyboardInterrupt):
                    continue
                except Exception:
                    break
        finally:
            self.executor.shutdown(wait=True, cancel_futures=True)


def _row(res: Result) -> dict:
    """What the pipeline keeps of a task's solve (and what a forked solve sends back)."""
    return {"status": res.status, "success": res.success, "message": res.message,
            "iterations": res.iterations, "wall_time": res.wall_time}


def stages(selected: list[str]) -> list[list[tuple[str, str | None]]]:
    """The :data:`PIPELINE` tasks in ``selected``, grouped into stages: consecutive tasks with the
    same parent form one stage (solved at once by :func:`run_paper` on two or more CPUs)."""
    out: list[list[tuple[str, str | None]]] = []
    for name, parent in PIPELINE:
        if name not in selected:
            continue
        if out and parent is not None and out[-1][0][1] == parent:
            out[-1].append((name, parent))
        else:
            out.append([(name, parent)])
    return out


def _task_child(out: str, name: str, parent: str, quiet: bool, continuation: bool) -> dict:
    """Forked worker of :func:`solve_together`: one task, its result saved by itself."""
    # Ctrl-C is handled by the IPOPT solve (it stops and saves the iterate); outside the solve
    # (loading, saving) it is ignored, so a second signal cannot break a result being written
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return _row(_solve_task(Path(out), name, parent, quiet, continuation, 1, sys.stderr))


def solve_together(out: Path, jobs: list[tuple[str, str]], quiet: bool = False, continuation: bool = True,
                   background: list[tuple] = (), running: dict[str, cf.Future] | None = None,
                   executor: ForkExecutor | None = None) -> dict[str, dict]:
    """Solve the pipeline tasks ``jobs`` (``(name, parent)`` pairs, independent of each other)
    at once, each in its own forked process (:class:`~ocpkit.forking.ForkExecutor`).

    Returns ``{name: {"status", "success", "message", "iterations", "wall_time"}}``.  On Ctrl-C
    every solve stops after its current iteration and saves its iterate (status ``-100``), as a
    solve in the caller's process would; then KeyboardInterrupt is raised.

    ``background``: ``(key, fn, *args)`` calls run, in forked processes too, once a solve has
    left a core free (e.g. the report of tasks already done); their results are returned under
    ``"background"`` as ``{key: result}`` (a call that fails is left out).  If a solve raises,
    the others are stopped (they save their iterates) and the exception is raised.

    ``running`` (``{name: future}``) are solves already started in ``executor`` (an
    :class:`EarlyStart`'s); ``jobs`` are then submitted to the same executor and all are waited
    for together.
    """
    running = dict(running or {})
    ex = executor if executor is not None else ForkExecutor(max_workers=len(jobs) + len(running))
    done: dict[str, dict] = {}
    interrupted = False
    failed: BaseException | None = None
    bg: dict = {}
    try:
        futs = {ex.submit(_task_child, str(out), n, p, quiet, continuation): n for n, p in jobs}
        futs.update({f: n for n, f in running.items()})
        bg = {job[0]: ex.submit(*job[1:]) for job in background}     # queued behind the solves
        pending = set(futs)
        while pending:
            stopping = interrupted or failed is not None
            try:
                finished, pending = cf.wait(pending, timeout=1.0 if stopping else None,
                                            return_when=cf.FIRST_COMPLETED)
            except KeyboardInterrupt:
                # the terminal's Ctrl-C reaches the whole process group; a signal sent to this
                # process alone is passed on
                interrupted = True
                finished = set()
            for f in finished:
                try:
                    done[futs[f]] = f.result()
                except BaseException as exc:      # stop the others; they save their iterates
                    failed = failed or exc
            if (interrupted or failed is not None) and pending:
                # repeated every second until each solve has seen one: a child still loading
                # its task ignores SIGINT (see _task_child)
                ex.send_signal(signal.SIGINT)
        if failed is not None:
            raise failed
        if interrupted:
            for f in bg.values():
                f.cancel()
        extra = {}
        for key, f in bg.items():
            try:
                extra[key] = f.result()
            except (Exception, cf.CancelledError):
                pass
    finally:
        ex.shutdown(wait=True, cancel_futures=interrupted or failed is not None)
    if interrupted or any(r["status"] == -100 for r in done.values()):
        raise KeyboardInterrupt
    if bg:
        done["background"] = extra
    return done


def run_paper(out: Path, starts: int = 50, seed: int = 0, resume: bool = False, quiet: bool = False,
              tasks: list[str] | None = None, stream=None, continuation: bool = True,
              early_start: bool = True) -> int:
    """Run the pipeline; returns the number of tasks that did not converge.

    Consecutive tasks with the same parent (curved running, with and without the clearance)
    are solved at once in forked processes when there are two or more CPUs.  With
    ``early_start`` (and two or more CPUs), the task of :data:`EARLY` starts from its parent's
    settled iterate while the parent is still being solved (:class:`EarlyStart`); only for a
    fresh parent solve (not one continued with ``--resume``).  Raises KeyboardInterrupt after
    saving the current iterates when a solve was interrupted.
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
    cpus = os.cpu_count() or 1
    reported: dict = {}     # report parts of finished tasks, made on a core a solve left free
    early: EarlyStart | None = None
    for stage in stages(selected):
        todo = []
        running = {}    # tasks of this stage an EarlyStart has already started
        for name, parent in stage:
            if early is not None and early.future is not None and name == early.name:
                running[name] = early.future
                continue
            folder = out / name
            prev = Result.load(folder) if (folder / RESULT_JSON).exists() else None
            if prev is not None and prev.success and name != "standing":
                print(f"[paper] {name}: already converged in {folder}, skipped", file=stream)
                log["tasks"][name] = {"status": prev.status, "skipped": True}
                continue
            todo.append((name, parent))
        if not todo and not running:
            continue
        if todo and todo[0][0] == "standing":
            print("[paper] standing …", file=stream, flush=True)
            summary = multistart("standing", starts, out / "standing", seed=seed, quiet=quiet, stream=stream)
            log["tasks"]["standing"] = {"converged": summary["converged"], "starts": starts,
                                        "on_toes": summary["on_toes"], "wall_time": summary["wall_time"]}
            if summary["best"] is None:
                failures += 1
                print(f"[paper] standing: none of {starts} starts converged", file=stream)
                break
            continue
        try:
            for name, parent in todo:     # fail before forking, not in a child beside a running solve
                if not (out / parent / RESULT_JSON).exists():
                    raise OcpkitError(f"{name}: needs the result of {parent} in {out / parent}")
            if running:
                from .report import process_task     # (an ImportError here must not orphan the solve)
        except BaseException:
            if running:
                early.stop()          # an early-started solve not yet handed to solve_together
            raise
        if running or (len(todo) > 1 and cpus > 1):
            names = [n for n, _ in stage if n in running or n in dict(todo)]
            print(f"[paper] {' and '.join(names)} at once"
                  + (f" ({', '.join(running)} already started)" if running else "") + " …", file=stream, flush=True)
            from .report import process_task
            # report parts of the tasks finished before this stage (nothing later changes them)
            ready = [n for n, _ in PIPELINE if (out / n / RESULT_JSON).exists() and n not in names]
            try:
                rows = solve_together(out, todo, quiet=quiet, continuation=continuation,
                                      background=[(n, process_task, out, n, {}) for n in ready],
                                      running=running, executor=early.executor if running else None)
                reported.update(rows.pop("background", {}))
            except KeyboardInterrupt:
                print(f"[paper] interrupted; iterates saved in "
                      + ", ".join(str(out / n) for n in names) + "; rerun with --resume", file=stream)
                raise
            todo = [(n, p) for n, p in stage if n in names]
        else:
            rows = {}
            for name, parent in todo:
                print(f"[paper] {name} …", file=stream, flush=True)
                if (early_start and cpus > 1 and name == EARLY[1] and EARLY[0] in selected
                        and not (out / name / RESULT_JSON).exists() and not (out / EARLY[0] / RESULT_JSON).exists()):
                    early = EarlyStart(out, EARLY[0], name, quiet=quiet, continuation=continuation, stream=stream,
                                       **EARLY_CRITERION)
                try:
                    res = _solve_task(out, name, parent, quiet, continuation, cpus, stream,
                                      watch=early if name == EARLY[1] else None)
                except BaseException:
                    if early is not None:
                        early.stop()
                    raise
                rows[name] = _row(res)
                if res.status == -100:
                    saved = [out / name] + ([out / early.name] if early is not None and early.future else [])
                    if early is not None:
                        early.stop()
                    print(f"[paper] interrupted; iterate saved in {', '.join(map(str, saved))}; "
                          "rerun with --resume", file=stream)
                    raise KeyboardInterrupt   # the CLI exits 130, as for an interrupted `ocpkit solve`
        for name, _ in todo:
            r = rows[name]
            log["tasks"][name] = {"status": r["status"], "iterations": r["iterations"], "wall_time": r["wall_time"]}
            print(f"[paper] {name}: {r['message']} ({r['iterations']} iterations, {r['wall_time']:.1f} s)",
                  file=stream)
            if not r["success"]:
                failures += 1
                print(f"[paper] {name} did not converge; its best iterate is in {out / name}", file=stream)
    task_name, parent = RESTART
    if task_name in selected and parent in selected and not failures:
        first, other = Result.load(out / task_name), Result.load(out / parent)
        if "solves" in first.extra:
            log["tasks"][task_name + " restart"] = {"skipped": True}
        elif other.objective < first.objective:
            log["tasks"][task_name + " restart"] = restart_from(out, task_name, parent, quiet=quiet, stream=stream)
        else:
            print(f"[paper] {task_name}: objective {first.objective:.6g} ≤ {parent}'s {other.objective:.6g}; "
                  "no restart", file=stream)
    log["wall_time"] = time.perf_counter() - t0
    (marker).write_text(json.dumps(log, indent=1) + "\n")
    try:
        from .report import write_report
        write_report(out, done=reported)
    except ImportError:
        pass
    return failures
