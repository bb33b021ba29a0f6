"""One solve of a task: its start, its continuation stages, IPOPT, the figures of its result.

:func:`solve_task` does everything but writing: it returns the result and the coarse-stage
results to checkpoint, in memory (the node's :class:`~ocpkit.engine.graph.Outcome`); the
scheduler's store writes them.  Its steps are those of :class:`Staged`, which a task graph runs
one coarse stage per node instead (:mod:`ocpkit.engine.stages`).
"""

from __future__ import annotations

import concurrent.futures as cf
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import OcpkitError
from ..guess import as_trajectories
from ..resultparts import Stage, StageStart, TermAgreement, Tracking
from ..results import Result, ensure_writable_dir
from ..snapshots import OPTION as SNAPSHOT_OPTION
from ..snapshots import Snapshots
from ..solver import Progress, solve
from ..start import Start, task_start
from ..task import Task, build_task, task_spec

#: A coarse-stage iterate with at most this constraint violation counts as usable when the
#: coarse stage is multi-started (it only starts the next stage).
COARSE_FEASIBLE = 1e-2


def _plain_progress(label: str, quiet: bool, log=None, stream=None):
    if not quiet:
        return Progress(label=label, stream=stream)
    return Progress(label=label, path=log) if log is not None else None


def solve_task(
    task: Task,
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
    log=None,
    watch=None,
    out=None,
    stream=None,
    progress=None,
) -> tuple[Result, dict[str, Result]]:
    """Solve ``task`` (see :func:`ocpkit.run.run_task` for the arguments); returns the result
    and ``{folder relative to the task's: Result}`` of its coarse stages, nothing written.

    An interrupted coarse stage ends the solve: its iterate is the result (saved in the task's
    own folder, so that a rerun continues from it).  (In a task graph each coarse stage is a
    node of its own instead, :mod:`ocpkit.engine.stages`; both run the steps of :class:`Staged`.)
    """
    st = Staged.begin(
        task, guess, options, seed, solve_missing, continuation, guesses, out, quiet, log, stream, progress
    )
    writes: dict[str, Result] = {}
    for si in range(len(st.coarse)):
        sub, sopts = st.stage_task(si)
        tried: list[Result] = []
        if si == 0 and len(st.starts_z) > 1 and workers > 1 and stop is None:
            tried, stage_wall = _parallel_starts(sub, sopts, st.starts_z, workers, quiet, stream)
        else:
            for k, zk in enumerate(st.starts_z if si == 0 else [st.z0]):
                several = len(st.starts_z) > 1 and si == 0
                r = st.solve_start(sub, sopts, zk, k if several else None, stop=stop, handle_sigint=handle_sigint)
                if r.interrupted:
                    writes["."] = r
                    return r, writes
                tried.append(r)
            stage_wall = sum(t.wall_time for t in tried)
        best = st.pick(si, sub, tried, stage_wall)
        if len(tried) > 1:
            for k, rk in enumerate(tried):
                writes[f"continuation/{st.coarse[si]}/start_{k}"] = rk
        writes[f"continuation/{st.coarse[si]}"] = best
    res = st.finish(watch=watch, stop=stop, handle_sigint=handle_sigint)
    writes["."] = res
    return res, writes


