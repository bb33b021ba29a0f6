"""Pipeline files: a TOML file of tasks that start from each other (docs/pipelines.md).

:func:`load_pipeline` reads and validates a file into a :class:`Pipeline` of
:class:`PipelineTask` entries; :func:`ocpkit.engine.build.pipeline_graph` makes the task graph
that runs it.  A task's ``from_params`` takes values of its overrides from parameters of its
``from`` task's result (:func:`resolve_from_params`); with ``from_guess`` its initial guess is
built from that result by a registered guess builder (hook ``ocpkit_guesses``,
:class:`BuiltGuess`); with ``sweep`` it is a study stage: solved once per case of a sweep of its
fields (docs/studies.md's field paths).
"""

from __future__ import annotations

import inspect
import os
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import TaskError
from ..results import Result
from ..task import TOP_KEYS as TASK_FILE_KEYS
from ..task import load_task, merge

#: Defaults of a task's ``early`` table (:class:`EarlyStart`'s keyword arguments).
EARLY_DEFAULTS = {"window": 50, "settle": 5e-3, "feasible": 1e-3}
#: The log of a pipeline run in its output folder.
PIPELINE_JSON = "pipeline.json"

TOP_KEYS = {"name", "description", "report", "tasks"}
TASK_KEYS = {
    "name",
    "task",
    "overrides",
    "from",
    "starts",
    "seed",
    "exclude",
    "distinct",
    "group",
    "early",
    "restart_from",
    "from_params",
    "from_guess",
    "sweep",
}


class PipelineError(TaskError):
    """A pipeline file is malformed (names the file and the field)."""


@dataclass
class PipelineTask:
    """One ``[[tasks]]`` entry of a pipeline (docs/pipelines.md)."""

    name: str
    task: str = ""
    overrides: dict = field(default_factory=dict)
    parent: str | None = None  # the file's ``from``
    starts: int | None = None
    seed: int = 0
    exclude: list = field(default_factory=list)
    distinct: int | None = None
    group: str | None = None
    early: dict | None = None
    restart_from: str | None = None
    from_params: dict = field(default_factory=dict)  # dotted override key → parameter name
    from_guess: dict | None = None  # {"type": builder name, **options}
    source: str = "<pipeline>"  # the pipeline file (for error messages)
    sweep: dict | None = None  # a study stage: {"mode": "grid"|"list", dotted path: [values]}

    def __post_init__(self):
        self.task = self.task or self.name

    def load(self, build: bool = True, values: dict | None = None, spec: dict | None = None):
        """The task, with this entry's overrides and ``values`` (``{dotted key: value}``, the
        resolved ``from_params``, :func:`resolve_from_params`) merged into them; ``spec``: a
        study case's exact task (the file's validation, then that spec)."""
        over = dict(self.overrides or {})
        for key, v in (values or {}).items():
            over = merge(over, nested(key, v))
        if spec is not None:
            from ..task import build_task

            task = load_task(self.task, overrides=merge(spec, over) if over else spec, build=False)
            task.name = str(spec.get("name", task.name))
            return build_task(task) if build else task
        return load_task(self.task, overrides=over or None, build=build)


def nested(key: str, value: Any) -> dict:
    """``"a.b.c", v`` → ``{"a": {"b": {"c": v}}}`` (a dotted override key as a table)."""
    out: Any = value
    for part in reversed(key.split(".")):
        out = {part: out}
    return out


def _has_path(d: dict, key: str) -> bool:
    for part in key.split("."):
        if not isinstance(d, dict) or part not in d:
            return False
        d = d[part]
    return True


def _plain(v: Any) -> Any:
    """A parameter value as TOML-like data: numbers as float, arrays as lists of floats."""
    import numpy as np

    a = np.asarray(v, dtype=float)
    return float(a) if a.ndim == 0 else a.tolist()


def resolve_from_params(pt: PipelineTask, parent: Result, where: str | os.PathLike = "") -> dict:
    """The values of ``pt.from_params``: ``{dotted override key: value}`` taken from the
    parameters (``Result.params``) of ``parent``, its ``from`` task's result.

    Raises
    ------
    PipelineError
        One line naming the pipeline file, the task and the key when ``parent`` has no such
        parameter (or it is not a number).
    """
    out = {}
    for key, pname in pt.from_params.items():
        v = parent.params.get(pname)
        if v is None:
            known = ", ".join(sorted(parent.params)) or "none"
            raise PipelineError(
                f"{pt.source}: task {pt.name!r}: from_params {key!r}: the result of {pt.parent!r}"
                f"{f' in {where}' if where else ''} has no parameter {pname!r} (parameters: {known})"
            )
        try:
            out[key] = _plain(v)
        except (TypeError, ValueError):
            raise PipelineError(
                f"{pt.source}: task {pt.name!r}: from_params {key!r}: parameter {pname!r} of {pt.parent!r} "
                f"is not a number ({v!r})"
            ) from None
    return out


