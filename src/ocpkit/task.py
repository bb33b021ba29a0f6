"""Task files (TOML) → Problem + Transcription + solver options.

A task file::

    name = "pendulum-swingup"
    model = "pendulum"                 # registered model
    transcription = "backward-euler"   # registered transcription
    nodes = 51

    [model_options]                    # passed to the model factory
    gravity = 9.81

    [duration]                         # value = fixed; or lower/upper/initial (free)
    value = 2.0

    [[parameters]]                     # extra NLP parameters (e.g. speeds)
    name = "speed_x"
    value = 4.0

    [[objectives]]
    term = "effort"
    weight = 1.0
    options = { exponent = 2 }

    [[constraints]]
    type = "periodic"
    options = { }

    [[bounds]]                         # state or control by name; nodes optional; unit deg|rad
    variable = "theta"
    nodes = [0]
    lower = 0.0
    upper = 0.0

    [initial_guess]                    # "neutral" (default) | "random" (seed) | "result" (path)
    type = "neutral"

    [solver]                           # IPOPT options
    max_iter = 500

    [continuation]                     # optional: solve on coarser meshes first, then
    nodes = [11]                       # interpolate each solution as the next initial guess
    starts = 1                         # `ocpkit paper`: first stage from this many distinct
                                       # multi-start results of the guess task, best kept

    [output]
    folder = "results/pendulum-swingup"
"""
from __future__ import annotations

import fnmatch
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import OcpkitError, PluginError, TaskError
from .plugins import registry
from .problem import Problem
from .variables import Variable

TOP_KEYS = {"name", "description", "model", "model_options", "transcription", "transcription_options",
            "nodes", "duration", "parameters", "objectives", "constraints", "bounds", "initial_guess",
            "solver", "output", "report", "continuation"}


@dataclass
class Task:
    """A parsed, validated task."""

    name: str
    spec: dict
    source: str
    problem: Problem | None = None
    transcription: Any = None
    solver_options: dict = field(default_factory=dict)
    guess: dict = field(default_factory=dict)
    output: Path | None = None


def find_task(name_or_path: str) -> Path:
    """A task file path: an existing file, or the name of a built-in task."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.is_file():
        if not p.is_file():
            raise TaskError(f"task file {p} does not exist")
        return p
    tasks = registry().entries["tasks"]
    if name_or_path not in tasks:
        known = ", ".join(sorted(tasks)) or "none"
        raise PluginError(f"unknown task {name_or_path!r} (built-in tasks: {known})")
    return Path(tasks[name_or_path].factory)


def read_task(path: Path) -> dict:
    try:
        with open(path, "rb") as fh:
            spec = tomllib.load(fh)
    except tomllib.TOMLDecodeError as e:
        raise TaskError(f"{path}: malformed TOML: {e}") from None
    except OSError as e:
        raise TaskError(f"{path}: cannot read ({e.strerror})") from None
    return spec


def _num(path, field, v, cond=None) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise TaskError(f"{path}: field {field} must be a number; got {v!r}")
    v = float(v)
    if math.isnan(v):
        raise TaskError(f"{path}: field {field} is NaN")
    return v


def _var(path, field, d: dict, name: str, unit: str = "") -> Variable:
    if "value" in d:
        v = _num(path, f"{field}.value", d["value"])
        return Variable(name, v, v, v, unit)
    lo = _num(path, f"{field}.lower", d.get("lower", -np.inf)) if "lower" in d else -np.inf
    hi = _num(path, f"{field}.upper", d.get("upper", np.inf)) if "upper" in d else np.inf
    if lo > hi:
        raise TaskError(f"{path}: field {field}: lower {lo} > upper {hi}")
    init = d.get("initial", 0.5 * (lo + hi) if np.isfinite(lo) and np.isfinite(hi) else 0.0)
    init = _num(path, f"{field}.initial", init)
    return Variable(name, lo, hi, init, unit)


def load_task(name_or_path: str | Path, overrides: dict | None = None, build: bool = True) -> Task:
    """Read, validate and (optionally) build a task; every error names file and field."""
    path = find_task(str(name_or_path))
    spec = read_task(path)
    if overrides:
        spec = merge(spec, overrides)
    src = str(path)
    unknown = set(spec) - TOP_KEYS
    if unknown:
        raise TaskError(f"{src}: unknown field {sorted(unknown)[0]!r}")
    for req in ("model", "nodes"):
        if req not in spec:
            raise TaskError(f"{src}: missing field {req!r}")
    task = Task(name=str(spec.get("name", path.stem)), spec=spec, source=src)
    if build:
        build_task(task)
    return task


def merge(base: dict, over: dict) -> dict:
    """Deep-merge dictionaries (``over`` wins); lists are replaced."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out


