"""What plugins derive from a saved result: metrics, extra files, report sections, animations.

Each function calls one result hook of :mod:`ocpkit.hookspecs` through pluggy
(:func:`ocpkit.plugins.call_hook`: pluggy's order, a raising plugin isolated):

* :func:`result_metrics` — ``ocpkit_result_metrics``, merged;
* :func:`result_files` — ``ocpkit_result_files``, every plugin's files (a failing plugin is
  reported, the others still run);
* :func:`report_sections` — ``ocpkit_report_sections``;
* :func:`animate` — ``ocpkit_animation``, the first plugin that can animate the result.

:func:`model_for` builds the model of a result from its ``task_spec`` (cached per process),
for plugins that need it.
"""

from __future__ import annotations

import json
import math
import os
import sys
import warnings
from pathlib import Path
from typing import Any

from .errors import OcpkitError, PluginError
from .plugins import call_hook
from .results import Result

_models: dict[tuple[str, str], Any] = {}
#: Every plugin's metrics of a task's result, beside it (written by the report).
METRICS = "metrics.json"


def model_for(result: Result):
    """The model of ``result``: its ``task_spec``'s model with the model options it was solved
    with (or the registered model's defaults for a result without ``task_spec``); one build per
    model and options in a process."""
    from .plugins import load_model

    spec = result.task_spec or {}
    name = spec.get("model") or result.model
    options = dict(spec.get("model_options") or {})
    key = (name, json.dumps(options, sort_keys=True))
    if key not in _models:
        _models[key] = load_model(name, **options)
    return _models[key]


def result_metrics(result: Result, problems: list[str] | None = None) -> dict[str, float | bool | None]:
    """Every plugin's metrics of ``result`` (``ocpkit_result_metrics``), merged; a metric name
    given by two plugins is a :class:`~ocpkit.errors.PluginError`.

    A plugin whose hook raises gives no metrics; the others still do.  Its failure (``"plugin:
    ocpkit_result_metrics: ExceptionType: message"``) is appended to ``problems`` when the
    caller passes a list (and reports it), otherwise issued as a warning.
    """
    out: dict[str, float | bool | None] = {}
    owner: dict[str, str] = {}
    got = call_hook("ocpkit_result_metrics", result=result, spec=result.task_spec or {})
    for plugin, e in got.failures:
        line = f"{plugin}: ocpkit_result_metrics: {type(e).__name__}: {e}"
        if problems is None:
            warnings.warn(f"metrics of {result.task or 'a result'}: {line}", stacklevel=2)
        else:
            problems.append(line)
    for plugin, metrics in got.results:
        if not metrics:
            continue
        if not isinstance(metrics, dict):
            raise PluginError(
                f"plugin {plugin}: ocpkit_result_metrics must return a dict, got {type(metrics).__name__}"
            )
        for k, v in metrics.items():
            if k in owner:
                raise PluginError(f"metric {k!r} given by both {owner[k]} and {plugin}")
            if v is not None and not isinstance(v, (bool, int, float)):
                raise PluginError(
                    f"plugin {plugin}: metric {k!r} must be a number, a bool or None; got {type(v).__name__}"
                )
            if isinstance(v, float) and not math.isfinite(v):
                v = None
            owner[k] = plugin
            out[k] = v
    return out


def result_files(result: Result, folder: Path) -> tuple[list[Path], list[str]]:
    """Every plugin's extra files for ``result`` (``ocpkit_result_files``) in ``folder``.

    Returns the files written and one problem line per plugin that raised (``"plugin:
    ExceptionType: message"``); a failing plugin does not stop the others.
    """
    got = call_hook("ocpkit_result_files", result=result, folder=Path(folder))
    problems = [f"{plugin}: {type(e).__name__}: {e}" for plugin, e in got.failures]
    return [Path(p) for _, files in got.results for p in files or []], problems


def report_sections(out: Path, results: dict[str, Result]) -> tuple[list, list[str]]:
    """Every plugin's report sections (``ocpkit_report_sections``), in pluggy's order, and one
    problem line per plugin that raised."""
    got = call_hook("ocpkit_report_sections", out=Path(out), results=results)
    problems = [f"{plugin}: {type(e).__name__}: {e}" for plugin, e in got.failures]
    return [s for _, sections in got.results for s in sections or []], problems


