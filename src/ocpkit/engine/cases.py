"""Study cases as fan-out nodes of a task graph (``ocpkit study`` and a pipeline's ``sweep``).

A case is one task spec of a sweep (:class:`ocpkit.study.files.Case`), solved into its own
folder by a :class:`CaseJob`; it may start from the result of another node in memory (a
study's ``first`` task, the previous converged case of a chained study, a pipeline task's
``from`` task).  Its job is plain data: it runs in a forked process or on a Dask worker, and
returns its result and ``case.json`` for the store to write; a case whose worker dies is
submitted once more.  :class:`SweepSummary` is the fan-in of a pipeline's study stage.
"""

from __future__ import annotations

import copy
import json
import os
import signal
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..guess import spec_from_result
from .graph import Node, Outcome

CASE_JSON = "case.json"
PROGRESS_LOG = "progress.log"  #: live IPOPT progress of a case (tail -f it)


def _stop_signals() -> bool:
    """In a worker's main thread: SIGINT stops the running IPOPT solve (which saves its iterate)
    and is ignored outside it; SIGTERM does the same as SIGINT.  Returns whether installed."""
    if threading.current_thread() is not threading.main_thread():
        return False  # e.g. a Dask worker thread: the executor cancels instead
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda sig, frame: signal.raise_signal(signal.SIGINT))
    return True


def build_case(task_ref: str, spec: dict):
    """The task of a case: the base file's validation, then exactly ``spec``."""
    from ..task import build_task, load_task

    task = load_task(task_ref, overrides=spec, build=False)
    task.spec = spec
    task.name = str(spec.get("name", task.name))
    return build_task(task)


def _fmt_default(v: Any) -> str:
    from ..study.files import _fmt

    return _fmt(v)


@dataclass
class CaseJob:
    """One case: ``spec`` (the base task ``task`` with the case's values) solved into the node's
    folder, from the last converged of ``sources`` (node names; ``offsets``: the
    ``initial_guess.offset`` each was itself started with, None for an outside result whose
    offsets apply in full; ``time_scales``: the ``initial_guess.time_scale`` each was started
    with, default 1), else from its own ``[initial_guess]``; ``resumed``: continue the
    interrupted iterate saved in its folder."""

    task: str
    spec: dict
    plugins: list = field(default_factory=list)
    sources: tuple = ()
    offsets: dict = field(default_factory=dict)
    resumed: bool = False
    record: dict = field(default_factory=dict)  # case.json's other fields (study, base, values)
    seed: bool = False  # the study's first run: any result of it starts the cases (converged or not)
    time_scales: dict = field(default_factory=dict)

    def __call__(self, inputs: dict, ctx) -> Outcome:
        from ..run import run_task
        from ..study.files import require_plugins
        from ..task import load_task
        from .solve import solve_task

        os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
        require_plugins(self.plugins)
        own = _stop_signals()
        folder = Path(ctx.out)
        folder.mkdir(parents=True, exist_ok=True)  # its progress.log, while it is solved
        spec, guess = self.spec, None
        if self.resumed:  # continue the saved iterate (it already has the offsets applied)
            spec = copy.deepcopy(spec)
            spec["initial_guess"] = {"type": "result", "path": str(folder)}
        else:
            for dep in reversed(self.sources):
                o = inputs.get(dep)
                if o is not None and o.ok and o.result is not None:
                    spec = spec_from_result(
                        spec, Path(o.result.source), self.offsets.get(dep), self.time_scales.get(dep, 1.0)
                    )
                    guess = o.result  # in memory; the spec names its folder
                    break
        case = {**self.record, "spec": spec, "resumed": self.resumed}
        case_json = (json.dumps(case, indent=1, default=_fmt_default) + "\n").encode()

        def solve_missing(name: str, other: Path):
            return run_task(load_task(name), other, quiet=True, handle_sigint=own, solve_missing=solve_missing)

        task = build_case(self.task, spec)
        res, writes = solve_task(
            task, guess=guess, quiet=True, handle_sigint=own, solve_missing=solve_missing, out=folder,
            log=folder / PROGRESS_LOG,
        )  # fmt: skip
        res.source = str(folder)
        ok = res.success or (self.seed and not res.interrupted)
        return Outcome(res, ok, {"status": res.status, "success": res.success}, writes, {CASE_JSON: case_json})


