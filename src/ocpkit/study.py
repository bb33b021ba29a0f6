"""Parameter studies: one task solved over a sweep of its fields, in parallel or chained.

A study file (TOML)::

    base = "curved-running"            # task name, or a task file (relative to the study file)
    chain = false                      # true: each case starts from the previous case's result

    [sweep]
    mode = "grid"                      # "grid" (all combinations) | "list" (zipped, equal lengths)
    "constraints.circle.options.radius" = [2.5, 3.7, 5.0, 10.0]
    "parameters.speed.value" = [2.7, 3.0]

    [overrides]                        # optional: deep-merged into the base task first
    solver = { max_iter = 3000 }

    [initial_guess]                    # optional
    first = "straight-running"         # a result folder, or a task solved into OUT/first
    set = { "initial_guess.offset.pelvis_tz" = 0.0 }   # dotted-path changes of that task

    [output]
    folder = "results/my-study"

Swept parameters are dotted paths into the task spec (see :func:`resolve_field`); every path
must exist in the base task (after ``[overrides]``).  Each case is written to
``OUT/case_NNN_<label>=<value>…/`` (the task's ``result.json``, ``trajectories.npz`` and the
``case.json`` it was run with); ``OUT/summary.csv`` has one row per case and
``OUT/summary.png`` plots the objective, the duration and (runMaD) peak GRF, step frequency and
effort against the first swept parameter.

Unchained cases run in parallel through a :class:`concurrent.futures.Executor` (see
:func:`make_executor`); chained cases run one after the other in sweep order.  Models are
built inside the workers from the task file and plain-data overrides, so nothing unpicklable
crosses the executor.  Converged cases are not solved again when a study is rerun.  A case
whose worker process dies is retried once (alone) and otherwise recorded as ``failed``.
"""
from __future__ import annotations

import concurrent.futures as cf
import copy
import csv
import importlib
import importlib.util
import io
import itertools
import json
import math
import os
import re
import sys
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import OcpkitError, TaskError
from .forking import ForkExecutor
from .results import RESULT_JSON, Result, atomic_write_bytes, ensure_writable_dir
from .task import find_task, merge, read_task

STUDY_KEYS = {"name", "description", "base", "sweep", "chain", "initial_guess", "overrides", "output",
              "plugins"}
SUMMARY_CSV = "summary.csv"
SUMMARY_PNG = "summary.png"
CASE_JSON = "case.json"
PROGRESS_LOG = "progress.log"   #: live IPOPT progress of a case (tail -f it)
FIRST = "first"
#: Seconds to wait for a remote Dask scheduler before giving up (``dask://HOST:PORT``).
CONNECT_TIMEOUT = "5s"
_GENERIC = {"value", "lower", "upper", "initial", "weight", "options"}


# ------------------------------------------------------------------------------ dotted paths
def _entry_name(entry: Any) -> str | None:
    if isinstance(entry, dict):
        for k in ("name", "term", "type", "variable"):
            if isinstance(entry.get(k), str):
                return entry[k]
    return None


def _step(node: Any, part: str, where: str) -> tuple[Any, Any]:
    """One step into ``node``: returns (key or index, child); raises KeyError(message)."""
    if isinstance(node, dict):
        if part not in node:
            known = ", ".join(sorted(map(str, node))) or "none"
            raise KeyError(f"{where} has no field {part!r} (fields: {known})")
        return part, node[part]
    if isinstance(node, list):
        if re.fullmatch(r"-?\d+", part):
            i = int(part)
            if not -len(node) <= i < len(node):
                raise KeyError(f"{where} has {len(node)} entries; no entry {i}")
            return i % len(node), node[i]
        hits = [i for i, e in enumerate(node) if isinstance(e, dict) and e.get("name") == part]
        if not hits:   # fall back to a unique term / type / variable
            hits = [i for i, e in enumerate(node) if isinstance(e, dict)
                    and part in (e.get("term"), e.get("type"), e.get("variable"))]
        if len(hits) != 1:
            names = ", ".join(str(_entry_name(e)) for e in node)
            why = "several entries" if hits else "no entry"
            raise KeyError(f"{where}: {why} named {part!r} (entries: {names})")
        return hits[0], node[hits[0]]
    raise KeyError(f"{where} is a value, not a table or list; cannot select {part!r}")


