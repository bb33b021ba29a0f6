"""One scheduler for every task graph (:mod:`ocpkit.engine.graph`).

It starts a node once the nodes it needs and comes after have ended, in graph order:

* a node placed ``here`` runs in this process, alone (a solve on its own in its stage: Ctrl-C
  stops it as a plain ``ocpkit solve``, and its ``early`` child is forked from inside its IPOPT
  callback, :class:`EarlyStart`);
* ``pool`` nodes go to the executor, at most one per CPU at a time (``cap``); the others wait
  in graph order and start as solves end — a pool.  The default executor is
  :class:`~ocpkit.forking.ForkExecutor` (one fresh forked process per node: its result does not
  depend on what ran before); a Dask executor runs the same nodes on its workers;
* background nodes (report parts) start only on a CPU that no waiting node wants.

Every outcome comes back in memory and is written by the :class:`~ocpkit.engine.store.Store`
(the one place that writes) before its dependents start.  Ctrl-C or SIGTERM (or a node that
raises) stops starting nodes, asks every running solve to stop after its current iteration
(SIGINT to its process, resent every second: a child still loading its task ignores it), waits
for their outcomes, writes them, and then raises :class:`KeyboardInterrupt` (or the error).
"""

from __future__ import annotations

import concurrent.futures as cf
import os
import signal
import sys
from dataclasses import dataclass, field
from typing import Any, Callable

from ..results import INTERRUPTED
from .context import Context, _in_child
from .graph import Graph, Node, Outcome
from .store import Store

_DIED = {
    "BrokenProcessPool",
    "BrokenExecutor",
    "WorkerDied",
    "KilledWorker",
    "CommClosedError",
    "StreamClosedError",
    "CancelledError",
    "FutureCancelledError",
}


def worker_died(e: BaseException) -> bool:
    """Whether an exception from a future means that the worker process died."""
    return isinstance(e, (cf.BrokenExecutor, cf.CancelledError)) or any(c.__name__ in _DIED for c in type(e).__mro__)


@dataclass
class _State:
    outcomes: dict = field(default_factory=dict)
    skipped: dict = field(default_factory=dict)  # name -> reason
    running: dict = field(default_factory=dict)  # future -> name
    attempts: dict = field(default_factory=dict)
    chains: dict = field(default_factory=dict)  # future -> the names of the stage chain it runs
    interrupted: bool = False
    error: BaseException | None = None