class BuiltGuess:
    """An initial guess built from a result by a registered guess builder (``from_guess``).

    Passed as ``guess`` to :func:`ocpkit.run.run_task`; :func:`ocpkit.guess.prepare_guess`
    calls it with the task and its NLP: ``builder(task, result, nlp, **options)``, where
    ``builder`` is what the hook ``ocpkit_guesses`` registered under ``name``.  It returns an
    NLP vector ``(n,)``, a Result or named trajectories (see :func:`ocpkit.guess.initial_guess`);
    the task's ``[initial_guess]`` offsets, ``advance`` and ``time_scale`` are applied to it.
    """

    def __init__(self, name: str, result: Result, options: dict | None = None, where: str = ""):
        self.name, self.result, self.options, self.where = name, result, dict(options or {}), where

    def __call__(self, task, nlp):
        from ..plugins import registry

        builder = registry().get("guesses", self.name)
        try:
            inspect.signature(builder).bind(task, self.result, nlp, **self.options)
        except TypeError as e:
            raise PipelineError(
                f"{self.where}guess builder {self.name!r}: bad options {sorted(self.options)}: {e}"
            ) from None
        except ValueError:  # no signature to check (a builtin): let the call decide
            pass
        z = builder(task, self.result, nlp, **self.options)
        if z is None:
            raise PipelineError(f"{self.where}guess builder {self.name!r} returned no guess")
        return z


@dataclass
class Pipeline:
    """A validated pipeline file."""

    name: str
    tasks: list[PipelineTask]
    description: str = ""
    report: bool = False
    source: str = ""
    #: ``{task name: its task spec}`` of the tasks the last :meth:`plan` read (their coarse
    #: stages become nodes of the graph)
    specs: dict = field(default_factory=dict, compare=False, repr=False)

    def task(self, name: str) -> PipelineTask:
        for t in self.tasks:
            if t.name == name:
                return t
        raise PipelineError(f"{self.source}: no task {name!r} in pipeline {self.name!r}")

    def names(self) -> list[str]:
        return [t.name for t in self.tasks]

    def plan(self, tasks: list[str] | None = None, converged=frozenset()) -> list[list[PipelineTask]]:
        """The stages of the tasks ``tasks`` (``--tasks``; all by default), in file order, once
        every task file to solve (all but those in ``converged``) is readable and every
        multi-start starts from random guesses.

        Raises
        ------
        PipelineError
            A name that is no task of the pipeline; a multi-start whose task has no random guess.
        TaskError
            A task file that cannot be read.
        """
        names = self.names()
        unknown = [t for t in tasks or () if t not in names]
        if unknown:
            raise PipelineError(
                f"{self.source or self.name}: --tasks: no task {unknown[0]!r} in pipeline {self.name!r} "
                f"(tasks: {', '.join(names)})"
            )
        stages = self.stages([t for t in names if not tasks or t in tasks])
        for pt in (t for st in stages for t in st):
            if pt.starts is None and pt.name in converged:
                continue
            spec = self.specs[pt.name] = pt.load(build=False).spec
            kind = spec.get("initial_guess", {}).get("type", "neutral")
            if pt.starts is not None and kind != "random":
                raise PipelineError(
                    f'{self.source}: task {pt.name!r}: starts needs initial_guess.type = "random" '
                    f"(the task has {kind!r}; set it in overrides)"
                )
        return stages

    def stages(self, selected: list[str] | None = None) -> list[list[PipelineTask]]:
        """The tasks in ``selected`` (all by default), grouped into stages: consecutive tasks of
        one ``group`` form one stage (solved at once on two or more CPUs), every other task is a
        stage of its own."""
        out: list[list[PipelineTask]] = []
        for t in self.tasks:
            if selected is not None and t.name not in selected:
                continue
            if out and t.group is not None and out[-1][0].group == t.group:
                out[-1].append(t)
            else:
                out.append([t])
        return out


# ------------------------------------------------------------------------ loading
def find_pipeline(ref: str | os.PathLike) -> Path:
    """A pipeline file: an existing file, or the name of a registered pipeline."""
    from ..plugins import registry

    p = Path(ref)
    if p.suffix == ".toml" or p.is_file():
        if not p.is_file():
            raise PipelineError(f"pipeline file {p} does not exist")
        return p
    known = registry().entries["pipelines"]
    if str(ref) not in known:
        raise PipelineError(f"unknown pipeline {str(ref)!r} (registered: {', '.join(sorted(known)) or 'none'})")
    return Path(known[str(ref)].factory)