def resolve_field(spec: dict, path: str) -> tuple[list, str]:
    """Resolve a dotted path in a task spec.

    Parts are table keys or, in lists (``objectives``, ``constraints``, ``parameters``,
    ``bounds``), an index (``constraints.0``) or an entry's ``name`` (``constraints.circle``;
    failing that, a unique ``term``/``type``/``variable``, e.g. ``objectives.effort``,
    ``bounds.pelvis_tz``).  Returns the concrete
    key path (indices as ints) and a short label for folder names and CSV columns.  Raises
    ``KeyError`` with a readable message when a part does not exist.
    """
    parts = [p for p in str(path).split(".")]
    if not parts or any(p == "" for p in parts):
        raise KeyError(f"malformed field path {path!r}")
    node: Any = spec
    keys: list = []
    names: list[str] = []
    where = "the task"
    for p in parts:
        k, child = _step(node, p, where)
        keys.append(k)
        if isinstance(k, int):
            names.append(_entry_name(child) or f"{parts[len(keys) - 2] if len(keys) > 1 else ''}{k}")
        else:
            names.append(p)
        where = f"field {'.'.join(parts[:len(keys)])!r}"
        node = child
    last = names[-1]
    if last in _GENERIC and len(names) > 1:
        label = names[-2] if last == "value" else f"{names[-2]}_{last}"
    else:
        label = last
    return keys, label


def _set(spec: dict, keys: list, value: Any) -> None:
    node = spec
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = copy.deepcopy(value)


def _fmt(v: Any) -> str:
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, float):
        return "inf" if v == math.inf else ("-inf" if v == -math.inf else f"{v:g}")
    if isinstance(v, (int, str)):
        return str(v)
    return json.dumps(v, sort_keys=True, separators=(",", ":"))


def _safe(s: str, limit: int = 40) -> str:
    s = re.sub(r"[^A-Za-z0-9._+=-]+", "-", s).strip("-")
    return s[:limit]


# ------------------------------------------------------------------------------ study files
@dataclass
class Case:
    """One case of a study: its index, folder name, swept values (label → value) and task spec."""

    index: int
    name: str
    values: dict
    spec: dict


@dataclass
class Study:
    """A parsed, validated study file (see the module docstring)."""

    path: Path
    name: str
    base: str
    base_path: Path
    base_spec: dict
    mode: str
    params: list            # [(dotted path, keys, label, values)]
    cases: list[Case]
    chain: bool = False
    first: str | None = None
    first_set: dict = field(default_factory=dict)
    plugins: list = field(default_factory=list)
    output: Path | None = None


def _relative(study_dir: Path, ref: str) -> str:
    """A task/result reference: a path relative to the study file if one exists there."""
    p = study_dir / ref
    if not Path(ref).is_absolute() and p.exists():
        return str(p)
    return ref


