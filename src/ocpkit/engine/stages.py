"""Continuation stages (coarse → fine) and distinct coarse starts as nodes of a task graph.

A task with ``[continuation] nodes = [n1, n2, …]`` is a *stage chain* of nodes: one per coarse
stage, ``<task>/continuation/<n>`` (its folder), then the task's own node on its own mesh.
When the task starts from a multi-start batch with ``distinct = k`` (or ``[continuation]
starts = k``), the first stage is a fan-out of ``k`` start nodes ``…/continuation/<n1>/start_K``
(the batch's distinct solutions, best first) whose fan-in — the stage's node — picks the best
(converged, or feasible to :data:`~ocpkit.engine.solve.COARSE_FEASIBLE`, first; then the lowest
objective).

Each stage's result is passed to the next in memory; the store writes it when its node ends
(the checkpoint: a converged stage is not solved again on ``--resume``, an unfinished one
continues from its saved iterate).

Placement.  The nodes of a chain share one ``pin`` and run one after another in one process —
the process the task's own solve runs in: the scheduler's process for a task alone in its
pipeline stage, one forked worker for a task of a pool.  The chain builds the task's NLP once
and passes it (and each stage's built task) from node to node, and the solves run in the same
process in the same order as when the task solved its stages inside one node: IPOPT's L-BFGS
path depends on the heap of the process it runs in (:mod:`ocpkit.forking`), so moving a stage
to another process, or reordering what the process does, would change its result.  The
distinct starts of a chain run here are forked from that process once the stage's task is
built, one per CPU (in a pool worker they run one after another, as before).
"""

from __future__ import annotations

import concurrent.futures as cf
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from ..results import Result
from .graph import Node, Outcome


def _view(ctx):
    return ctx.progress if (ctx.live is not None or ctx.feed is not None) else None


def distinct_count(pt, spec: dict) -> int:
    """How many distinct starts of a multi-start parent pipeline task ``pt``'s first coarse stage
    takes (its ``distinct``, else its task's ``[continuation] starts``, else 1)."""
    return pt.distinct if pt.distinct is not None else int(spec.get("continuation", {}).get("starts", 1))


def chain_state(owner, inputs: dict, ctx, stages: tuple, upto: int):
    """The chain's :class:`~ocpkit.engine.solve.Staged` (built by the first of its nodes that
    runs, then shared in memory through ``ctx.chain``); when its earlier stages ended in an
    earlier run (``--resume``) it is rebuilt and takes their checkpointed results."""
    chain = ctx.chain if ctx.chain is not None else {}
    st = chain.get("staged")
    if st is None:
        st = owner.begin(inputs, ctx, starts=upto == 0)
        for name in stages[:upto]:
            st.resumed(inputs[name].result)
        chain["staged"] = st
    st.view, st.stream = _view(ctx), ctx.stream
    st.quiet = ctx.quiet or (ctx.fan and st.view is None)  # forked starts side by side: no plain lines
    return st


@dataclass
class StageStartJob:
    """One distinct start of a chain's first coarse stage (a node of its fan-out)."""

    owner: Any  # the task's job (TaskJob, SolveJob): what the task is and where it starts
    k: int
    stages: tuple  # the chain's stage nodes

    def prepare(self, inputs: dict, ctx) -> tuple:
        """The chain's state and the first stage's task and options, built once (before the
        fan-out forks: every start inherits them)."""
        st = chain_state(self.owner, inputs, ctx, self.stages, 0)
        chain = ctx.chain if ctx.chain is not None else {}
        if "stage0" not in chain:
            chain["stage0"] = st.stage_task(0)
        return st, chain["stage0"]

    def __call__(self, inputs: dict, ctx) -> Outcome:
        st, (sub, sopts) = self.prepare(inputs, ctx)
        if len(st.starts_z) < 2 or self.k >= len(st.starts_z):  # fewer distinct solutions than starts
            return Outcome(None, True, {"unused": True})
        from ..task import task_spec

        r = st.solve_start(sub, sopts, st.starts_z[self.k], self.k, handle_sigint=not ctx.fan)
        r.task_spec = task_spec(sub)  # (written when the start ends, before the fan-in)
        return Outcome(r, not r.interrupted, {"status": r.status}, {".": r})


