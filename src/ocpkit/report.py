"""``OUT/report.md`` for a folder written by ``ocpkit paper`` (or by hand, one task per subfolder).

For each task folder present (standing, straight-running, curved-running, curved-running-clear)
the report writes

* ``OUT/<task>/opensim/`` — states.sto, controls.sto, grf.mot (:mod:`ocpkit.export`);
* ``OUT/<task>/figures/`` — PNG figures (:mod:`ocpkit.figures`);
* ``OUT/<task>/metrics.json`` — numbers derived from the saved trajectories (peak vertical GRF
  per foot; for curved runs the pelvis-path radius fitted about the origin next to the
  prescribed one, read from the task file);

then ``OUT/report.json`` (the rows of the summary table) and ``OUT/report.md``.  Every number in
report.md is taken from result.json, multistart.json, paper.json, metrics.json or report.json
— nothing is recomputed while the text is formatted.  All files are written atomically.
"""
from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .linsolve import ORDERINGS
from .results import RESULT_JSON, Result, atomic_write_bytes, ensure_writable_dir

TASKS = ("standing", "straight-running", "curved-running", "curved-running-clear")
DEFAULT_DATA = "runmad/straight_running.csv"
METRICS = "metrics.json"


# ---------------------------------------------------------------------------- helpers
def _read_json(path: Path) -> dict | None:
    try:
        return json.loads(Path(path).read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def _write_json(path: Path, obj: Any) -> None:
    atomic_write_bytes(path, (json.dumps(obj, indent=1) + "\n").encode())


def task_settings(name: str) -> dict:
    """From the task file (not built): prescribed circle radius, tracking-data file, model options."""
    from .errors import OcpkitError
    from .plugins import registry
    from .task import find_task, read_task
    out = {"radius": None, "data_file": None, "model_options": {}}
    try:
        # a built-in task first: find_task() would take a same-named folder in the cwd (e.g. OUT/<task>)
        tasks = registry().entries["tasks"]
        spec = read_task(Path(tasks[name].factory) if name in tasks else find_task(name))
    except OcpkitError:
        return out
    out["model_options"] = dict(spec.get("model_options", {}))
    for c in spec.get("constraints", []):
        r = c.get("options", {}).get("radius")
        if isinstance(r, (int, float)) and not isinstance(r, bool):
            out["radius"] = float(r)
    for o in spec.get("objectives", []):
        if o.get("term") == "track-data" and o.get("options", {}).get("file"):
            out["data_file"] = o["options"]["file"]
            break
    return out


def task_metrics(result: Result, model, radius: float | None) -> dict:
    """Numbers derived from the trajectories (written to ``metrics.json``)."""
    from .export import ground_reactions
    m: dict[str, Any] = {"task": result.task, "source": "trajectories.npz", "n_nodes": result.n_nodes}
    try:
        g = ground_reactions(result, model)
        m["peak_grf_y"] = {"unit": "BW", "right": float(np.max(g["GRF_y_r"])),
                           "left": float(np.max(g["GRF_y_l"]))}
        m["peak_grf_y"]["right_minus_left"] = m["peak_grf_y"]["right"] - m["peak_grf_y"]["left"]
    except (KeyError, AttributeError):
        pass
    if radius is not None and {"pelvis_tx", "pelvis_tz"} <= set(result.state_names):
        k = slice(0, max(result.n_nodes - 1, 1))          # nodes 0 … N−1 (last = first, rotated)
        rho = np.hypot(result.state("pelvis_tx")[k], result.state("pelvis_tz")[k])
        m["radius"] = {"unit": "m", "prescribed": float(radius),
                       "fitted": float(np.mean(rho)),   # least squares, centre fixed at the origin
                       "min": float(np.min(rho)), "max": float(np.max(rho)),
                       "rms_deviation": float(np.sqrt(np.mean((rho - np.mean(rho)) ** 2)))}
        m["radius"]["fitted_minus_prescribed"] = m["radius"]["fitted"] - float(radius)
    return m


def _status(meta: dict) -> str:
    s = meta.get("status")
    ok = "converged" if meta.get("success") else "NOT converged"
    return f"{ok} (status {s}: {meta.get('message', '')})"


def _f(x, fmt: str) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "—"
    return format(x, fmt)


# ---------------------------------------------------------------------------- per task
def process_task(out: Path, name: str, models: dict, stream=None) -> dict:
    """Export, figures and metrics of one task folder; returns what the report needs."""
    from . import figures as F
    from .export import export_opensim
    from .plugins import load_model
    stream = stream or sys.stderr
    folder = out / name
    info: dict[str, Any] = {"name": name, "folder": folder, "meta": _read_json(folder / RESULT_JSON),
                            "multistart": _read_json(folder / "multistart.json"), "figures": {},
                            "opensim": {}, "errors": []}
    if info["meta"] is None:
        return info
    try:
        res = Result.load(folder)
    except Exception as e:  # unreadable trajectories: report it, keep going
        info["errors"].append(f"result: {e}")
        return info
    st = task_settings(res.task or name)
    key = (res.model, json.dumps(st["model_options"], sort_keys=True))
    try:
        if key not in models:
            models[key] = load_model(res.model, **st["model_options"])
        model = models[key]
    except Exception as e:
        info["errors"].append(f"model {res.model!r}: {e}")
        return info
    metrics = task_metrics(res, model, st["radius"])
    _write_json(folder / METRICS, metrics)
    info["metrics"] = _read_json(folder / METRICS)
    try:
        info["opensim"] = {k: p.relative_to(out) for k, p in export_opensim(res, model, folder / "opensim").items()}
    except Exception as e:
        info["errors"].append(f"OpenSim export: {type(e).__name__}: {e}")
    figs = folder / "figures"
    jobs = [("stick", lambda p: F.stick_figure(res, model, p, radius=st["radius"])),
            ("activations", lambda p: F.activations_figure(res, model, p))]
    if res.n_nodes > 1:
        jobs.insert(1, ("top", lambda p: F.top_view(res, model, p, radius=st["radius"])))
        data = st["data_file"] or DEFAULT_DATA
        jobs += [("angles", lambda p: F.angles_figure(res, model, data, p)),
                 ("grf", lambda p: F.grf_figure(res, model, data, p))]
    for fig, job in jobs:
        try:
            info["figures"][fig] = job(figs / f"{fig}.png").relative_to(out)
        except Exception as e:
            info["errors"].append(f"figure {fig}: {type(e).__name__}: {e}")
    for e in info["errors"]:
        print(f"[report] {name}: {e}", file=stream)
    return info


# ---------------------------------------------------------------------------- table 1
def summary_rows(infos: list[dict]) -> dict:
    """Rows of the CPU-time/iteration table (as in the paper's Table 1), copied from the JSONs."""
    rows = []
    total_cpu, total_it = 0.0, 0
    for inf in infos:
        meta, ms = inf["meta"], inf["multistart"]
        if inf["name"] == "standing" and ms is not None:
            n, conv = ms.get("starts"), ms.get("converged")
            rows.append({"task": "standing", "what": f"mean of {n} starts", "status": f"{conv}/{n} converged, "
                         f"{ms.get('on_toes')} on toes", "iterations": ms.get("iterations_mean"),
                         "cpu_time": ms.get("cpu_time_mean"), "source": "standing/multistart.json"})
            rows.append({"task": "standing", "what": f"sum over {n} starts", "status": "",
                         "iterations": ms.get("iterations_sum"), "cpu_time": ms.get("cpu_time_sum"),
                         "source": "standing/multistart.json"})
            total_cpu += float(ms.get("cpu_time_sum") or 0.0)
            total_it += int(ms.get("iterations_sum") or 0)
        elif meta is not None:
            rows.append({"task": inf["name"], "what": "", "status": _status(meta),
                         "iterations": meta.get("iterations"), "cpu_time": meta.get("cpu_time"),
                         "source": f"{inf['name']}/{RESULT_JSON}"})
            total_cpu += float(meta.get("cpu_time") or 0.0)
            total_it += int(meta.get("iterations") or 0)
    return {"rows": rows, "total": {"iterations": total_it, "cpu_time": total_cpu}}


# ---------------------------------------------------------------------------- markdown
def _table1(summary: dict) -> list[str]:
    lines = ["| Task | | Status | Iterations | CPU time (s) |", "|---|---|---|---:|---:|"]
    for r in summary["rows"]:
        it = r["iterations"]
        its = _f(it, "d") if isinstance(it, int) else _f(it, ".1f")
        lines.append(f"| {r['task']} | {r['what']} | {r['status']} | {its} | {_f(r['cpu_time'], '.2f')} |")
    t = summary["total"]
    lines.append(f"| **total** | | | {t['iterations']:d} | {t['cpu_time']:.2f} |")
    return lines


def _agreement(infos: list[dict]) -> list[str]:
    running = [i for i in infos if i["meta"] and i["meta"].get("extra", {}).get("agreement")]
    if not running:
        return ["No tracking terms in the results."]
    lines: list[str] = []
    names = [i["name"] for i in running]
    groups: dict[str, list[str]] = {}      # unit -> variable names (first-seen order)
    values: dict[tuple[str, str, str], float] = {}
    within: dict[tuple[str, str], float] = {}
    for inf in running:
        for term, ag in inf["meta"]["extra"]["agreement"].items():
            unit = ag.get("unit", "")
            for var, v in ag.get("rmse", {}).items():
                if var not in groups.setdefault(unit, []):
                    groups[unit].append(var)
                values[(inf["name"], unit, var)] = v
            within[(inf["name"], term)] = ag.get("within_1sd")
    fmt = {"deg": ".2f", "BW": ".3f"}
    title = {"deg": "RMSE of the tracked joint angles (deg)", "BW": "RMSE of the tracked GRF components (BW)"}
    for unit, vars_ in groups.items():
        lines += ["", f"**{title.get(unit, f'RMSE ({unit})')}**", "",
                  "| Variable | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
        for var in vars_:
            cells = [_f(values.get((n, unit, var)), fmt.get(unit, ".4g")) for n in names]
            lines.append(f"| {var} | " + " | ".join(cells) + " |")
    terms = list(dict.fromkeys(t for (_, t) in within))
    lines += ["", "**Share of tracked samples within ±1 SD of the data (%)**", "",
              "| Term | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for t in terms:
        cells = [_f(None if within.get((n, t)) is None else 100 * within[(n, t)], ".1f") for n in names]
        lines.append(f"| {t} | " + " | ".join(cells) + " |")
    cells = []
    for inf in running:
        w = inf["meta"]["extra"].get("within_1sd_all")
        cells.append(_f(None if w is None else 100 * w, ".1f"))
    lines.append("| all | " + " | ".join(cells) + " |")
    return lines


def _checks(infos: list[dict]) -> list[str]:
    rows = [i for i in infos if i.get("metrics")]
    if not rows:
        return ["No trajectories."]
    lines = ["| Task | Prescribed radius (m) | Fitted pelvis radius (m) | min–max (m) | "
             "Peak GRF_y right (BW) | Peak GRF_y left (BW) | right − left (BW) |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for inf in rows:
        m = inf["metrics"]
        r = m.get("radius") or {}
        p = m.get("peak_grf_y") or {}
        mm = f"{r['min']:.3f}–{r['max']:.3f}" if r else "—"
        lines.append(f"| {inf['name']} | {_f(r.get('prescribed'), '.3f')} | {_f(r.get('fitted'), '.3f')} | {mm} | "
                     f"{_f(p.get('right'), '.3f')} | {_f(p.get('left'), '.3f')} | {_f(p.get('right_minus_left'), '.3f')} |")
    lines += ["", "Fitted radius: mean distance of the pelvis origin (pelvis_tx, pelvis_tz) from the vertical "
              "axis through the origin over nodes 0 … N−1 (least squares with the centre fixed); derived values "
              "are stored in `<task>/metrics.json`."]
    return lines


def _mumps(meta: dict) -> str:
    """``; MUMPS 5.5.1 (system, SCOTCH ordering)`` from ``extra.linear_solver`` (timings depend
    on it: docs/benchmarks.md), or ``""`` for results written before it was recorded."""
    ls = meta.get("extra", {}).get("linear_solver")
    if not ls:
        return ""
    order = ls.get("pivot_order")
    how = f"{ORDERINGS.get(order, order)} ordering" if order is not None else "IPOPT's default ordering"
    return f"; MUMPS {ls.get('version') or '?'} ({ls.get('kind')}, {how})"


def _started_from(meta: dict) -> str:
    """``; started from straight-running's iterate 224 (objective 12.5415)`` from
    ``extra.initial_guess`` (written by :class:`ocpkit.paper.EarlyStart`), or ``""``."""
    g = meta.get("extra", {}).get("initial_guess")
    if not g:
        return ""
    return (f"; started from {g.get('task')}'s iterate {g.get('iteration')} (objective "
            f"{_f(g.get('objective'), '.6g')}, constraint violation {_f(g.get('constraint_violation'), '.2g')}), "
            "taken while that solve went on")


def render(out: Path, infos: list[dict], summary: dict, paper: dict | None) -> str:
    L = ["# ocpkit paper report", "",
         "Reproduction of the tasks of Nitschke et al. (2020); all numbers below are read from "
         "`result.json`, `multistart.json`, `metrics.json` and `report.json` in this folder.", ""]
    if paper and paper.get("wall_time") is not None:
        L += [f"Pipeline wall time: {paper['wall_time']:.1f} s (`paper.json`).", ""]
    L += ["## CPU time and iterations (cf. Table 1)", ""] + _table1(summary) + [""]
    L += ["## Status", ""]
    for inf in infos:
        meta = inf["meta"]
        if meta is None:
            if inf["multistart"] is not None:
                L.append(f"- **{inf['name']}**: no converged start (see `{inf['name']}/multistart.json`)")
            continue
        L.append(f"- **{inf['name']}**: {_status(meta)}; {meta.get('iterations')} iterations; objective "
                 f"{_f(meta.get('objective'), '.6g')}; constraint violation {_f(meta.get('constraint_violation'), '.3g')}"
                 + _mumps(meta) + _started_from(meta))
        for e in inf["errors"]:
            L.append(f"  - report problem: {e}")
    L += ["", "## Agreement with the tracking data", ""] + _agreement(infos)
    L += ["", "## Curved running: radius and left/right vertical GRF", ""] + _checks(infos)
    L += ["", "## Files and figures", ""]
    for inf in infos:
        if inf["meta"] is None:
            continue
        L += [f"### {inf['name']}", ""]
        if inf["opensim"]:
            L.append("OpenSim: " + ", ".join(f"[{p.name}]({p.as_posix()})" for p in inf["opensim"].values()))
            L.append("")
        for fig, p in inf["figures"].items():
            L += [f"![{inf['name']} {fig}]({p.as_posix()})", ""]
    return "\n".join(L).rstrip() + "\n"


def write_report(out: Path, tasks: tuple[str, ...] = TASKS, stream=None, done: dict | None = None) -> Path:
    """Write the per-task exports, figures and metrics and ``OUT/report.md``; returns its path.

    ``done``: ``{task: info}`` from :func:`process_task` calls already made for these results
    (``ocpkit paper`` makes them while later tasks are solved); those tasks are not redone.
    """
    done = done or {}
    from .errors import OcpkitError
    if not Path(out).is_dir():
        raise OcpkitError(f"report: results folder {out} does not exist")
    out = ensure_writable_dir(Path(out))
    models: dict = {}
    names = [n for n in tasks if (out / n / RESULT_JSON).exists() or (out / n / "multistart.json").exists()]
    for n in names:   # an unreadable or mismatched result is an error, not a silently empty row
        if (out / n / RESULT_JSON).exists() and n not in done:
            Result.load(out / n)
    todo = [n for n in names if n not in done]
    workers = min(len(todo), os.cpu_count() or 1)
    if workers > 1 and stream is None:
        # the figures of each task in their own forked process (matplotlib is single-threaded)
        from .forking import ForkExecutor
        ex = ForkExecutor(max_workers=workers)
        try:
            futs = {n: ex.submit(process_task, out, n, {}) for n in todo}
            made = {n: f.result() for n, f in futs.items()}
        finally:
            ex.shutdown(wait=True, cancel_futures=True)
    else:
        made = {n: process_task(out, n, models, stream=stream) for n in todo}
    infos = [done[n] if n in done else made[n] for n in names]
    if not infos:
        raise OcpkitError(f"report: no task results in {out} (expected {', '.join(f'{t}/{RESULT_JSON}' for t in tasks)})")
    summary = summary_rows(infos)
    _write_json(out / "report.json", summary)
    summary = _read_json(out / "report.json")
    text = render(out, infos, summary, _read_json(out / "paper.json"))
    path = out / "report.md"
    atomic_write_bytes(path, text.encode())
    return path