def load_study(study_path: str | Path) -> Study:
    """Read and validate a study file; every error names the file and the field."""
    path = Path(study_path)
    if not path.is_file():
        raise TaskError(f"study file {path} does not exist")
    try:
        with open(path, "rb") as fh:
            d = tomllib.load(fh)
    except tomllib.TOMLDecodeError as e:
        raise TaskError(f"{path}: malformed TOML: {e}") from None
    unknown = set(d) - STUDY_KEYS
    if unknown:
        raise TaskError(f"{path}: unknown field {sorted(unknown)[0]!r}")
    if not isinstance(d.get("base"), str):
        raise TaskError(f"{path}: field base missing (a task name or task file)")
    sweep = d.get("sweep")
    if not isinstance(sweep, dict):
        raise TaskError(f"{path}: table [sweep] missing")
    sweep = dict(sweep)
    mode = sweep.pop("mode", "grid")
    if mode not in ("grid", "list"):
        raise TaskError(f"{path}: field sweep.mode must be \"grid\" or \"list\"; got {mode!r}")
    chain = sweep.pop("chain", d.get("chain", False))
    if not isinstance(chain, bool):
        raise TaskError(f"{path}: field chain must be true or false; got {chain!r}")
    if not sweep:
        raise TaskError(f"{path}: [sweep] has no parameter")
    here = path.parent
    base = _relative(here, d["base"])
    base_path = find_task(base)
    spec = read_task(base_path)
    over = d.get("overrides", {})
    if not isinstance(over, dict):
        raise TaskError(f"{path}: field overrides must be a table")
    spec = merge(spec, over)
    params = []
    labels = []
    for fld, values in sweep.items():
        if not isinstance(values, list) or not values:
            raise TaskError(f"{path}: field sweep.{fld!r} must be a non-empty list of values")
        try:
            keys, label = resolve_field(spec, fld)
        except KeyError as e:
            raise TaskError(f"{path}: field sweep.{fld!r}: {e.args[0]} in base task {base_path}") from None
        params.append([fld, keys, label, list(values)])
        labels.append(label)
    reserved = {"case", "attempts", "folder", "error", *BASE_COLUMNS}
    for p in params:   # ambiguous short labels (or summary column names) → the full dotted path
        if labels.count(p[2]) > 1 or p[2] in reserved:
            p[2] = p[0]
    params = [tuple(p) for p in params]
    if mode == "list":
        n = {len(p[3]) for p in params}
        if len(n) > 1:
            lens = ", ".join(f"{p[0]}: {len(p[3])}" for p in params)
            raise TaskError(f"{path}: [sweep] mode \"list\" needs lists of equal length ({lens})")
        combos = list(zip(*[p[3] for p in params]))
    else:
        combos = list(itertools.product(*[p[3] for p in params]))
    cases = []
    for i, combo in enumerate(combos):
        cs = copy.deepcopy(spec)
        values = {}
        for (fld, keys, label, _), v in zip(params, combo):
            _set(cs, keys, v)
            values[label] = v
        shown = list(values.items()) if mode == "grid" else list(values.items())[:1]   # list: the first identifies
        tag = "_".join(_safe(f"{lab}={_fmt(v)}", 40) for lab, v in shown)
        cases.append(Case(i, _safe(f"case_{i:03d}_{tag}", 120), values, cs))
    g = d.get("initial_guess", {})
    if not isinstance(g, dict) or set(g) - {"first", "set"}:
        raise TaskError(f"{path}: field initial_guess: only 'first' and 'set' are allowed")
    first = g.get("first")
    if first is not None and not isinstance(first, str):
        raise TaskError(f"{path}: field initial_guess.first must be a result folder or a task")
    first_set = g.get("set", {})
    if not isinstance(first_set, dict):
        raise TaskError(f"{path}: field initial_guess.set must be a table of dotted paths")
    if first is not None:
        first = _relative(here, first)
    plugins = d.get("plugins", [])
    if not isinstance(plugins, list) or not all(isinstance(p, str) for p in plugins):
        raise TaskError(f"{path}: field plugins must be a list of module names or .py files")
    plugins = [_relative(here, p) if p.endswith(".py") else p for p in plugins]
    out = d.get("output", {}).get("folder") if isinstance(d.get("output"), dict) else None
    st = Study(path=path, name=str(d.get("name", path.stem)), base=base, base_path=base_path, base_spec=spec,
               mode=mode, params=params, cases=cases, chain=chain, first=first, first_set=first_set,
               plugins=plugins, output=Path(out) if out else None)
    if first is not None and not _is_result(first):
        st.first_set = dict(first_set)
        _first_spec(st)   # validate now
    elif first_set:
        raise TaskError(f"{path}: field initial_guess.set needs initial_guess.first to be a task")
    return st


def _is_result(ref: str) -> bool:
    return (Path(ref) / RESULT_JSON).is_file()


def _first_spec(st: Study) -> tuple[str, dict]:
    ref = st.first
    try:
        fp = find_task(ref)
    except OcpkitError as e:
        raise TaskError(f"{st.path}: field initial_guess.first: {e} (nor a result folder)") from None
    spec = read_task(fp)
    for fld, v in st.first_set.items():
        try:
            keys, _ = resolve_field(spec, fld)
        except KeyError as e:
            raise TaskError(f"{st.path}: field initial_guess.set.{fld!r}: {e.args[0]} in task {fp}") from None
        _set(spec, keys, v)
    return str(fp), spec


