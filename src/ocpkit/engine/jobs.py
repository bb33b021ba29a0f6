"""The jobs of a pipeline's nodes: a task solved from its parent, a restart, a report part.

Every job is plain data (it pickles: a node may run in a forked process or on a Dask worker)
and returns an :class:`~ocpkit.engine.graph.Outcome`: the result in memory and what the store
is to write; it writes nothing itself.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from types import SimpleNamespace
from typing import Any

from ..errors import OcpkitError
from ..results import Result
from .batch import distinct_from_outcome
from .early import EARLY_FOLDER
from .graph import Outcome
from .pipelines import BuiltGuess, PipelineError, PipelineTask, resolve_from_params
from .stages import distinct_count


def row_of(res: Result) -> dict:
    """What the pipeline's log keeps of a task's solve."""
    return {
        "status": res.status,
        "success": res.success,
        "message": res.message,
        "iterations": res.iterations,
        "wall_time": res.wall_time,
    }


def task_values(pt: PipelineTask, source: Result | None, prev: Result | None, folder: Path) -> dict:
    """The resolved ``from_params`` of ``pt``: from its ``from`` task's result ``source``, or,
    when that is gone, the values its own saved result ``prev`` recorded
    (``provenance.from_params``)."""
    if not pt.from_params:
        return {}
    if source is not None:
        return resolve_from_params(pt, source, folder)
    if prev is not None and set(prev.provenance.from_params) == set(pt.from_params):
        return dict(prev.provenance.from_params)
    raise OcpkitError(f"{pt.name}: needs the result of {pt.parent} in {folder} (for from_params)")


def _early_origin(res: Result, parent: str) -> dict:
    return {
        "task": parent,
        "iteration": res.iterations,
        "objective": res.objective,
        "constraint_violation": res.constraint_violation,
        "folder": res.source,
    }


@dataclass
class TaskJob:
    """A pipeline task solved into its folder from its ``from`` task's result (in memory), or
    continued from its own saved iterate (``prev``, ``--resume``).

    ``exclude``: metric names ruling out a multi-start parent's start as a starting point — as
    one of the distinct starts of a coarse stage, and as the one start the task is started from
    (then the best start that is not ruled out).  ``spec``: a study case's exact task.
    """

    pt: PipelineTask
    out: str
    continuation: bool = True
    exclude: list | None = None
    prev: Result | None = None
    name: str = ""
    spec: dict | None = None
    log: str | None = None  # progress lines into this file (study cases)
    stages: tuple = ()  # its coarse-stage nodes, when they are nodes of its graph

    def _setup(self, inputs: dict, ctx) -> SimpleNamespace:
        """What the task is started from: its task (``from_params`` applied), its guess (or
        distinct guesses for its coarse stage) and where they come from; said once."""
        pt, prev = self.pt, self.prev
        name = self.name or pt.name
        out = Path(self.out)
        parent_out = inputs.get(pt.parent) if pt.parent is not None else None
        source = parent_out.result if parent_out is not None else None
        if pt.parent is not None and prev is None and source is None:
            raise OcpkitError(f"{name}: needs the result of {pt.parent} in {out / pt.parent}")
        early = source is not None and parent_out is not None and not parent_out.row and source.status == 5
        folder = out / pt.parent if pt.parent is not None else out
        if parent_out is not None and source is not None and self.exclude and hasattr(parent_out, "members"):
            allowed = distinct_from_outcome(parent_out, 1, folder, self.exclude)  # the best start not ruled out
            if not allowed:
                raise OcpkitError(
                    f"{name}: no converged start of {pt.parent} passes exclude = {list(self.exclude)} "
                    f"({folder / 'multistart.json'})"
                )
            if allowed[0].objective != source.objective:
                ctx.say(
                    f"{name}: from {allowed[0].source} (objective {allowed[0].objective:.6g}): "
                    f"{pt.parent}'s best start (objective {source.objective:.6g}) is ruled out by exclude"
                )
            source = allowed[0]
        values = task_values(pt, source, prev, folder)
        for key, v in values.items():
            ctx.say(f"{name}: {key} = {v!r} (parameter {pt.from_params[key]} of {pt.parent})")
        task = pt.load(values=values, spec=self.spec)
        guess: Any = prev if prev is not None else source
        if prev is not None:
            # continue from the saved iterate: no offsets (they were applied the first time)
            task.guess = {"type": "result", "path": str(prev.source or out / name)}
        elif source is not None and pt.from_guess is not None:
            opts = {o: v for o, v in pt.from_guess.items() if o != "type"}
            guess = BuiltGuess(pt.from_guess["type"], source, opts, where=f"{pt.source}: task {name!r}: ")
        guesses: list[Any] | None = None
        k = distinct_count(pt, task.spec)
        batch = getattr(parent_out, "members", None) is not None
        if parent_out is not None and prev is None and self.continuation and k > 1 and batch:
            found = distinct_from_outcome(parent_out, k, folder, self.exclude or ())  # the best first
            ctx.say(
                f"{name}: coarse stage from {len(found)} distinct {pt.parent} solutions: "
                + ", ".join(g.source for g in found)
            )
            guesses = list(found)
            if pt.from_guess is not None:
                opts = {o: v for o, v in pt.from_guess.items() if o != "type"}
                where = f"{pt.source}: task {name!r}: "
                guesses = [BuiltGuess(pt.from_guess["type"], g, opts, where=where) for g in found]
        return SimpleNamespace(task=task, guess=guess, guesses=guesses, values=values, source=source, early=early)

    def begin(self, inputs: dict, ctx, starts: bool = True):
        """The task's :class:`~ocpkit.engine.solve.Staged` for its stage chain (in its graph its
        coarse stages are nodes, :mod:`ocpkit.engine.stages`)."""
        from .solve import Staged

        s = self._setup(inputs, ctx)
        if ctx.chain is not None:
            ctx.chain["setup"] = s
        return Staged.begin(
            s.task, guess=s.guess if not s.guesses else None, guesses=s.guesses, quiet=ctx.quiet,
            continuation=self.continuation and self.prev is None, out=Path(self.out) / (self.name or self.pt.name),
            stream=ctx.stream, log=Path(self.log) if self.log else None, starts=starts,
        )  # fmt: skip

    def __call__(self, inputs: dict, ctx) -> Outcome:
        pt, prev = self.pt, self.prev
        name = self.name or pt.name
        out = Path(self.out)
        if self.stages:  # its coarse stages ran as the nodes before it, in this process
            from .stages import chain_state

            st = chain_state(self, inputs, ctx, self.stages, len(self.stages))
            s = (ctx.chain or {}).get("setup") or self._setup(inputs, ctx)
            res = st.finish(watch=ctx.watch, handle_sigint=True)
            writes = {".": res}
        else:
            s = self._setup(inputs, ctx)
            from .solve import solve_task

            res, writes = solve_task(
                s.task,
                guess=s.guess if not s.guesses else None,
                guesses=s.guesses,
                quiet=ctx.quiet,
                continuation=self.continuation and prev is None,
                workers=ctx.workers,
                watch=ctx.watch,
                handle_sigint=True,
                out=out / name,
                stream=ctx.stream,
                log=Path(self.log) if self.log else None,
                progress=ctx.progress if (ctx.live is not None or ctx.feed is not None) else None,
            )
        prov = res.provenance  # how the task was made from its from task
        if prev is None and s.early:
            assert s.source is not None
            prov.early = _early_origin(s.source, str(pt.parent))
        prov.from_params = dict(s.values)
        if pt.from_guess is not None:  # (a continued solve keeps what its first solve recorded)
            prov.from_guess = {**pt.from_guess, "from": pt.parent} if prev is None else prev.provenance.from_guess
        return Outcome(res, res.success, row_of(res), writes)


@dataclass
class RestartJob:
    """Solve a task again from another task's converged result (used as is) into
    ``<name>/restart``; if it converges to a lower objective (by more than 1e-6 relative) it
    replaces ``<name>``.  The kept result counts both solves (iterations, wall, CPU and callback
    time) and records both in ``provenance.solves``."""

    pt: PipelineTask
    other: str
    out: str
    only_if_lower: bool = True  # solve again only when the other result's objective is lower

    def __call__(self, inputs: dict, ctx) -> Outcome:
        pt, parent = self.pt, self.other
        name = pt.name
        first, other = inputs[name].result, inputs[parent].result
        if first.provenance.solves:
            return Outcome(first, True, {"skipped": True})
        if self.only_if_lower and not other.objective < first.objective:
            ctx.say(f"{name}: objective {first.objective:.6g} ≤ {parent}'s {other.objective:.6g}; no restart")
            return Outcome(first, True, {})
        from .solve import solve_task

        out = Path(self.out)
        values = task_values(pt, None, first, out / str(pt.parent)) if pt.from_params else {}
        task = pt.load(values=values)
        task.guess = {"type": "result", "path": str(out / parent)}
        ctx.say(f"{name}: solving again from {parent} …")
        again, writes = solve_task(task, guess=other, quiet=ctx.quiet, stream=ctx.stream, out=out / name / "restart")
        if again.interrupted:
            return Outcome(again, False, {}, {f"restart/{k}".removesuffix("/."): r for k, r in writes.items()})
        better = again.success and again.objective < first.objective - 1e-6 * abs(first.objective)  # not rounding
        kept, rest = (again, first) if better else (first, again)
        if first.provenance.from_params and not kept.provenance.from_params:
            kept.provenance.from_params = dict(first.provenance.from_params)
        kept.provenance.solves = [
            {
                "from": pt.parent if s is first else parent,
                "status": s.status,
                "iterations": s.iterations,
                "objective": s.objective,
                "wall_time": s.wall_time,
                "kept": s is kept,
            }
            for s in (first, again)
        ]
        kept.iterations += rest.iterations
        kept.wall_time += rest.wall_time
        kept.cpu_time += rest.cpu_time
        kept.callback_time += rest.callback_time
        writes = {**{f"restart/{k}".removesuffix("/."): r for k, r in writes.items()}, ".": kept}
        line = (
            f"{name}: from {parent}: {again.message} objective {again.objective:.6g} "
            f"(first {first.objective:.6g}); kept the {'restart' if better else 'first solve'}"
        )
        row = {"status": again.status, "objective": again.objective, "kept": "restart" if better else "first"}
        return Outcome(kept, True, row, writes, lines=[line])


@dataclass
class ReportPart:
    """Metrics and the plugins' files of a finished task (made on a CPU a solve left free), from
    its result in memory (the outcome of the node it needs: the task, or its restart); the
    folder's result.json only confirms it is the one written there."""

    out: str
    name: str

    def __call__(self, inputs: dict, ctx) -> Outcome:
        from ..postprocess import process_result

        given = next((o.result for o in inputs.values() if o is not None and isinstance(o.result, Result)), None)
        return Outcome(None, True, {"report": process_result(Path(self.out), self.name, result=given)})


__all__ = [
    "EARLY_FOLDER", "PipelineError", "ReportPart", "RestartJob", "TaskJob", "distinct_count", "row_of", "task_values",
]  # fmt: skip