@dataclass
class Staged:
    """A solve of a task through its coarse stages (``[continuation] nodes``), step by step:
    :meth:`begin` (the task's NLP and its starts), per stage :meth:`stage_task`,
    :meth:`solve_start` for each of its starts and :meth:`pick` (the best start continues),
    then :meth:`finish` (the task's own mesh).  :func:`solve_task` runs the steps in one call;
    a task graph runs each stage as a node (:mod:`ocpkit.engine.stages`), this object passed
    from one to the next in memory.  ``z0`` is what starts the next stage (the chosen result of
    the last one); ``stages``/``totals`` what the final result records of them."""

    task: Task
    nlp: Any
    opts: dict
    options: dict
    coarse: list
    several: list
    starts_z: list
    snap: Any = None
    z0: Any = None
    quiet: bool = True
    log: Any = None
    stream: Any = None
    view: Any = None  # the live view's callback maker (label -> callback), or None
    stages: list = field(default_factory=list)
    totals: dict = field(default_factory=lambda: {"wall": 0.0, "cpu": 0.0, "iterations": 0, "callback": 0.0})
    origin: dict = field(default_factory=dict)

    @classmethod
    def begin(
        cls, task, guess=None, options=None, seed=None, solve_missing=None, continuation=True, guesses=None,
        out=None, quiet=True, log=None, stream=None, progress=None, starts: bool = True,
    ) -> "Staged":  # fmt: skip
        """The task's NLP, its starts (``starts=False``: none, the stages are resumed from their
        checkpoints) and its iterate snapshots."""
        assert task.problem is not None, "solve_task needs a built task (load_task / build_task)"
        coarse = [int(n) for n in task.spec.get("continuation", {}).get("nodes", [])] if continuation else []
        if guesses and guess is None:
            guess = guesses[0]
        several = list(guesses) if guesses and len(guesses) > 1 and coarse else [guess]
        nlp = task.transcription.assemble(task.problem)  # the task's one NLP: guesses, final solve, metrics
        starts_z = (
            [task_start(task, nlp, g, seed=seed, solve_missing=solve_missing, out=out)[0] for g in several]
            if starts
            else []
        )
        opts = dict(task.solver_options)
        opts.update(options or {})
        if out is not None:  # its folder exists while it is solved (its iterate snapshots go there)
            ensure_writable_dir(Path(out))
        snap = _snapshots(task, opts, out) if out is not None else None  # the iterate, every N iterations
        if coarse:  # an NLP vector of the fine mesh → named trajectories
            starts_z = [as_trajectories(nlp.layout, z) if isinstance(z, np.ndarray) else z for z in starts_z]
        st = cls(task, nlp, opts, dict(options or {}), coarse, several, starts_z, snap, quiet=quiet, log=log)
        st.stream, st.view = stream, progress
        st.z0 = starts_z[0] if starts_z else None
        return st

    def progress(self, label: str):
        if self.view is not None:
            return self.view(label) if not self.quiet else None
        return _plain_progress(label, self.quiet, self.log, self.stream)

    def stage_task(self, si: int) -> tuple[Task, dict]:
        """Coarse stage ``si``'s task (the task on its mesh) and IPOPT options."""
        task, n = self.task, self.coarse[si]
        assert task.problem is not None
        if n >= task.problem.n_nodes:
            raise OcpkitError(f"{task.source}: continuation nodes {n} ≥ task nodes {task.problem.n_nodes}")
        spec = dict(task.spec)
        spec["nodes"] = n
        sub = Task(name=f"{task.name}@{n}", spec=spec, source=task.source)
        build_task(sub, model=task.problem.model)
        assert sub.problem is not None
        sopts = dict(task.solver_options)
        sopts.update(task.spec.get("continuation", {}).get("options", {}))
        sopts.update(self.options)  # explicit options (e.g. --max-iter) win everywhere
        sopts.pop(SNAPSHOT_OPTION, None)
        if self.snap is not None:
            self.snap.stage = f"{n} nodes"
        return sub, sopts

    def solve_start(self, sub: Task, sopts: dict, zk, k: int | None = None, stop=None, handle_sigint=True) -> Result:
        """One solve of a coarse stage from ``zk`` (``k``: its index among the stage's distinct
        starts, None for the stage's one start); an interrupted one has its task spec."""
        n = sub.spec["nodes"]
        what = f"{n} nodes" if k is None else f"{n} nodes, start {k}"
        assert sub.problem is not None
        r = solve(
            sub.problem,
            sub.transcription,
            sopts,
            guess=zk,
            progress=self.progress(f"[{self.task.name} @ {what}] "),
            task=sub.name,
            stop=stop,
            handle_sigint=handle_sigint,
            snapshot=self.snap,
        )
        if r.interrupted:
            r.task_spec = task_spec(sub)
        return r

    def pick(self, si: int, sub: Task, tried: list[Result], stage_wall: float, callback: float | None = None) -> Result:
        """Stage ``si`` has ended with the results ``tried`` (one per start): the best continues
        (usable — converged, or feasible to :data:`COARSE_FEASIBLE` — first, then the lowest
        objective).  Returns it, with its stage's record (``stages``)."""
        n = self.coarse[si]
        for r in tried:
            r.task_spec = task_spec(sub)
        self.totals["wall"] += stage_wall
        for r in tried:
            self.totals["cpu"] += r.cpu_time
            self.totals["iterations"] += r.iterations
            self.totals["callback"] += r.callback_time
        best = min(
            range(len(tried)),
            key=lambda k: (
                not (tried[k].success or tried[k].constraint_violation <= COARSE_FEASIBLE),
                tried[k].objective,
            ),
        )
        r = tried[best]
        stage = Stage(n, r.status, sum(t.iterations for t in tried), stage_wall, sum(t.cpu_time for t in tried))
        if len(tried) > 1:
            stage.starts = [
                StageStart(k, t.status, t.objective, t.iterations, t.wall_time, getattr(self.several[k], "source", ""))
                for k, t in enumerate(tried)
            ]
            stage.chosen = best
        r.stages = [stage]  # a coarse stage's own result: its record alone
        self.stages.append(stage)
        if si == 0:
            self.origin = dict(r.provenance.start)  # where the solve started: its first stage's (chosen) start
        r.provenance.start = self.origin
        self.z0 = r
        return r

    def resumed(self, r: Result) -> None:
        """A stage that ended in an earlier run (its checkpoint ``r``): counted, and its result
        starts the next stage."""
        stage = (
            r.stages[0] if r.stages else Stage(int(np.shape(r.x)[0]), r.status, r.iterations, r.wall_time, r.cpu_time)
        )
        self.totals["wall"] += stage.wall_time
        self.totals["cpu"] += stage.cpu_time
        self.totals["iterations"] += stage.iterations
        self.totals["callback"] += r.callback_time
        self.stages.append(stage)
        if len(self.stages) == 1:
            self.origin = dict(r.provenance.start)
        self.z0 = r

    def finish(self, watch=None, stop=None, handle_sigint: bool = True) -> Result:
        """The solve on the task's own mesh from the last stage's result (or the task's start)."""
        task, nlp = self.task, self.nlp
        assert task.problem is not None
        if self.snap is not None:
            self.snap.stage = ""
        if watch is not None and hasattr(watch, "task_spec"):
            watch.task_spec = task_spec(task)  # for the iterates it saves
        start = Start.resolve(nlp, self.z0, task.name)  # the fine mesh's start, resolved once
        res = solve(
            task.problem,
            task.transcription,
            self.opts,
            guess=start,
            progress=self.progress(f"[{task.name}] "),
            task=task.name,
            stop=stop,
            handle_sigint=handle_sigint,
            watch=watch,
            nlp=nlp,
            snapshot=self.snap,
        )
        if self.stages:
            totals = self.totals
            res.provenance.start = self.origin
            res.stages = [
                *self.stages,
                Stage(task.problem.n_nodes, res.status, res.iterations, res.wall_time, res.cpu_time),
            ]
            res.iterations += totals["iterations"]
            res.wall_time += totals["wall"]
            res.cpu_time += totals["cpu"]
            res.callback_time += totals["callback"]
        add_task_metrics(task, res, nlp)
        res.task_spec = task_spec(task)
        return res