def case_nodes(
    cases: list,
    task: str,
    plugins: list,
    under: str = "",
    sources: tuple = (),
    offsets: dict | None = None,
    chain: bool = False,
    after: tuple = (),
    saved: dict | None = None,
    record: dict | None = None,
    time_scales: dict | None = None,
    continue_limited: bool = False,
) -> list[Node]:
    """The nodes of a sweep's cases (``study.files.Case`` objects) under the folder ``under``:
    unchained, each from the last converged of ``sources``; chained, each also from the cases
    before it (and after them).  A case whose checkpoint (``saved``: ``{node name: Result}``)
    converged is done (``reused``); an interrupted one continues from its iterate, and so does
    one that stopped at its iteration or CPU-time limit when ``continue_limited``
    (:func:`resumable`).  ``offsets``/``time_scales``: the start each source was made with
    (:class:`CaseJob`)."""
    from ..guess import guess_time_scale

    saved = saved or {}
    offsets = dict(offsets or {})
    time_scales = dict(time_scales or {})
    nodes: list[Node] = []
    prev: tuple = ()
    for c in cases:
        name = f"{under}/{c.name}" if under else c.name
        res = saved.get(name)
        src = sources + prev if chain else sources
        rec = {**(record or {}), "values": c.values}
        job = CaseJob(
            task, c.spec, plugins, src, offsets, resumable(res, continue_limited), rec, time_scales=time_scales
        )
        node = Node(name, job, needs=src, soft=True, after=after + (prev[-1:] if chain else ()), retries=1)
        node.batch = under or "cases"
        if res is not None and res.success:
            node.done = Outcome(res, True, {"state": "reused"})
        nodes.append(node)
        if chain:
            offsets[name] = _offset(c.spec)
            time_scales[name] = guess_time_scale(c.spec)
            prev = prev + (name,)
    return nodes


def changed_fields(folder, spec: dict) -> list[str]:
    """The fields of a case's task ``spec`` (as its study gives it now) that differ from the
    specification the case in ``folder`` was solved with (its ``case.json``), the initial guess
    aside (a chained case's names its source), as dotted paths (``solver.max_iter``,
    ``bounds``); empty when they agree or the folder has no readable ``case.json``.

    A study reuses a converged case by its folder name; this tells a rerun that the study's
    file has changed under it."""
    try:
        old = json.loads((Path(folder) / CASE_JSON).read_text())["spec"]
    except (OSError, ValueError, KeyError, TypeError):
        return []
    new = json.loads(json.dumps(spec, default=_fmt_default))
    if not isinstance(old, dict):
        return []
    old, new = dict(old), dict(new)
    old.pop("initial_guess", None)
    new.pop("initial_guess", None)
    return _differences(old, new, "")


def _differences(a, b, prefix: str) -> list[str]:
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(set(a) | set(b), key=str):
            if k not in a or k not in b:
                out.append(f"{prefix}{k}")
            else:
                out += _differences(a[k], b[k], f"{prefix}{k}.")
        return out
    return [] if a == b else [prefix[:-1]]


LIMITED = (-1, -4)  # IPOPT: Maximum_Iterations_Exceeded, Maximum_CpuTime_Exceeded


def resumable(res, continue_limited: bool = False) -> bool:
    """Whether a case's saved result ``res`` (or None) is continued from its own last iterate on
    a rerun: when it was interrupted, or, with ``continue_limited``, when it stopped at its
    iteration or CPU-time limit (IPOPT status -1 or -4).  Any other unconverged case is solved
    again from its source, as in the first run."""
    if res is None:
        return False
    return bool(res.interrupted or (continue_limited and res.status in LIMITED))


def _offset(spec: dict) -> dict:
    from ..guess import guess_offset

    return guess_offset(spec)


@dataclass
class SweepSummary:
    """The fan-in of a pipeline's study stage: ``summary.csv`` of its cases (their rows read from
    the folders the store has written)."""

    study: Any  # a ocpkit.study.files.Study-like record: name, params, mode
    cases: tuple  # (node name, Case)

    def __call__(self, inputs: dict, ctx) -> Outcome:
        from ..study.summary import row_from_folder, summary_csv

        rows = []
        for name, c in self.cases:
            o = inputs.get(name)
            folder = Path(ctx.out).parent / name
            row = {"case": c.name, "values": c.values, "folder": str(folder), "attempts": 1}
            if o is not None and o.result is not None:
                row.update(row_from_folder(folder, "reused" if o.row.get("state") == "reused" else None))
            else:
                row.update(
                    {"state": "failed" if o is not None else "pending", "error": (o.row if o else {}).get("error", "")}
                )
            rows.append(row)
        ok = all(r["state"] in ("converged", "reused") for r in rows)
        best = next((inputs[n].result for n, _ in self.cases if inputs.get(n) and inputs[n].ok), None)
        return Outcome(best, ok, {"rows": rows}, files={"summary.csv": summary_csv(self.study, rows)})