# ------------------------------------------------------------------------------ executors
class DaskExecutor(cf.Executor):
    """A Dask ``Client``'s executor that also closes the client (and its own cluster)."""

    def __init__(self, client, cluster=None):
        self.client, self.cluster = client, cluster
        self._ex = client.get_executor(pure=False)

    def submit(self, fn, /, *args, **kwargs):
        return self._ex.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        try:
            self._ex.shutdown(wait=wait and not cancel_futures)
        finally:
            self.client.close()
            if self.cluster is not None:
                self.cluster.close()


def make_executor(spec: str | None = "local", max_workers: int | None = None) -> cf.Executor:
    """An executor from a short spec.

    * ``"local"`` (or None): :class:`ocpkit.forking.ForkExecutor`, one forked process per case,
      one case per core at a time (a case's result then does not depend on the cases run before
      it in the same worker);
    * ``"dask"``: a ``dask.distributed.LocalCluster`` with 2 worker processes, 1 thread each;
    * ``"dask://HOST:PORT"``: the scheduler at that address (error after
      :data:`CONNECT_TIMEOUT` if it cannot be reached).

    Dask needs the optional dependency ``dask[distributed]`` (``pip install 'ocpkit[studies]'``).
    """
    spec = spec or "local"
    if spec == "local":
        return ForkExecutor(max_workers=max_workers or max(1, os.cpu_count() or 1))
    if spec == "dask" or spec.startswith("dask://"):
        try:
            import dask
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise OcpkitError(f"executor {spec!r} needs dask[distributed]: pip install 'ocpkit[studies]'") from None
        import logging
        if spec == "dask":
            # a worker death is reported at once (the study retries it itself)
            with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
                cluster = LocalCluster(n_workers=max_workers or 2, threads_per_worker=1, processes=True,
                                       dashboard_address=None, silence_logs=logging.ERROR)
                return DaskExecutor(Client(cluster), cluster)
        addr = spec[len("dask://"):]
        if not addr:
            raise OcpkitError("executor 'dask://' needs an address: dask://HOST:PORT")
        addr = addr if "://" in addr else f"tcp://{addr}"
        try:
            client = Client(addr, timeout=CONNECT_TIMEOUT)
        except (OSError, TimeoutError) as e:
            msg = str(e).splitlines()[0] if str(e) else type(e).__name__
            raise OcpkitError(f"cannot connect to the Dask scheduler at {addr} within {CONNECT_TIMEOUT} ({msg})") from None
        return DaskExecutor(client)
    raise OcpkitError(f"unknown executor {spec!r} (local, dask or dask://HOST:PORT)")


_DIED = {"BrokenProcessPool", "BrokenExecutor", "WorkerDied", "KilledWorker", "CommClosedError", "StreamClosedError",
         "CancelledError", "FutureCancelledError"}


def _died(e: BaseException) -> bool:
    """Whether an exception from a future means that the worker process died."""
    return isinstance(e, (cf.BrokenExecutor, cf.CancelledError)) or any(c.__name__ in _DIED for c in type(e).__mro__)


class _Pool:
    """The study's executor, and whether the study owns it (then it shuts it down)."""

    def __init__(self, executor):
        if executor is None or isinstance(executor, str):
            self.ex, self.own = make_executor(executor), True
        else:
            self.ex, self.own = executor, False

    def submit(self, fn, *args) -> cf.Future:
        return self.ex.submit(fn, *args)

    def close(self):
        if self.own:
            self.ex.shutdown(wait=True, cancel_futures=True)


# ------------------------------------------------------------------------------ workers
def _load_plugins(plugins: list[str]) -> list[str]:
    """Import and register extra plugin modules (names, or paths of .py files) once per process;
    returns the names registered now."""
    if not plugins:
        return []
    from .plugins import get_plugin_manager, register
    pm = get_plugin_manager()
    done = []
    for ref in plugins:
        name = f"study:{ref}"
        if pm.has_plugin(name):
            continue
        if ref.endswith(".py"):
            mod_name = "ocpkit_study_" + re.sub(r"\W", "_", Path(ref).stem)
            spec = importlib.util.spec_from_file_location(mod_name, ref)
            if spec is None or spec.loader is None:
                raise OcpkitError(f"plugin file {ref}: cannot be imported")
            mod = importlib.util.module_from_spec(spec)
            sys.modules[mod_name] = mod
            spec.loader.exec_module(mod)
        else:
            mod = importlib.import_module(ref)
        register(mod, name=name)
        done.append(name)
    return done