def _snapshots(task: Task, opts: dict, out) -> Snapshots | None:
    """The writer of the solve's iterate into ``out`` every ``snapshot_every`` iterations (popped
    from ``opts``: an ocpkit option, not IPOPT's; :mod:`ocpkit.snapshots`), or None when it is 0
    or absent."""
    every = opts.pop(SNAPSHOT_OPTION, 0)
    if isinstance(every, bool) or not isinstance(every, int) or every < 0:
        raise OcpkitError(
            f"{task.source or task.name}: field solver.{SNAPSHOT_OPTION} must be an integer ≥ 0; got {every!r}"
        )
    return Snapshots(Path(out), every, task_spec=task_spec(task)) if every else None


def _parallel_starts(
    sub: Task, sopts: dict, starts_z: list, workers: int, quiet: bool, stream=None
) -> tuple[list[Result], float]:
    """Solve ``sub`` from each of ``starts_z``, each in its own forked process, ``workers`` at
    once (the coarse stage's fan-out).

    Returns the Results in start order and the stage's wall time (s); each Result keeps its own
    wall and CPU time.
    """
    from ..forking import ForkExecutor

    t0 = time.perf_counter()
    ex = ForkExecutor(max_workers=min(workers, len(starts_z)))
    stream = stream or sys.stderr
    try:  # forked: the task and guesses are inherited, not pickled
        futs = {
            ex.submit(solve, sub.problem, sub.transcription, sopts, guess=zk, task=sub.name, handle_sigint=False): k
            for k, zk in enumerate(starts_z)
        }
        tried: dict[int, Result] = {}
        for f in cf.as_completed(futs):
            k = futs[f]
            tried[k] = f.result()
            if not quiet:
                r = tried[k]
                print(
                    f"[{sub.name}, start {k}] {r.message} objective {r.objective:.6g} "
                    f"({r.iterations} iterations, {r.wall_time:.1f} s)",
                    file=stream,
                    flush=True,
                )
        return [tried[k] for k in range(len(starts_z))], time.perf_counter() - t0
    except KeyboardInterrupt:
        print(
            f"[{sub.name}] interrupted during the coarse starts; nothing of this stage is saved",
            file=stream,
            flush=True,
        )
        raise
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


def add_task_metrics(task: Task, res: Result, nlp=None) -> None:
    """Tracking agreement in ``res.tracking``: per tracking term (:meth:`ocpkit.Objective.tracked`)
    the RMSE per tracked quantity (in the term's report unit) and the share of samples within
    ±1 SD of the data; ``within_1sd_all`` over all terms that know their data's SD.

    ``nlp``: the solve's NLP (its bindings are reused); assembled from the task when None.
    """
    if nlp is None:
        nlp = task.transcription.assemble(task.problem)
    agreement = {}
    inside, total = 0, 0
    for name, t in nlp.tracked(res.z).items():
        y, mu = np.asarray(t.model, float), np.asarray(t.data, float)
        rmse = np.sqrt(np.mean((y - mu) ** 2, axis=0)) * t.scale
        entry = TermAgreement(t.unit, dict(zip(t.names, rmse.tolist())))
        if t.sd is not None:
            within = np.abs(y - mu) <= np.asarray(t.sd, float)
            inside += int(within.sum())
            total += int(within.size)
            entry.within_1sd = float(within.mean())
        agreement[name] = entry
    if agreement:
        res.tracking = Tracking(agreement, inside / total if total else None)