def build_task(task: Task, model=None) -> Task:
    spec, src = task.spec, task.source
    reg = registry()
    nodes = spec["nodes"]
    if isinstance(nodes, bool) or not isinstance(nodes, int):
        raise TaskError(f"{src}: field nodes must be an integer; got {nodes!r}")
    cont = spec.get("continuation", {})
    if not isinstance(cont, dict) or set(cont) - {"nodes", "options", "starts"}:
        raise TaskError(f"{src}: field continuation: unknown keys "
                        f"{sorted(set(cont) - {'nodes', 'options', 'starts'}) if isinstance(cont, dict) else cont!r}"
                        " (allowed: nodes, options, starts)")
    st = cont.get("starts", 1)
    if isinstance(st, bool) or not isinstance(st, int) or st < 1:
        raise TaskError(f"{src}: field continuation.starts must be an integer ≥ 1; got {st!r}")
    tname = spec.get("transcription", "backward-euler")
    topts = spec.get("transcription_options", {})
    transcription = reg.get("transcriptions", tname)(**topts)
    if tname != "static" and nodes < 2:
        raise TaskError(f"{src}: field nodes must be ≥ 2 for transcription {tname!r}; got {nodes}")
    if nodes < 1:
        raise TaskError(f"{src}: field nodes must be ≥ 1; got {nodes}")
    if model is None:
        mopts = spec.get("model_options", {})
        if not isinstance(mopts, dict):
            raise TaskError(f"{src}: field model_options must be a table")
        factory = reg.get("models", spec["model"])
        try:
            model = factory(**mopts)
        except TypeError as e:
            raise TaskError(f"{src}: field model_options: {e}") from None
    dur = spec.get("duration", {"value": 1.0})
    if not isinstance(dur, dict):
        raise TaskError(f"{src}: field duration must be a table")
    duration = _var(src, "duration", dur, "duration", "s")
    params = []
    for k, p in enumerate(spec.get("parameters", [])):
        if "name" not in p:
            raise TaskError(f"{src}: field parameters[{k}].name missing")
        params.append(_var(src, f"parameters[{k}]", p, p["name"], p.get("unit", "")))
    objectives = []
    for k, o in enumerate(spec.get("objectives", [])):
        fld = f"objectives[{k}]"
        if "term" not in o:
            raise TaskError(f"{src}: field {fld}.term missing")
        factory = reg.get("objectives", o["term"])
        w = _num(src, f"{fld}.weight", o.get("weight", 1.0))
        try:
            term = factory(**o.get("options", {}))
        except TypeError as e:
            raise TaskError(f"{src}: field {fld}.options: {e}") from None
        except OcpkitError as e:
            raise TaskError(f"{src}: field {fld}: {e}") from None
        if "name" in o:
            term.name = o["name"]
        objectives.append((w, term))
    constraints = []
    for k, c in enumerate(spec.get("constraints", [])):
        fld = f"constraints[{k}]"
        if "type" not in c:
            raise TaskError(f"{src}: field {fld}.type missing")
        factory = reg.get("constraints", c["type"])
        try:
            con = factory(**c.get("options", {}))
            if "name" in c:
                con.name = c["name"]
            constraints.append(con)
        except TypeError as e:
            raise TaskError(f"{src}: field {fld}.options: {e}") from None
        except OcpkitError as e:
            raise TaskError(f"{src}: field {fld}: {e}") from None
    sb, cb = {}, {}
    sn, cn = set(model.state_names), set(model.control_names)
    units = {v.name: v.unit for v in list(getattr(model, "states", [])) + list(getattr(model, "controls", []))}
    for k, b in enumerate(spec.get("bounds", [])):
        fld = f"bounds[{k}]"
        names = b.get("variable")
        if names is None:
            raise TaskError(f"{src}: field {fld}.variable missing")
        names = [names] if isinstance(names, str) else list(names)
        f = math.pi / 180 if b.get("unit", "") == "deg" else 1.0
        if b.get("unit", "") not in ("", "deg", "rad"):
            raise TaskError(f"{src}: field {fld}.unit must be deg or rad; got {b['unit']!r}")
        lo = _num(src, f"{fld}.lower", b.get("lower", -np.inf)) * f if "lower" in b else -np.inf
        hi = _num(src, f"{fld}.upper", b.get("upper", np.inf)) * f if "upper" in b else np.inf
        if "value" in b:
            lo = hi = _num(src, f"{fld}.value", b["value"]) * f
        if lo > hi:
            raise TaskError(f"{src}: field {fld}: lower {lo} > upper {hi} for {names[0]!r}")
        nd = b.get("nodes")
        if nd is not None:
            nd = [int(i) % nodes for i in nd]
        expanded = []
        for n in names:
            if any(ch in n for ch in "*?["):
                hits = fnmatch.filter(model.state_names, n) + fnmatch.filter(model.control_names, n)
                if not hits:
                    raise TaskError(f"{src}: field {fld}.variable: no variable of model {model.name} matches {n!r}")
                expanded += hits
            else:
                expanded.append(n)
        if b.get("unit", "") in ("deg", "rad"):
            # an angle bound on a speed or a translation is a unit error, most often a pattern such
            # as "arm_flex_*" that also matches "arm_flex_r_speed"
            for n in expanded:
                un = units.get(n, "")
                if un not in ("", "rad"):
                    raise TaskError(f"{src}: field {fld}: unit {b['unit']} given, but variable {n!r} is in "
                                    f"{un} (a pattern matching it too? name the coordinates, e.g. 'arm_flex_[rl]')")
        for n in expanded:
            if n in sn:
                sb.setdefault(n, []).append((lo, hi, nd))
            elif n in cn:
                cb.setdefault(n, []).append((lo, hi, nd))
            else:
                raise TaskError(f"{src}: field {fld}.variable: unknown variable {n!r} in model {model.name}")
    problem = Problem(model=model, n_nodes=nodes, objectives=objectives, constraints=constraints,
                      parameters=params, duration=duration, name=task.name)
    problem.state_bounds = _flatten_bounds(sb)
    problem.control_bounds = _flatten_bounds(cb)
    task.problem, task.transcription = problem, transcription
    solver = spec.get("solver", {})
    if not isinstance(solver, dict):
        raise TaskError(f"{src}: field solver must be a table")
    task.solver_options = dict(solver)
    task.guess = dict(spec.get("initial_guess", {"type": "neutral"}))
    if task.guess.get("type", "neutral") not in ("neutral", "random", "result", "task"):
        raise TaskError(f"{src}: field initial_guess.type must be neutral, random, result or task")
    if task.guess.get("type") == "task" and "task" not in task.guess:
        raise TaskError(f"{src}: field initial_guess.task missing")
    if task.guess.get("type") == "result" and "path" not in task.guess:
        raise TaskError(f"{src}: field initial_guess.path missing")
    out = spec.get("output", {}).get("folder")
    task.output = Path(out) if out else Path("results") / task.name
    return task


