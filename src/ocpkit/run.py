"""Running tasks end to end: ``ocpkit solve``'s task graph, one solve, multi-start batches.

:func:`run_task` solves one built task and writes its result (the function behind studies'
cases, tests and notebooks); :func:`solve_graph` is the graph ``ocpkit solve`` runs (the task,
and the task its initial guess comes from when that one has no result yet); :func:`multistart`
runs a batch of random starts (a fan-out and its fan-in, :mod:`ocpkit.engine.batch`).
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .engine.batch import StartJob, add_multistart, distinct_results, start_row  # noqa: F401  (public here)
from .engine.graph import Graph, Node, Outcome
from .engine.scheduler import Scheduler
from .engine.solve import COARSE_FEASIBLE, add_task_metrics, solve_task  # noqa: F401  (public here)
from .engine.store import Store
from .guess import prepare_guess  # noqa: F401  (public here too)
from .results import RESULT_JSON, Result, ensure_writable_dir, locks_output
from .task import Task, load_task


@locks_output  # one run at a time writes an output folder (ocpkit.results.output_lock)
def run_task(
    task: Task,
    out: Path,
    guess=None,
    options: dict | None = None,
    quiet: bool = False,
    seed: int | None = None,
    solve_missing=None,
    stop=None,
    handle_sigint: bool = True,
    continuation: bool = True,
    guesses: list | None = None,
    workers: int = 1,
    log: Path | None = None,
    watch=None,
) -> Result:
    """Solve ``task`` and save the result into ``out`` (also when IPOPT did not converge).

    With a ``[continuation] nodes = [...]`` table in the task (and ``continuation=True``) the
    task is first solved on each coarser mesh in turn, each solution (resampled to the next node
    count) starting the next solve; the coarse results are saved in ``out/continuation/N``.
    ``[continuation] options`` are IPOPT options for the coarse stages only (e.g. a looser tol).

    ``guesses`` (several initial guesses, e.g. :func:`distinct_results` of a multi-start): the
    first coarse stage is solved from each (``out/continuation/N/start_K``) and the best of them
    continues (converged or feasible to :data:`COARSE_FEASIBLE` first, then the lowest
    objective); without coarse stages only the first guess is used.  ``workers`` > 1 solves
    these starts in that many forked processes at once (Linux; not inside daemonic workers
    such as Dask's); Ctrl-C during them stops all and raises KeyboardInterrupt, with nothing of
    that stage saved.  ``log`` (a file, with ``quiet``): the live progress lines are appended
    there instead of printed (e.g. a study case's ``progress.log``, to follow with ``tail -f``).
    ``watch``: passed to :func:`~ocpkit.solver.solve` for the final (finest) solve only.
    """
    out = ensure_writable_dir(Path(out))
    res, writes = solve_task(
        task, guess, options, quiet, seed, solve_missing, stop, handle_sigint, continuation, guesses, workers, log,
        watch, out=out,
    )  # fmt: skip
    Store(out).write(".", Outcome(writes=writes))
    return res


@dataclass
class SolveJob:
    """``ocpkit solve``'s node: a built task solved in this process (Ctrl-C saves its iterate);
    with coarse stages those are the nodes before it (``stages``, :mod:`ocpkit.engine.stages`)."""

    task: Task
    guess: Any = None
    options: dict | None = None
    continuation: bool = True
    guess_from: str | None = None  # the node whose result is the initial guess (initial_guess.task)
    stages: tuple = ()
    folder: str = ""  # its folder (its stages' nodes have folders of their own)

    def begin(self, inputs: dict, ctx, starts: bool = True):
        """The task's :class:`~ocpkit.engine.solve.Staged` for its stage chain."""
        from .engine.solve import Staged

        guess = inputs[self.guess_from].result if self.guess_from is not None else self.guess
        out = Path(self.folder or ctx.out)
        return Staged.begin(self.task, guess, self.options, out=out, quiet=ctx.quiet, stream=ctx.stream, starts=starts)

    def __call__(self, inputs: dict, ctx) -> Outcome:
        if self.stages:
            from .engine.stages import chain_state

            res = chain_state(self, inputs, ctx, self.stages, len(self.stages)).finish()
            return Outcome(res, res.success, {}, {".": res})
        guess = self.guess
        if self.guess_from is not None:  # the task's [initial_guess] task, in memory
            guess = inputs[self.guess_from].result
        live = ctx.progress if ctx.live is not None else None
        res, writes = solve_task(
            self.task, guess=guess, options=self.options, quiet=ctx.quiet, continuation=self.continuation,
            out=Path(ctx.out), stream=ctx.stream, progress=live,
        )  # fmt: skip
        return Outcome(res, res.success, {}, writes)


def solve_graph(task: Task, out: Path, guess=None, options: dict | None = None, continuation: bool = True) -> Graph:
    """The graph of ``ocpkit solve``: the task in ``out`` after its coarse stages (a node each,
    ``out/continuation/N``); when its ``[initial_guess]`` is another task's result (``type =
    "task"``) that ``out``'s parent folder does not hold yet, that task first, solved into it
    (it must converge)."""
    from .engine.stages import chain_nodes

    nodes: list[Node] = []
    needs: tuple = ()
    ref = task.guess.get("task") if task.guess.get("type") == "task" and guess is None else None
    if ref is not None:
        first = Node(ref, SolveJob(load_task(ref), continuation=continuation), place="here")
        first.note = f"{task.name}: initial guess from task {ref!r}: solving it into {out.parent / ref}"
        if (out.parent / ref / RESULT_JSON).exists():
            first = Node(ref, None, done=Outcome(Result.load(out.parent / ref), True))
        nodes.append(first)
        needs = (ref,)
    job = SolveJob(task, guess, options, continuation, ref, folder=str(out))
    coarse = [int(n) for n in task.spec.get("continuation", {}).get("nodes", [])] if continuation else []
    chain = chain_nodes(out.name, out, job, coarse, 1, needs, ()) if coarse else []
    for n in chain:
        n.place = "here"
    job.stages = tuple(n.name for n in chain)
    nodes += chain
    nodes.append(Node(out.name, job, needs=needs + job.stages, place="here", pin=out.name if chain else ""))
    return Graph("", nodes)


def solve(
    out: Path, task: Task, guess=None, options: dict | None = None, continuation: bool = True, quiet: bool = False
) -> dict[str, Outcome]:
    """``ocpkit solve``: :func:`solve_graph` run by the engine's scheduler in this process, each
    result written into its folder under ``out``'s parent; an interrupted solve's outcome is
    returned (its iterate written), not raised — under ``out``'s name also when it was a coarse
    stage's (its iterate is then in ``out/continuation/N``)."""
    from .engine.view import LiveView, wanted

    out = Path(out)
    store = Store(out.parent)
    view = LiveView() if wanted(sys.stderr, quiet) else None
    graph = solve_graph(task, out, guess, options, continuation)
    scheduler = Scheduler(store, graph, quiet=quiet, raise_interrupted=False, view=view)
    done = scheduler.run()
    stopped = [o for n, o in done.items() if n.startswith(f"{out.name}/continuation/") and o.interrupted]
    if out.name not in done and stopped:  # a coarse stage was interrupted: that is the solve's outcome
        done[out.name] = stopped[0]
    return done


# --------------------------------------------------------------------------- multi-start
def _solve_start(task_ref: str, overrides: dict | None, seed: int, out: str, quiet: bool) -> dict:
    """One random start solved into ``out`` (a top-level function: it pickles); its row."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    o = StartJob(task_ref, overrides, seed, out, ".")({}, None)
    Store(out).write(".", o)
    return o.row


def multistart(
    task_ref: str,
    n: int,
    out: Path,
    seed: int = 0,
    executor: cf.Executor | None = None,
    overrides: dict | None = None,
    quiet: bool = False,
    stream=None,
) -> dict:
    """Solve ``task_ref`` from ``n`` random initial guesses (seeds ``seed … seed+n−1``).

    Each start goes to ``out/starts/NNN``; the best converged start is copied to ``out`` and a
    summary written to ``out/multistart.json`` (``wall_time``: this call's seconds, reused
    starts included at no cost).  Finished starts (a result.json present) are not solved again,
    so an interrupted batch resumes.  A plugin's metrics hook that raises for a start loses only
    that plugin's metrics: the start is kept, its row has ``metrics_error`` and a warning names
    the start, the plugin and the exception.  One forked process per start (a reused worker's
    heap would make a start's result depend on the starts it ran before, :mod:`ocpkit.forking`).
    """
    stream = stream or sys.stderr
    out = ensure_writable_dir(Path(out))
    store = Store(out.parent)
    g = Graph("")
    saved, _ = store.checkpoints([out.name])  # starts with a result are not solved again
    add_multistart(g, out.name, task_ref, n, out.parent, seed, overrides, done=saved)

    def say(node: Node, o: Outcome) -> None:
        if quiet or "/starts/" not in node.name:
            return
        row = o.row
        flags = [k for k, v in (row.get("metrics") or {}).items() if v is True]
        i = int(node.name.rsplit("/", 1)[1])
        print(
            f"[{task_ref} start {i:3d}] status {row.get('status')} obj {row.get('objective', float('nan')):.6g} "
            f"iters {row.get('iterations')}" + (f" ({', '.join(flags)})" if flags else ""),
            file=stream,
            flush=True,
        )

    cap = max(1, min(os.cpu_count() or 1, n))
    done = Scheduler(store, g, executor=executor, cap=cap, quiet=True, on_end=say).run()
    return done[out.name].row