def animate(result_folder: str | Path, out_path: str | Path, fps: int = 20) -> Path:
    """Animate the result in ``result_folder`` into ``out_path`` with the first plugin that can
    (``ocpkit_animation``)."""
    folder, out_path = Path(result_folder), Path(out_path)
    if int(fps) < 1:
        raise OcpkitError(f"fps must be ≥ 1; got {fps}")
    if out_path.suffix.lower() not in (".gif", ".mp4"):
        raise OcpkitError(f"{out_path}: animation file must end in .gif or .mp4")
    result = Result.load(folder)
    call = call_hook("ocpkit_animation", result=result, path=out_path, fps=int(fps))
    if call.value is None:
        if call.failures:  # the plugin that could have animated it raised
            plugin, e = call.failures[0]
            if isinstance(e, OcpkitError):  # a user-facing one-line error (e.g. a missing extra)
                raise e
            raise OcpkitError(f"{folder}: animation by plugin {plugin} failed: {type(e).__name__}: {e}")
        raise OcpkitError(f"{folder}: no plugin can animate a result of model {result.model!r}")
    return Path(call.value)


def _json(path: Path) -> dict | None:
    try:
        return json.loads(Path(path).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def task_report(out: Path, name: str, res: Result | None, meta: dict | None, multistart: dict | None, stream=None):
    """What a report needs of one task's result ``res`` (read from ``out/name``): every plugin's
    metrics (``metrics``, also written as ``metrics.json`` beside the result, where the plugins'
    report sections read them) and the files plugins write for it (``files``, relative to
    ``out``); a plugin that raises is one of ``errors``, the others still count.  Safe to run in
    a forked process: the returned dict pickles."""
    from .results import atomic_write_bytes

    stream = stream or sys.stderr
    folder = Path(out) / name
    info: dict[str, Any] = {"name": name, "meta": meta, "multistart": multistart, "files": [], "errors": []}
    if meta is None or res is None:
        return info
    problems: list[str] = []  # a plugin whose hook raised: the other plugins' metrics are kept
    try:
        metrics = result_metrics(res, problems)
    except Exception as e:  # noqa: BLE001
        info["errors"].append(f"metrics: {type(e).__name__}: {e}")
        metrics = {}
    info["errors"] += [f"metrics: {p}" for p in problems]
    record = {"task": res.task, "source": "trajectories.npz", "n_nodes": res.n_nodes, "metrics": metrics}
    text = json.dumps(record, indent=1) + "\n"
    atomic_write_bytes(folder / METRICS, text.encode())
    info["metrics"] = json.loads(text)  # as metrics.json gives them
    files, problems = result_files(res, folder)
    info["files"] = [str(Path(p).resolve().relative_to(Path(out).resolve())) for p in files]
    info["errors"] += [f"files of {p}" for p in problems]
    for err in info["errors"]:
        print(f"[report] {name}: {err}", file=stream)
    return info


def same_result(res: Result | None, meta: dict | None) -> bool:
    """Whether the result in memory ``res`` is the one its folder's result.json ``meta`` holds."""
    if res is None or not isinstance(meta, dict):
        return False
    return {k: v for k, v in meta.items() if k != "run_id"} == res.as_json()


def process_result(out: Path, name: str, stream=None, result: Result | None = None) -> dict:
    """:func:`task_report` of the result in ``out/name``, its ``metrics.json`` written; an
    unreadable result is one of the returned ``errors`` (a pipeline makes these for finished
    tasks while later ones are solved).  ``result``: that result still in memory (the run's
    graph hands it over), used instead of reading the folder's trajectories when its
    ``result.json`` says the same (:func:`same_result`); the folder is read otherwise."""
    from .results import RESULT_JSON

    folder = Path(out) / name
    meta, ms = _json(folder / RESULT_JSON), _json(folder / "multistart.json")
    if isinstance(meta, dict):
        from .resultparts import upgrade

        meta = upgrade(meta)  # (a result written before the typed parts: its extra as the parts)
    res = None
    if meta is not None and same_result(result, meta):
        res = result
    elif meta is not None:
        try:
            res = Result.load(folder)
        except Exception as e:  # noqa: BLE001 - unreadable trajectories: report it, keep going
            return {"name": name, "meta": meta, "multistart": ms, "files": [], "errors": [f"result: {e}"]}
    return task_report(out, name, res, meta, ms, stream)


def task_reports(out: Path, names: list, results: dict, read: dict, done: dict, stream=None) -> list:
    """:func:`task_report` of every task in ``names`` not in ``done`` (each in its own forked
    process, one per CPU, when there are several: figures are drawn by matplotlib, which is
    single-threaded); returns the infos in ``names``' order."""
    todo = [n for n in names if n not in done]
    workers = min(len(todo), os.cpu_count() or 1)
    if workers > 1 and stream is None:
        from .forking import ForkExecutor

        ex = ForkExecutor(max_workers=workers)
        try:
            futs = {n: ex.submit(task_report, out, n, results.get(n), read[n][0], read[n][1]) for n in todo}
            made = {n: f.result() for n, f in futs.items()}
        finally:
            ex.shutdown(wait=True, cancel_futures=True)
    else:
        made = {n: task_report(out, n, results.get(n), read[n][0], read[n][1], stream=stream) for n in todo}
    return [done[n] if n in done else made[n] for n in names]
