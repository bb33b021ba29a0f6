"""Study files: reading and validating them, and the dotted paths that name task fields.

A study file is data: it names a base task, the swept fields, overrides, the initial guess of
its first case and, optionally, ``plugins`` — names of *installed* plugins (entry points of
the group ``ocpkit``, or the distributions providing them) that its tasks need.  They are
checked, never imported from a path: a study file runs no code (install a plugin's package
to use it, see docs/plugins.md).
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import OcpkitError, PluginError, TaskError
from ..results import RESULT_JSON
from ..task import find_task, merge, read_task

STUDY_KEYS = {"name", "description", "base", "sweep", "chain", "initial_guess", "overrides", "output", "plugins"}
FIRST = "first"
#: summary columns every case has (see :mod:`ocpkit.study.summary`); swept labels must differ
BASE_COLUMNS = ["state", "status", "iterations", "objective", "wall_time", "duration"]
_GENERIC = {"value", "lower", "upper", "initial", "weight", "options"}


def installed_plugins() -> dict[str, str]:
    """Entry-point plugins loaded by the plugin manager: ``{plugin name: distribution name}``."""
    from ..plugins import _dists, get_plugin_manager

    get_plugin_manager()
    return {name: dist for name, (dist, _version) in _dists.items()}


def require_plugins(names: list[str]) -> None:
    """Check that every name is an installed plugin (entry-point name or distribution name).

    Raises
    ------
    PluginError
        For a path (``*.py``) or a name no installed entry point of the group ``ocpkit`` has.
    """
    have = installed_plugins()
    known = set(have) | set(have.values())
    for n in names:
        if n.endswith(".py") or "/" in n or "\\" in n:
            raise PluginError(
                f"{n!r} is a file; studies load plugins only from installed packages "
                "(an entry point in the group 'ocpkit'): install it, then name it here"
            )
        if n not in known:
            raise PluginError(f"plugin {n!r} is not installed (installed: {', '.join(sorted(have)) or 'none'})")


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
        if not hits:  # fall back to a unique term / type / variable
            hits = [
                i
                for i, e in enumerate(node)
                if isinstance(e, dict) and part in (e.get("term"), e.get("type"), e.get("variable"))
            ]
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
        where = f"field {'.'.join(parts[: len(keys)])!r}"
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
    params: list  # [(dotted path, keys, label, values)]
    cases: list[Case]
    chain: bool = False
    first: str | None = None
    first_set: dict = field(default_factory=dict)
    plugins: list = field(default_factory=list)  #: installed plugins the study needs (checked)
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
        raise TaskError(f'{path}: field sweep.mode must be "grid" or "list"; got {mode!r}')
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
    params: list = []  # [dotted path, keys, label, values] lists, then tuples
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
    for p in params:  # ambiguous short labels (or summary column names) → the full dotted path
        if labels.count(p[2]) > 1 or p[2] in reserved:
            p[2] = p[0]
    params = [tuple(p) for p in params]
    if mode == "list":
        n = {len(p[3]) for p in params}
        if len(n) > 1:
            lens = ", ".join(f"{p[0]}: {len(p[3])}" for p in params)
            raise TaskError(f'{path}: [sweep] mode "list" needs lists of equal length ({lens})')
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
        shown = list(values.items()) if mode == "grid" else list(values.items())[:1]  # list: the first identifies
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
        raise TaskError(f"{path}: field plugins must be a list of installed plugin names")
    try:
        require_plugins(plugins)
    except PluginError as e:
        raise TaskError(f"{path}: field plugins: {e}") from None
    out = d.get("output", {}).get("folder") if isinstance(d.get("output"), dict) else None
    st = Study(
        path=path,
        name=str(d.get("name", path.stem)),
        base=base,
        base_path=base_path,
        base_spec=spec,
        mode=mode,
        params=params,
        cases=cases,
        chain=chain,
        first=first,
        first_set=first_set,
        plugins=plugins,
        output=Path(out) if out else None,
    )
    if first is not None and not _is_result(first):
        st.first_set = dict(first_set)
        _first_spec(st)  # validate now
    elif first_set:
        raise TaskError(f"{path}: field initial_guess.set needs initial_guess.first to be a task")
    return st


def _is_result(ref: str) -> bool:
    return (Path(ref) / RESULT_JSON).is_file()


def _first_spec(st: Study) -> tuple[str, dict]:
    ref = st.first
    assert ref is not None  # only called for a study with initial_guess.first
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