@dataclass
class StageJob:
    """Coarse stage ``index`` of a chain: its one start solved, or the fan-in of its distinct
    starts (``starts``: their nodes); ``prev``: its own unfinished checkpoint (continued)."""

    owner: Any
    index: int
    stages: tuple
    starts: tuple = ()
    prev: Result | None = None

    def __call__(self, inputs: dict, ctx) -> Outcome:
        st = chain_state(self.owner, inputs, ctx, self.stages, self.index)
        chain = ctx.chain if ctx.chain is not None else {}
        if self.index == 0 and "stage0" in chain:
            sub, sopts = chain["stage0"]
        else:
            sub, sopts = st.stage_task(self.index)
        got = [inputs[s] for s in self.starts if inputs.get(s) is not None and inputs[s].result is not None]
        tried = [o.result for o in got]
        writes: dict = {}
        if tried:
            wall = chain.pop("fan_wall", None)
            wall = sum(t.wall_time for t in tried) if wall is None else wall
        else:
            z = self.prev if self.prev is not None else (st.starts_z[0] if self.index == 0 else st.z0)
            r = st.solve_start(sub, sopts, z, None, handle_sigint=True)
            if r.interrupted:
                return Outcome(r, False, {"status": r.status}, {".": r})
            tried, wall = [r], r.wall_time
        best = st.pick(self.index, sub, tried, wall)
        writes["."] = best
        return Outcome(best, True, {"status": best.status, "iterations": best.iterations}, writes)


def chain_nodes(
    name: str, folder: Path, owner, coarse: list, distinct: int, needs: tuple, after: tuple, store=None
) -> list[Node]:
    """The nodes of a task's stage chain before its own node ``name`` (module notes): ``coarse``
    its continuation node counts, ``distinct`` the number of distinct starts of its first
    stage (≤ 1: none), ``needs``/``after`` the task's edges.  With ``store`` (``--resume``) a
    converged stage (and every start of it) is done from its checkpoint; an unfinished stage
    continues from its saved iterate; a start that ended is not solved again."""
    stages = tuple(f"{name}/continuation/{n}" for n in coarse)
    nodes: list[Node] = []
    for si, sname in enumerate(stages):
        saved = store.load(sname) if store is not None else None
        done = saved is not None and saved.success
        starts: list[Node] = []
        if si == 0 and distinct > 1:
            for k in range(distinct):
                kname = f"{sname}/start_{k}"
                node = Node(kname, StageStartJob(owner, k, stages), needs=needs, after=after, pin=name)
                node.batch = f"{name}: {distinct} coarse starts"
                prev = store.load(kname) if store is not None else None
                if done:
                    node.done = Outcome(prev, True, {"status": getattr(prev, "status", None)})
                elif prev is not None and not prev.interrupted:
                    node.done = Outcome(prev, True, {"status": prev.status})
                starts.append(node)
        job = StageJob(owner, si, stages, tuple(n.name for n in starts), None if done else saved)
        node = Node(sname, job, needs=needs + stages[:si] + job.starts, after=after, pin=name)
        if done:
            assert saved is not None
            node.done = Outcome(saved, True, {"status": saved.status, "skipped": True})
            node.done.lines = [f"{sname}: already converged in {folder / 'continuation' / str(coarse[si])}, skipped"]
        nodes += [*starts, node]
    return nodes


def task_chain(pt, job, node: Node, spec: dict, nodes: list, store, out: Path) -> list[Node]:
    """The stage chain of pipeline task ``pt`` before its ``node`` (whose TaskJob is ``job``): a
    node per coarse stage, and the distinct starts of the first when ``pt`` starts from a
    multi-start batch; ``job`` and ``node`` learn their stages (``nodes``: the graph's so far)."""
    from .batch import BestOf

    coarse = [int(n) for n in spec.get("continuation", {}).get("nodes", [])]
    if not coarse:
        return []
    parent = next((n for n in nodes if n.name == pt.parent), None)
    batch = parent is not None and (isinstance(parent.job, BestOf) or hasattr(parent.done, "members"))
    k = distinct_count(pt, spec) if batch else 1
    chain = chain_nodes(pt.name, out / pt.name, job, coarse, k, node.needs, node.after, store)
    job.stages = tuple(n.name for n in chain if "/start_" not in n.name)
    node.needs = node.needs + job.stages
    node.pin = pt.name
    return chain


# ---------------------------------------------------------------------- running a chain
@dataclass
class ChainJob:
    """The rest of a stage chain, submitted to a pool worker as one call: its nodes run there
    one after another (module notes); returns a :class:`ChainResult`."""

    nodes: list
    outs: dict  # node name -> its folder
    batches: dict = field(default_factory=dict)

    def __call__(self, inputs: dict, ctx) -> "ChainResult":
        host = _ChildHost(dict(inputs), ctx, self.outs)
        try:
            run_chain(self.nodes, host)
        except Exception as e:  # noqa: BLE001 - the stages that ended are still written, then it is raised
            return ChainResult(host.ended, e)
        return ChainResult(host.ended)