class Scheduler:
    """Run a :class:`~ocpkit.engine.graph.Graph` (module notes).

    Parameters
    ----------
    store : Store
        Writes every outcome (:class:`~ocpkit.engine.store.Store`, the one place that writes).
    graph : Graph
    executor : concurrent.futures.Executor, optional
        For ``pool`` nodes (not shut down here); default: a ForkExecutor made for the run.
    cap : int, optional
        Pool nodes at a time (default: the number of CPUs).
    stream : file, optional
        The run's lines (default stderr).
    quiet : bool
        No live progress.
    on_end : callable ``(node, outcome)``, optional
        Called after each outcome is written (a study's summary rows, the pipeline's log).
    raise_interrupted : bool
        Raise KeyboardInterrupt when a solve returned its iterate after Ctrl-C (else return its
        outcome, as ``ocpkit solve`` reports it; a Ctrl-C outside a solve always raises).
    """

    def __init__(
        self,
        store: Store,
        graph: Graph,
        executor: cf.Executor | None = None,
        cap: int | None = None,
        stream=None,
        quiet: bool = False,
        on_end: Callable[[Node, Outcome], None] | None = None,
        raise_interrupted: bool = True,
        view: Any = None,
    ) -> None:
        self.store = store
        self.graph = graph
        self.cap = max(1, cap or os.cpu_count() or 1)
        self.stream = stream or sys.stderr
        self.quiet = quiet
        self.on_end = on_end
        self.raise_interrupted = raise_interrupted
        self.view = view  # a LiveView (ocpkit.engine.view) on a terminal, else None: plain lines
        self._given = executor
        self._executor: cf.Executor | None = executor
        self.early: Any = None  # the EarlyStart of the node running here, if any
        self.st = _State()

    # ------------------------------------------------------------------ helpers
    def say(self, line: str) -> None:
        label = self.graph.label
        text = f"[{label}] {line}" if label else line
        if self.view is not None:
            self.view.say(text)
        else:
            print(text, file=self.stream, flush=True)

    def context(self, node: Node, here: bool, store) -> Context:
        return Context(
            label=self.graph.label,
            quiet=self.quiet,
            here=here,
            workers=self.cap if here else 1,
            stream=self.stream if here else None,
            out=str(store.folder(node.folder or node.name)),
            name=node.name,
            live=self.view if here else None,
            feed=None if self.view is None or not (here or self._forks()) else self.view.fd,
        )

    def _forks(self) -> bool:
        """Whether pool nodes run in processes forked from this one (they share the view's pipe)."""
        from ..forking import ForkExecutor

        return self._executor is None or isinstance(self._executor, ForkExecutor)

    def executor(self) -> cf.Executor:
        if self._executor is None:
            from ..forking import ForkExecutor

            self._executor = ForkExecutor(max_workers=self.cap)
        return self._executor

    def _finished(self, name: str) -> bool:
        return name in self.st.outcomes or name in self.st.skipped

    def _ok(self, name: str) -> bool:
        o = self.st.outcomes.get(name)
        return o is not None and o.ok

    def _state_of(self, node: Node) -> str:
        """``ready``, ``wait`` or ``skip`` (a parent it needs failed)."""
        deps = (*node.needs, *node.after)
        if not all(self._finished(d) for d in deps):
            return "wait"
        if not node.soft and not all(self._ok(d) for d in node.needs):
            return "skip"
        return "ready"

    def _inputs(self, node: Node) -> dict:
        return {d: self.st.outcomes.get(d) for d in node.needs}

    # ------------------------------------------------------------------ ending a node
    def _end(self, store: Store, node: Node, outcome: Outcome) -> None:
        self.st.outcomes[node.name] = outcome
        for line in outcome.lines:
            self.say(line)
        store.write(node.folder or node.name, outcome)  # before a dependent can start
        if self.view is not None and not node.background:
            self.view.ended(node.name, node.batch)
        if self.on_end is not None:
            self.on_end(node, outcome)

    def _skip(self, node: Node) -> None:
        bad = next(d for d in node.needs if not self._ok(d))
        why = f"{bad} did not converge" if bad in self.st.outcomes else f"{bad} was skipped"
        self.st.skipped[node.name] = why
        if not (node.background or node.quiet_skip):
            self.say(f"{node.name}: skipped, {why}")
        if self.on_end is not None:
            self.on_end(node, Outcome(row={"skipped": True, "reason": why}))

    # ------------------------------------------------------------------ running
    def run(self) -> dict[str, Outcome]:
        """Run every node, each outcome written by the store as it comes; returns ``{name:
        Outcome}`` of the nodes that ran or were done.

        Raises
        ------
        KeyboardInterrupt
            After Ctrl-C/SIGTERM or an interrupted solve, once every running node has ended and
            its iterate is written.
        Exception
            The first error of a node, after the others stopped and were written.
        """
        st = self.st
        store = self.store
        for node in self.graph:
            if node.done is not None:
                st.outcomes[node.name] = node.done
        if self.view is not None:
            self.view.start(self.graph)
        try:
            while True:
                started = self._start_ready(store)
                if not st.running:
                    if started:
                        continue
                    break
                self._wait(store)
        finally:
            if self.view is not None:
                self.view.stop()
            cancel = st.interrupted or st.error is not None
            if self._executor is not None and self._executor is not self._given:
                self._executor.shutdown(wait=True, cancel_futures=cancel)
            if self.early is not None and self.early.executor is not None:
                self.early.executor.shutdown(wait=True, cancel_futures=cancel)
        if st.error is not None:
            raise st.error
        if st.interrupted or (self.raise_interrupted and any(o.interrupted for o in st.outcomes.values())):
            raise KeyboardInterrupt
        return st.outcomes

    def _stopping(self) -> bool:
        st = self.st
        return st.interrupted or st.error is not None or any(o.interrupted for o in st.outcomes.values())

    def _start_ready(self, store) -> bool:
        """Start what may start; returns whether anything ended or started."""
        st = self.st
        if self._stopping():
            return False
        changed = False
        busy = {st.running[f] for f in st.running} | {n for names in st.chains.values() for n in names}
        waiting = []
        for node in self.graph:
            if self._finished(node.name) or node.name in busy:
                continue
            s = self._state_of(node)
            if s == "skip":
                self._skip(node)
                changed = True
            elif s == "ready":
                waiting.append(node)
        fore = [n for n in waiting if not n.background]
        for node in fore:
            if node.place != "here":  # a pool node: on the executor, one per CPU at a time
                if len(st.running) >= self.cap:
                    break
                self._submit(store, node)
                changed = True
                if self._stopping():
                    return changed
                continue
            if st.running and any(not self.graph[n].background for n in st.running.values()):
                break  # a node here runs alone: after the pool has drained
            self._run_here(store, node)
            return True
        if not fore:
            for node in waiting:
                if len(st.running) >= self.cap:
                    break
                self._submit(store, node)
                changed = True
        return changed

    def _submit(self, store, node: Node) -> None:
        st = self.st
        if node.note and node.name not in st.attempts:
            self.say(node.note)
        if node.name not in st.attempts and callable(getattr(node.job, "warm", None)):
            warm = node.job.warm
            if getattr(self, "_warmed", None) != node.batch:  # once a batch, before it forks
                warm()
                self._warmed = node.batch
        st.attempts[node.name] = st.attempts.get(node.name, 0) + 1
        if self.view is not None and not node.background:
            self.view.started(node.name)
        ctx, inputs, job = self.context(node, False, store), self._inputs(node), node.job
        chain = self._chain(node)
        if node.pin:  # the rest of its stage chain, as one call in one worker
            from .stages import ChainJob

            inputs = {d: self.st.outcomes.get(d) for n in chain for d in n.needs if d in self.st.outcomes}
            job = ChainJob(chain, {n.name: str(store.folder(n.folder or n.name)) for n in chain})
        try:
            fut = self.executor().submit(_in_child, job, inputs, ctx)
        except Exception as e:  # noqa: BLE001 - an unusable executor fails the node, loudly
            if node.retries:  # a case: its row says why
                self._end(store, node, Outcome(row={"error": f"{type(e).__name__}: {e}"}))
                return
            self._failed(node, e)
            return
        st.running[fut] = node.name
        if node.pin:
            st.chains[fut] = [n.name for n in chain]

    def _chain(self, node: Node) -> list[Node]:
        """``node`` and, when it is pinned, the nodes of its stage chain not ended yet (graph order)."""
        if not node.pin:
            return [node]
        return [n for n in self.graph if n.pin == node.pin and not self._finished(n.name)]

    def _run_here(self, store: Store, node: Node) -> None:
        from .stages import run_chain

        if node.note:
            self.say(node.note)
        chain, host = self._chain(node), _Here(self, store)
        try:
            run_chain(chain, host)
        except BaseException as e:
            self._stop_early()
            if isinstance(e, KeyboardInterrupt):
                self.st.interrupted = True
                return
            self.st.error = e

    def _here_context(self, node: Node, store) -> Context:
        from .early import EarlyStart

        ctx = self.context(node, True, store)
        # the node started early from this one's settled iterate (docs/pipelines.md, early)
        child = self.graph.early_child(node.name)
        if child is not None and self.cap > 1 and not self._finished(child.name):
            self.early = ctx.watch = EarlyStart(self, child)  # (it writes through this run's store)
        return ctx

    def adopt(self, node: Node, future: cf.Future) -> None:
        """Count ``future`` (``node``'s job, started by an :class:`EarlyStart`) as running."""
        self.st.attempts[node.name] = 1
        self.st.running[future] = node.name

    def _stop_early(self) -> None:
        if self.early is not None:
            self.early.stop_running()

    def _failed(self, node: Node, e: BaseException) -> None:
        self.st.error = self.st.error or e

    def _wait(self, store) -> None:
        st = self.st
        stopping = self._stopping()
        try:
            finished, _ = cf.wait(list(st.running), timeout=1.0 if stopping else None, return_when=cf.FIRST_COMPLETED)
        except KeyboardInterrupt:
            # the terminal's Ctrl-C reaches the whole process group; a signal sent to this
            # process alone is passed on to the running solves below
            st.interrupted = True
            finished = set()
        for f in finished:
            name = st.running.pop(f)
            node = self.graph[name]
            st.chains.pop(f, None)
            try:
                outcome = f.result()
                if node.pin:  # a stage chain: each of its outcomes, in the order they came
                    for n, o in outcome.ended:
                        self._end(store, self.graph[n], o)
                    if outcome.error is not None:
                        raise outcome.error
                    continue
            except BaseException as e:  # noqa: BLE001
                if node.background:  # a report part that failed: left out, the run goes on
                    self._end(store, node, Outcome(row={"error": f"{type(e).__name__}: {e}"}))
                    continue
                if worker_died(e) and not self._stopping() and st.attempts.get(name, 0) <= node.retries:
                    self.say(f"{name}: worker died; retrying")
                    self._submit(store, node)
                    continue
                if worker_died(e) or isinstance(e, cf.CancelledError):
                    outcome = Outcome(row={"error": f"worker died ({type(e).__name__})", "attempts": st.attempts[name]})
                    if node.retries or node.soft or isinstance(e, cf.CancelledError):
                        self._end(store, node, outcome)
                        continue
                elif node.retries and isinstance(e, Exception):  # a case's own error: its row, not retried
                    first = str(e).splitlines()[0] if str(e) else ""
                    self._end(store, node, Outcome(row={"error": f"{type(e).__name__}: {first}"}))
                    continue
                self._failed(node, e)
                continue
            self._end(store, node, outcome)
        if self._stopping() and st.running:
            self._interrupt_running()

    def _interrupt_running(self) -> None:
        """Ask the running pool nodes to stop and save (SIGINT to their processes; executors that
        cannot signal, such as Dask's, cancel what has not started); background nodes are
        cancelled."""
        st = self.st
        for f, name in list(st.running.items()):
            if self.graph[name].background:
                f.cancel()
        for ex in {self._executor, getattr(self.early, "executor", None)} - {None}:
            send = getattr(ex, "send_signal", None)
            if callable(send):
                send(signal.SIGINT)
            else:
                for f in st.running:
                    f.cancel()


class _Here:
    """The host of a stage chain run in the scheduler's process (:func:`~ocpkit.engine.stages.run_chain`)."""

    def __init__(self, sched: Scheduler, store: Store) -> None:
        self.sched, self.store = sched, store

    def context(self, node: Node) -> Context:
        return self.sched._here_context(node, self.store)

    def inputs(self, node: Node) -> dict:
        return self.sched._inputs(node)

    def end(self, node: Node, outcome: Outcome) -> None:
        if outcome.interrupted:
            self.sched._stop_early()
        self.sched._end(self.store, node, outcome)

    def stopping(self) -> bool:
        return self.sched._stopping()

    def skip(self, node: Node) -> bool:
        return self.sched._state_of(node) == "skip"

    def skip_node(self, node: Node) -> None:
        self.sched._skip(node)


def status_of(outcome: Outcome | None) -> int | None:
    """The IPOPT status of an outcome's result (:data:`~ocpkit.results.INTERRUPTED` for Ctrl-C)."""
    r = getattr(outcome, "result", None)
    return None if r is None else int(r.status)


__all__ = ["Context", "INTERRUPTED", "Scheduler", "status_of", "worker_died"]