def _flatten_bounds(d: dict) -> dict:
    """name → list of (lo, hi, nodes), applied in file order."""
    return {name: list(lst) for name, lst in d.items()}


def task_spec(task: Task) -> dict:
    """The resolved task, as saved in ``result.json`` (``task_spec``): the task file's fields
    after overrides, with the solver options and initial guess the task was built with.

    Reports, animations and metrics read this instead of the task file, so a result folder
    stays self-contained (docs/pipelines.md).  Keys: ``name``, ``source`` (the task file),
    ``model``, ``model_options``, ``transcription``, ``transcription_options``, ``nodes``,
    ``duration``, ``parameters``, ``objectives``, ``constraints``, ``bounds``, ``solver``,
    ``initial_guess``, ``continuation``.
    """
    s = task.spec
    copy = json_copy
    return {"name": task.name, "source": task.source, "model": s.get("model"),
            "model_options": copy(s.get("model_options", {})), "transcription": s.get("transcription"),
            "transcription_options": copy(s.get("transcription_options", {})), "nodes": s.get("nodes"),
            "duration": copy(s.get("duration", {})), "parameters": copy(s.get("parameters", [])),
            "objectives": copy(s.get("objectives", [])), "constraints": copy(s.get("constraints", [])),
            "bounds": copy(s.get("bounds", [])), "solver": copy(task.solver_options or s.get("solver", {})),
            "initial_guess": copy(task.guess or s.get("initial_guess", {})),
            "continuation": copy(s.get("continuation", {}))}


def json_copy(o: Any) -> Any:
    """A deep copy of TOML data (dicts, lists, scalars)."""
    if isinstance(o, dict):
        return {str(k): json_copy(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [json_copy(v) for v in o]
    return o
