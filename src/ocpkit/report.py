"""``OUT/report.md`` for a folder of task results (``ocpkit report OUT``, or a pipeline's end).

For each task folder ``OUT/<task>/`` holding a result:

* ``OUT/<task>/metrics.json`` — every plugin's metrics of the result
  (:func:`ocpkit.postprocess.result_metrics`);
* every plugin's extra files for the result (:func:`ocpkit.postprocess.result_files`, e.g.
  OpenSim files and figures);

then ``OUT/report.json`` (the rows of the summary table) and ``OUT/report.md``: the summary
table, the status of each task, the tracking agreement recorded in each result, and the
sections of every plugin (:func:`ocpkit.postprocess.report_sections`), formatted by
:mod:`ocpkit.reportmd`.  Every number in report.md is taken from result.json,
multistart.json, pipeline.json, metrics.json or report.json — nothing is recomputed while the
text is formatted, and no task file is read (a result holds its resolved task, ``task_spec``).
The report reads first (the folders, then the results), derives (the plugins), formats, and
writes last, each file atomically.
"""

from __future__ import annotations

import json
from pathlib import Path

from .hookspecs import Section as Section  # what ocpkit_report_sections returns
from .postprocess import METRICS, process_result, report_sections, same_result, task_reports
from .reportmd import MULTISTART, _started_from, render, summary_rows
from .resultparts import upgrade
from .results import RESULT_JSON, Result, atomic_write_bytes, ensure_writable_dir

__all__ = [
    "METRICS",
    "MULTISTART",
    "Section",
    "_started_from",
    "process_result",
    "render",
    "summary_rows",
    "write_report",
]


def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(Path(path).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def _read_meta(path: Path) -> dict | None:
    """A result.json's object, a result's written before the typed parts with its ``extra`` as
    the parts (:func:`ocpkit.resultparts.upgrade`)."""
    meta = _read_json(path)
    return upgrade(meta) if isinstance(meta, dict) else meta


def _task_names(out: Path, tasks) -> list[str]:
    """Task folders of ``out`` in pipeline order (``tasks``, else pipeline.json's), then the rest."""
    present = sorted(
        p.name for p in out.iterdir() if p.is_dir() and ((p / RESULT_JSON).exists() or (p / MULTISTART).exists())
    )
    order = list(tasks or [])
    if not order:
        log = _read_json(out / "pipeline.json") or {}
        order = [k for k in log.get("tasks", {})]
    first = [n for n in dict.fromkeys(order) if n in present]
    return first + [n for n in present if n not in first]


def write_report(
    out: Path, tasks=None, stream=None, done: dict | None = None, results: dict[str, Result] | None = None
) -> Path:
    """Write every task's metrics and plugin files and ``OUT/report.md``; returns its path.

    ``tasks``: the task folders in report order (default: pipeline.json's order, then the other
    folders holding a result).  ``done``: ``{task: info}`` from :func:`process_result` calls
    already made for these results (pipelines make them while later tasks are solved); those
    tasks are not redone.  ``results``: ``{task: Result}`` still in memory (a run's graph: what
    it wrote into those folders), used instead of reading the folder when the folder's
    ``result.json`` says the same (:meth:`~ocpkit.results.Result.as_json`); every other result
    is read from its folder (``ocpkit report OUT``: all).
    """
    from .errors import OcpkitError

    done = done or {}
    out = Path(out)
    if not out.is_dir():
        raise OcpkitError(f"report: results folder {out} does not exist")
    names = _task_names(out, tasks)
    if not names:
        raise OcpkitError(f"report: no task results in {out} (expected <task>/{RESULT_JSON})")
    read = {n: (_read_meta(out / n / RESULT_JSON), _read_json(out / n / MULTISTART)) for n in names}
    log = _read_json(out / "pipeline.json")
    # read: every result (an unreadable or mismatched one is an error, not a silently empty row)
    out = ensure_writable_dir(out)
    unread = {n for n, inf in done.items() if any(e.startswith("result:") for e in inf.get("errors", ()))}
    mem = results or {}
    results = {
        n: mem[n] if same_result(mem.get(n), read[n][0]) else Result.load(out / n)
        for n in names
        if (out / n / RESULT_JSON).exists() and n not in unread
    }
    # derive: each task's metrics and plugin files, then the plugins' sections
    infos = task_reports(out, names, results, read, done, stream)
    sections, problems = report_sections(out, {n: results[n] for n in names if n in results})
    # format: numbers as report.json gives them
    summary = json.loads(json.dumps(summary_rows(infos)))
    if log is not None:
        log["file"] = "pipeline.json"
    text = render(out, infos, summary, log, sections, problems)
    # write
    atomic_write_bytes(out / "report.json", (json.dumps(summary, indent=1) + "\n").encode())
    atomic_write_bytes(out / "report.md", text.encode())
    return out / "report.md"