@dataclass
class ChainResult:
    """What a chain run in a worker returns: ``[(name, Outcome)]`` of the nodes that ended, in
    order, and the error that stopped it, if any."""

    ended: list
    error: BaseException | None = None


class _ChildHost:
    """A chain's host in a pool worker: outcomes kept to be returned, progress into the view's
    pipe."""

    def __init__(self, inputs: dict, ctx, outs: dict) -> None:
        self.outcomes, self.ctx, self.outs = inputs, ctx, outs
        self.ended: list = []

    def context(self, node: Node):
        return replace(self.ctx, name=node.name, out=self.outs[node.name])

    def inputs(self, node: Node) -> dict:
        return {d: self.outcomes.get(d) for d in node.needs}

    def end(self, node: Node, outcome: Outcome) -> None:
        self.outcomes[node.name] = outcome
        self.ended.append((node.name, outcome))
        if self.ctx.feed is not None:
            from .view import _line

            _line(self.ctx.feed, "done", node.name)

    def stopping(self) -> bool:
        return any(o.interrupted for _, o in self.ended)

    def skip(self, node: Node) -> bool:
        return not node.soft and not all(self.outcomes.get(d) is not None and self.outcomes[d].ok for d in node.needs)


def run_chain(nodes: list[Node], host) -> None:
    """Run a chain's ``nodes`` (in graph order, those not yet ended) one after another in this
    process, sharing one ``ctx.chain``; each outcome goes to ``host.end`` as it comes.  The
    starts of a fan-out (consecutive nodes of one ``batch``) are forked from this process, one
    per CPU, when the host lets it (``workers`` > 1); they run one after another otherwise.
    Stops after an interrupted solve, or when ``host.stopping()``."""
    shared: dict = {}
    i = 0
    while i < len(nodes):
        if host.stopping():
            return
        node = nodes[i]
        group = [node]
        while node.batch and i + len(group) < len(nodes) and nodes[i + len(group)].batch == node.batch:
            group.append(nodes[i + len(group)])
        i += len(group)
        if host.skip(node):
            for n in group:
                host.skip_node(n)
            continue
        ctxs = [replace(host.context(n), chain=shared) for n in group]
        if len(group) > 1 and ctxs[0].workers > 1:
            _fan_out(group, ctxs, host, shared)
            continue
        for n, ctx in zip(group, ctxs):
            outcome = n.job(host.inputs(n), ctx)
            host.end(n, outcome)
            if outcome.interrupted or host.stopping():
                return


def _fan_out(group: list[Node], ctxs: list, host, shared: dict) -> None:
    """The starts of a fan-out, each in a process forked from this one (after the first start's
    ``prepare`` built what they share), ``workers`` at a time; each ends as it comes.  Ctrl-C
    stops them all (the starts that ended are kept) and raises KeyboardInterrupt."""
    from ..forking import ForkExecutor

    first = group[0].job
    if hasattr(first, "prepare"):
        first.prepare(host.inputs(group[0]), ctxs[0])
    t0 = time.perf_counter()
    ex = ForkExecutor(max_workers=min(ctxs[0].workers, len(group)))
    try:  # forked: the chain's state and the inputs are inherited, not pickled
        futs = {
            ex.submit(n.job, host.inputs(n), replace(c, fan=True, live=None, chain=shared)): (n, c)
            for n, c in zip(group, ctxs)
        }
        for f in cf.as_completed(futs):
            n, c = futs[f]
            o = f.result()
            if o.result is not None and not c.quiet and c.live is None and c.feed is None:
                r = o.result
                c.say(
                    f"{n.name}: {r.message} objective {r.objective:.6g} ({r.iterations} iterations, {r.wall_time:.1f} s)"
                )
            host.end(n, o)
        shared["fan_wall"] = time.perf_counter() - t0
    except KeyboardInterrupt:
        ctxs[0].say(
            f"{group[0].name.rsplit('/', 1)[0]}: interrupted during the coarse starts; the starts that ended are saved"
        )
        raise
    finally:
        ex.shutdown(wait=True, cancel_futures=True)


__all__ = [
    "ChainJob",
    "ChainResult",
    "StageJob",
    "StageStartJob",
    "chain_nodes",
    "chain_state",
    "run_chain",
    "task_chain",
]