def _int(src, where, v, low: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < low:
        raise PipelineError(f"{src}: {where} must be an integer ≥ {low}; got {v!r}")
    return v


def _str(src, where, v) -> str:
    if not isinstance(v, str) or not v:
        raise PipelineError(f"{src}: {where} must be a non-empty string; got {v!r}")
    return v


def parse_pipeline(spec: dict, source: str = "<pipeline>", base: Path | None = None) -> Pipeline:
    """Validate a pipeline dictionary (a parsed file); task files are relative to ``base``."""
    src = source
    unknown = set(spec) - TOP_KEYS
    if unknown:
        raise PipelineError(f"{src}: unknown field {sorted(unknown)[0]!r} (known: {', '.join(sorted(TOP_KEYS))})")
    name = _str(src, "field name", spec.get("name"))
    report = spec.get("report", False)
    if not isinstance(report, bool):
        raise PipelineError(f"{src}: field report must be true or false; got {report!r}")
    raw = spec.get("tasks")
    if not isinstance(raw, list) or not raw or not all(isinstance(t, dict) for t in raw):
        raise PipelineError(f"{src}: field tasks must be one or more [[tasks]] tables")
    tasks: list[PipelineTask] = []
    seen: dict[str, int] = {}
    for i, d in enumerate(raw):
        where = f"tasks[{i}]"
        bad = set(d) - TASK_KEYS
        if bad:
            raise PipelineError(
                f"{src}: {where}: unknown field {sorted(bad)[0]!r} (known: {', '.join(sorted(TASK_KEYS))})"
            )
        tname = _str(src, f"{where}.name", d.get("name"))
        where = f"task {tname!r}"
        if tname in seen:
            raise PipelineError(f"{src}: {where} is listed twice")
        ref = _str(src, f"{where}: field task", d.get("task", tname))
        if base is not None and (ref.endswith(".toml") or "/" in ref):
            rp = Path(ref)
            ref = str(rp if rp.is_absolute() else (base / rp))
        overrides = d.get("overrides", {})
        if not isinstance(overrides, dict):
            raise PipelineError(f"{src}: {where}: field overrides must be a table")
        parent = d.get("from")
        if parent is not None:
            _str(src, f"{where}: field from", parent)
            if parent not in seen:
                raise PipelineError(f"{src}: {where}: from = {parent!r} names no earlier task of the pipeline")
        starts = _int(src, f"{where}: field starts", d["starts"], 1) if "starts" in d else None
        seed = _int(src, f"{where}: field seed", d.get("seed", 0), 0)
        exclude = d.get("exclude", [])
        if not isinstance(exclude, list) or not all(isinstance(x, str) for x in exclude):
            raise PipelineError(f"{src}: {where}: field exclude must be a list of metric names")
        distinct = _int(src, f"{where}: field distinct", d["distinct"], 1) if "distinct" in d else None
        group = _str(src, f"{where}: field group", d["group"]) if "group" in d else None
        early = d.get("early")
        if early is not None:
            if early is True:
                early = {}
            if not isinstance(early, dict) or set(early) - set(EARLY_DEFAULTS):
                raise PipelineError(
                    f"{src}: {where}: field early must be a table of {', '.join(EARLY_DEFAULTS)} (or true)"
                )
            for k, v in early.items():
                if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
                    raise PipelineError(f"{src}: {where}: early.{k} must be a number ≥ 0; got {v!r}")
            early = {**EARLY_DEFAULTS, **early}
            early["window"] = int(early["window"])
            if parent is None:
                raise PipelineError(f"{src}: {where}: early needs from")
        restart = _str(src, f"{where}: field restart_from", d["restart_from"]) if "restart_from" in d else None
        from_params = d.get("from_params", {})
        if not isinstance(from_params, dict) or not all(
            isinstance(k, str) and all(k.split(".")) and isinstance(v, str) and v for k, v in from_params.items()
        ):
            raise PipelineError(
                f"{src}: {where}: field from_params must be a table of override keys (dotted, e.g. "
                f'"model_options.x") to parameter names of the from task\'s result; got {from_params!r}'
            )
        if from_params and parent is None:
            raise PipelineError(f"{src}: {where}: from_params needs from")
        for key in from_params:
            if _has_path(overrides, key):
                raise PipelineError(f"{src}: {where}: from_params {key!r} is also set in overrides")
            if key.split(".")[0] not in TASK_FILE_KEYS:
                raise PipelineError(
                    f"{src}: {where}: from_params {key!r}: {key.split('.')[0]!r} is no field of a task file"
                )
        from_guess = d.get("from_guess")
        if from_guess is not None and parent is None:
            raise PipelineError(f"{src}: {where}: from_guess needs from")
        if from_guess is not None:
            if isinstance(from_guess, str):
                from_guess = {"type": from_guess}
            if not isinstance(from_guess, dict) or not isinstance(from_guess.get("type"), str):
                raise PipelineError(
                    f"{src}: {where}: field from_guess must be a guess builder's name or a table with "
                    f"type = NAME and its options; got {from_guess!r}"
                )
            from ..plugins import registry

            known = registry().entries["guesses"]
            if from_guess["type"] not in known:
                raise PipelineError(
                    f"{src}: {where}: from_guess: unknown guess builder {from_guess['type']!r} "
                    f"(registered: {', '.join(sorted(known)) or 'none'})"
                )
        if from_params and early is not None:
            raise PipelineError(
                f"{src}: {where}: from_params cannot be combined with early (the from task's parameters "
                "are not final while it is solved)"
            )
        sweep = d.get("sweep")
        if sweep is not None:
            if not isinstance(sweep, dict) or not sweep:
                raise PipelineError(f"{src}: {where}: field sweep must be a table of field paths to lists of values")
            sweep = dict(sweep)
            if sweep.get("mode", "grid") not in ("grid", "list"):
                raise PipelineError(f'{src}: {where}: field sweep.mode must be "grid" or "list"; got {sweep["mode"]!r}')
            for k, v in sweep.items():
                if k != "mode" and (not isinstance(v, list) or not v):
                    raise PipelineError(f"{src}: {where}: field sweep.{k!r} must be a non-empty list of values")
            if starts is not None or early is not None or d.get("restart_from") is not None:
                raise PipelineError(f"{src}: {where}: a study stage (sweep) takes no starts, early or restart_from")
        if starts is not None and (parent is not None or group is not None):
            raise PipelineError(f"{src}: {where}: a multi-start task (starts) takes no from and no group")
        if distinct is not None and parent is None:
            raise PipelineError(f"{src}: {where}: distinct needs from (a multi-start task)")
        seen[tname] = i
        tasks.append(
            PipelineTask(
                tname,
                ref,
                overrides,
                parent,
                starts,
                seed,
                list(exclude),
                distinct,
                group,
                early,
                restart,
                dict(from_params),
                from_guess,
                src,
                sweep,
            )
        )
    pl = Pipeline(name, tasks, str(spec.get("description", "")), report, src)
    by = {t.name: t for t in tasks}
    for t in tasks:
        if t.restart_from is not None:
            if t.restart_from not in by or t.restart_from == t.name:
                raise PipelineError(f"{src}: task {t.name!r}: restart_from = {t.restart_from!r} names no other task")
        if t.distinct is not None:
            assert t.parent is not None  # distinct needs from (checked above)
            if by[t.parent].starts is None:
                raise PipelineError(
                    f"{src}: task {t.name!r}: distinct needs from a multi-start task; {t.parent!r} has no starts"
                )
    stages = pl.stages()
    index = {t.name: k for k, st in enumerate(stages) for t in st}
    for st in stages:
        names = {t.name for t in st}
        for t in st:
            if t.parent in names:
                raise PipelineError(f"{src}: task {t.name!r} starts from {t.parent!r} of the same group")
    for t in tasks:
        if t.parent is not None and by[t.parent].sweep is not None:
            raise PipelineError(
                f"{src}: task {t.name!r}: from = {t.parent!r} names a study stage (sweep); start from a task"
            )
        if t.early is None:
            continue
        assert t.parent is not None  # early needs from (checked above)
        p = by[t.parent]
        if p.group is not None or p.starts is not None:
            raise PipelineError(
                f"{src}: task {t.name!r}: early needs a from task solved alone ({p.name!r} has a group or starts)"
            )
        if index[t.name] != index[p.name] + 1:
            raise PipelineError(
                f"{src}: task {t.name!r}: an early task must be in the stage right after its from task {p.name!r}"
            )
        if sum(1 for o in tasks if o.early is not None and o.parent == p.name) > 1:
            raise PipelineError(f"{src}: task {p.name!r}: only one early task may start from it")
    return pl


def load_pipeline(path: str | os.PathLike) -> Pipeline:
    """Read and validate a pipeline file (docs/pipelines.md); errors name the file and field."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            spec = tomllib.load(fh)
    except tomllib.TOMLDecodeError as e:
        raise PipelineError(f"{path}: malformed TOML: {e}") from None
    except OSError as e:
        raise PipelineError(f"{path}: cannot read ({e.strerror})") from None
    return parse_pipeline(spec, str(path), base=path.parent)