def _build(task_ref: str, spec: dict):
    """The task of a case: the base file's validation, then exactly ``spec``."""
    from .task import build_task, load_task
    task = load_task(task_ref, overrides=spec, build=False)
    task.spec = spec
    task.name = str(spec.get("name", task.name))
    return build_task(task)


def _solve_case(task_ref: str, spec: dict, folder: str, plugins: list[str]) -> dict:
    """Worker: solve one case into ``folder`` (top-level, plain arguments, so it pickles)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from .run import run_task
    from .task import load_task
    _load_plugins(plugins)

    def solve_missing(name: str, other: Path) -> Result:
        return run_task(load_task(name), other, quiet=True, handle_sigint=False, solve_missing=solve_missing)

    task = _build(task_ref, spec)
    res = run_task(task, Path(folder), quiet=True, handle_sigint=False, solve_missing=solve_missing,
                   log=Path(folder) / PROGRESS_LOG)
    return {"status": res.status, "success": res.success}


def _solve_named(task_ref: str, folder: str, plugins: list[str]) -> dict:
    """Worker: solve a task (a prerequisite initial guess) into ``folder``."""
    from .task import load_task
    _load_plugins(plugins)
    task = load_task(task_ref)
    return _solve_case(task_ref, task.spec, folder, plugins)


# ------------------------------------------------------------------------------ summary
def derived(res: Result) -> dict:
    """Figures of a result for the summary: duration (s) and every plugin's metrics
    (:func:`ocpkit.postprocess.result_metrics`; their names under :data:`METRIC_NAMES`)."""
    from .postprocess import result_metrics
    metrics = {k: v for k, v in result_metrics(res).items() if k not in BASE_COLUMNS}
    out: dict[str, Any] = {"duration": res.params.get("duration"), **metrics, METRIC_NAMES: list(metrics)}
    return out


def _row_from_folder(folder: Path, state: str | None = None) -> dict:
    r = Result.load(folder)
    row = {"state": state or ("converged" if r.success else "not-converged"), "status": r.status,
           "iterations": r.iterations, "objective": r.objective, "wall_time": r.wall_time}
    row.update(derived(r))
    for name, t in (r.terms or {}).items():     # each objective term's value (unweighted)
        if isinstance(t, dict) and isinstance(t.get("value"), (int, float)):
            row[TERM_PREFIX + name] = float(t["value"])
    return row


def _converged(folder: Path) -> bool:
    if not (folder / RESULT_JSON).is_file():
        return False
    try:
        return bool(json.loads((folder / RESULT_JSON).read_text()).get("success"))
    except (OSError, json.JSONDecodeError):
        return False


BASE_COLUMNS = ["state", "status", "iterations", "objective", "wall_time", "duration"]
#: the row key listing the plugins' metrics of a result (``ocpkit_result_metrics``), one summary
#: column each
METRIC_NAMES = "metric_names"
#: summary columns ``J_<term>``: the unweighted value of each objective term
TERM_PREFIX = "J_"


def write_summary(out: Path, study: Study, rows: list[dict]) -> Path:
    """``OUT/summary.csv``: one row per case (and the ``first`` run, if the study solved it)."""
    labels = [p[2] for p in study.params]
    cols = ["case"] + labels + BASE_COLUMNS
    cols += list(dict.fromkeys(k for r in rows for k in r.get(METRIC_NAMES, [])))
    cols += list(dict.fromkeys(k for r in rows for k in r if k.startswith(TERM_PREFIX)))
    cols += ["attempts", "folder", "error"]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for r in rows:
        vals = r.get("values", {})
        line = []
        for c in cols:
            v = vals.get(c, "") if c in labels else r.get(c, "")
            if isinstance(v, float):
                v = repr(v) if math.isfinite(v) else _fmt(v)
            elif not isinstance(v, (str, int)):
                v = "" if v is None else _fmt(v)
            line.append(v)
        w.writerow(line)
    p = Path(out) / SUMMARY_CSV
    atomic_write_bytes(p, buf.getvalue().encode())
    return p


def plot_summary(out: Path, study: Study, rows: list[dict]) -> Path | None:
    """``OUT/summary.png``: figures of each case against the first swept parameter (numeric
    values only): objective, duration and, where the rows have them, peak vertical GRF per foot,
    step frequency and the effort terms (``J_*effort*``).  Grid studies get one line per
    combination of the other parameters; in list studies the other parameters move with the
    first, so there is one line.  Hollow markers: not converged; dashed: the ``first`` run."""
    try:
        from .plotting import pyplot, save_png
        plt = pyplot()
    except ImportError:
        return None
    lab = study.params[0][2]
    others = [p[2] for p in study.params[1:]] if study.mode == "grid" else []
    cases = [r for r in rows if r.get("case") != FIRST and isinstance(r["values"].get(lab), (int, float))
             and not isinstance(r["values"].get(lab), bool)]
    if not cases:
        return None
    first = next((r for r in rows if r.get("case") == FIRST), None)
    panels = [(("objective",), "objective"), (("duration",), "duration (s)")]
    # numeric metrics, a right/left pair (names ending in _r and _l) in one panel
    metrics = [k for k in dict.fromkeys(k for r in cases for k in r.get(METRIC_NAMES, []))
               if any(isinstance(r.get(k), (int, float)) and not isinstance(r.get(k), bool) for r in cases)]
    for k in metrics:
        if k.endswith("_l") and k[:-2] + "_r" in metrics:
            continue
        pair = (k, k[:-2] + "_l") if k.endswith("_r") and k[:-2] + "_l" in metrics else (k,)
        panels.append((pair, (k[:-2] if len(pair) == 2 else k).replace("_", " ")))
    efforts = [k for k in dict.fromkeys(k for r in cases for k in r) if k.startswith(TERM_PREFIX) and "effort" in k]
    panels += [((k,), k[len(TERM_PREFIX):].replace("_", " ")) for k in efforts]
    ncol = min(3, len(panels))
    nrow = -(-len(panels) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.6 * ncol, 3.0 * nrow), squeeze=False)
    groups: dict[tuple, list] = {}
    for r in cases:
        groups.setdefault(tuple(_fmt(r["values"][o]) for o in others), []).append(r)
    styles = {k: (("right", "tab:red") if k.endswith("_r") else ("left", "tab:blue"))
              for keys, _ in panels if len(keys) == 2 for k in keys}

    def num(v):
        return v if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan

    for ax, (keys, ylab) in zip(axes.flat, panels):
        for gk, rs in groups.items():
            rs = sorted(rs, key=lambda r: r["values"][lab])
            xs = [r["values"][lab] for r in rs]
            group = ", ".join(f"{o}={v}" for o, v in zip(others, gk))
            for key in keys:
                side, color = styles.get(key, ("", None))
                name = ", ".join(x for x in (group, side) if x) or None
                ys = [num(r.get(key)) for r in rs]
                line, = ax.plot(xs, ys, "-", lw=1.2, label=name, color=color if len(groups) == 1 else None)
                for x, y, r in zip(xs, ys, rs):
                    ok = r.get("state") in ("converged", "reused")
                    ax.plot([x], [y], "o", color=line.get_color(), mfc=line.get_color() if ok else "none", ms=5)
        for key in keys:
            if first is not None and math.isfinite(num(first.get(key))):
                ax.axhline(first[key], color=styles.get(key, ("", "0.5"))[1], ls="--", lw=1.0, alpha=0.6,
                           label=f"{FIRST}" + (f" ({styles[key][0]})" if key in styles else ""))
        ax.set_xlabel(lab)
        ax.set_ylabel(ylab)
        if len(groups) > 1 or len(keys) > 1 or first is not None:
            ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(panels):]:
        ax.set_visible(False)
    fig.suptitle(f"study {study.name}: {len(cases)} cases (hollow: not converged; dashed: {FIRST})", fontsize=9)
    fig.tight_layout()
    return save_png(fig, Path(out) / SUMMARY_PNG)


# ------------------------------------------------------------------------------ running
def _guess_table(spec: dict) -> dict:
    g = spec.get("initial_guess", {})
    return g if isinstance(g, dict) else {}


def _offset(spec: dict) -> dict:
    off = _guess_table(spec).get("offset") or {}
    return {k: float(v) for k, v in off.items()}


def _from_result(spec: dict, folder: Path, src_offset: dict | None) -> dict:
    """``spec`` started from the result in ``folder``.  With ``src_offset`` (the offset the
    source was itself started with) the offset is applied relative to it and ``advance`` and
    ``time_scale`` are dropped (the source already moves at the case's speed); without it (an
    outside result), unchanged."""
    spec = copy.deepcopy(spec)
    g = _guess_table(spec)
    new = {"type": "result", "path": str(folder)}
    if src_offset is None:
        for k in ("offset", "advance", "time_scale"):
            if g.get(k):
                new[k] = g[k]
    else:
        mine = _offset(spec)
        rel = {k: mine.get(k, 0.0) - src_offset.get(k, 0.0) for k in set(mine) | set(src_offset)}
        rel = {k: v for k, v in rel.items() if v != 0.0}
        if rel:
            new["offset"] = rel
    spec["initial_guess"] = new
    return spec


def run_study(study_path: str | Path, out: str | Path | None = None, executor: cf.Executor | str | None = None,
              quiet: bool = False, stream=None) -> list[dict]:
    """Run a study file; returns the summary rows (also in ``OUT/summary.csv``).

    Parameters
    ----------
    out : folder, optional
        Default: the study's ``[output] folder``, else ``results/<study name>``.
    executor : Executor or spec string, optional
        A :class:`concurrent.futures.Executor`, or a spec for :func:`make_executor` (default
        ``"local"``).  Executors made here are shut down at the end.
    """
    stream = stream or sys.stderr
    st = load_study(study_path)
    mine = _load_plugins(st.plugins)
    try:
        return _run(st, out, executor, quiet, stream)
    finally:
        from .plugins import unregister
        for name in mine:
            unregister(name)


def _run(st: Study, out, executor, quiet, stream) -> list[dict]:
    pool = _Pool(executor)          # first: a bad executor spec writes nothing
    try:
        out = ensure_writable_dir(Path(out) if out else (st.output or Path("results") / st.name)).resolve()
        atomic_write_bytes(out / "study.toml", Path(st.path).read_bytes())
    except BaseException:
        pool.close()
        raise
    rows: dict[Any, dict] = {}
    base_ref = str(st.base_path)

    def say(msg):
        if not quiet:
            print(f"[{st.name}] {msg}", file=stream, flush=True)

    def record(key, case: Case | None, outcome: dict):
        folder = out / (case.name if case else FIRST)
        row = {"case": case.name if case else FIRST, "values": case.values if case else {},
               "folder": str(folder), "attempts": outcome.get("attempts", 0)}
        if outcome.get("ok") and (folder / RESULT_JSON).is_file():
            row.update(_row_from_folder(folder, outcome.get("state")))
        else:
            row.update({"state": "failed", "error": outcome.get("error", "")})
        rows[key] = row
        say(f"{row['case']}: {row['state']}"
            + (f" (status {row.get('status')}, {row.get('iterations')} iterations, objective {row.get('objective'):.6g})"
               if row.get("objective") is not None else f" ({row.get('error')})"))
        return row

    def attempt(fn, *args) -> dict:
        """One attempt: ok / error (not retried) / died (retry)."""
        try:
            fut = pool.submit(fn, *args)
            fut.result()
            return {"ok": True}
        except Exception as e:
            if _died(e):
                return {"ok": False, "died": True, "error": f"worker died ({type(e).__name__})"}
            return {"ok": False, "died": False, "error": f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"}

    def run_one(fn, *args, attempts_done: int = 0) -> dict:
        o = attempt(fn, *args) if attempts_done == 0 else {"died": True}
        n = 1 if attempts_done == 0 else attempts_done
        if o.get("died"):
            o = attempt(fn, *args)
            n += 1
        o["attempts"] = n
        return o

    def case_job(case: Case, spec: dict):
        folder = out / case.name
        ensure_writable_dir(folder)
        atomic_write_bytes(folder / CASE_JSON, (json.dumps(
            {"study": str(st.path), "base": base_ref, "values": case.values, "spec": spec},
            indent=1, default=_fmt) + "\n").encode())
        return (_solve_case, base_ref, spec, str(folder), st.plugins)

    try:
        # the seed: a result folder, or a task solved into OUT/first
        seed_folder, seed_offset = None, None
        if st.first is not None:
            if _is_result(st.first):
                seed_folder = Path(st.first).resolve()
            else:
                fref, fspec = _first_spec(st)
                ff = out / FIRST
                if _converged(ff):
                    record(FIRST, None, {"ok": True, "state": "reused"})
                else:
                    say(f"first: solving {st.first} into {ff}")
                    ensure_writable_dir(ff)
                    record(FIRST, None, run_one(_solve_case, fref, fspec, str(ff), st.plugins))
                if rows[FIRST]["state"] != "failed":
                    seed_folder, seed_offset = ff, _offset(fspec)
        todo = []
        for case in st.cases:
            if _converged(out / case.name):
                record(case.index, case, {"ok": True, "state": "reused"})
            else:
                todo.append(case)
        if st.chain:
            src_folder, src_offset = seed_folder, seed_offset
            for case in st.cases:
                if case in todo:
                    spec = case.spec if src_folder is None else _from_result(case.spec, src_folder, src_offset)
                    record(case.index, case, run_one(*case_job(case, spec)))
                if rows[case.index]["state"] == "converged" or rows[case.index]["state"] == "reused":
                    src_folder, src_offset = out / case.name, _offset(case.spec)
        else:
            specs = {c.index: (c.spec if seed_folder is None else _from_result(c.spec, seed_folder, seed_offset))
                     for c in todo}
            # initial guesses from other tasks: solved once, before the cases, beside them
            needed = []
            for c in todo:
                g = _guess_table(specs[c.index])
                if g.get("type") == "task" and g.get("task") not in needed:
                    needed.append(g["task"])
            for name in needed:
                if not (out / name / RESULT_JSON).is_file():
                    say(f"initial guess: solving task {name!r} into {out / name}")
                    o = run_one(_solve_named, name, str(out / name), st.plugins)
                    if not o.get("ok"):
                        say(f"initial guess task {name!r} failed: {o.get('error')}")
            futs: dict[cf.Future, Case] = {}
            retry: list[tuple[Case, bool]] = []
            for c in todo:
                try:
                    futs[pool.submit(*case_job(c, specs[c.index]))] = c
                except Exception as e:  # noqa: BLE001 - an unusable executor fails the case, loudly
                    record(c.index, c, {"ok": False, "attempts": 1, "error": f"{type(e).__name__}: {e}"})
            for f in cf.as_completed(futs):
                c = futs[f]
                try:
                    f.result()
                    record(c.index, c, {"ok": True, "attempts": 1})
                except Exception as e:
                    if _died(e):   # a broken process pool cannot tell whose worker died
                        retry.append((c, not isinstance(e, cf.BrokenExecutor)))
                    else:
                        record(c.index, c, {"ok": False, "attempts": 1,
                                            "error": f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"})
            for c, own in sorted(retry, key=lambda r: r[0].index):   # alone: a death is this case's
                say(f"{c.name}: worker died; retrying")
                record(c.index, c, run_one(*case_job(c, specs[c.index]), attempts_done=1 if own else 0))
    finally:
        pool.close()
        for c in st.cases:   # never drop a case: not run (interrupted, or an error above)
            if c.index not in rows:
                rows[c.index] = {"case": c.name, "values": c.values, "folder": str(out / c.name),
                                 "state": "pending", "attempts": 0, "error": "not run"}
        ordered = ([rows[FIRST]] if FIRST in rows else []) + [rows[c.index] for c in st.cases if c.index in rows]
        if ordered:
            write_summary(out, st, ordered)
    if ordered:
        try:
            plot_summary(out, st, ordered)
        except Exception as e:  # noqa: BLE001 - a figure problem must not lose the study
            say(f"summary plot not written: {type(e).__name__}: {e}")
    return ordered
