"""Hook specifications: what a plugin can add to ocpkit.

Plugins are found through the entry-point group ``ocpkit`` (the built-in plugins use it too,
as do the core's own commands, :mod:`ocpkit.commands`) and implement hooks with
:data:`ocpkit.hookimpl`::

    from ocpkit import hookimpl

    @hookimpl
    def ocpkit_objectives():
        return {"my-term": MyTerm}

The hooks are grouped by the phase in which ocpkit calls them:

* **registration** — called once, when the registry is first needed: every hook returns a
  mapping ``name → factory`` (or ``name → Path``), merged over all plugins; a name registered
  twice is an error;
* **command line** — called while the ``ocpkit`` parser is built (so also for ``--help``: a
  plugin module loaded at start-up must import heavy modules such as SymPy or matplotlib only
  inside its functions);
* **results** — called for a saved result (``ocpkit report``, pipelines, studies): metrics,
  extra files, report sections, animations, the 3-D scene of the viewer and the glTF export.

A hook that has nothing to contribute returns ``None`` (or an empty container).  See
docs/hooks.md for examples of each.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Callable

import pluggy

if TYPE_CHECKING:  # pragma: no cover
    import argparse

    from .results import Result
    from .scene import Scene

hookspec = pluggy.HookspecMarker("ocpkit")

#: The version of the plugin contract (these hooks and the names of :mod:`ocpkit.plugin`),
#: major.minor: a minor release adds, a major release may remove or change (docs/api.md).
API_VERSION = "1.2"


@dataclass
class Section:
    """A section of ``report.md`` contributed by a plugin (``ocpkit_report_sections``).

    Defined beside the hooks (what :func:`ocpkit_report_sections` returns), so that the hooks
    name no module above them; :mod:`ocpkit.report` and :mod:`ocpkit.plugin` hand it on.

    Attributes
    ----------
    title : str
        The heading (``## title``).
    markdown : str
        The body (Markdown).
    figures : list of Path
        Images shown below the body, relative to the results folder.
    """

    title: str
    markdown: str
    figures: list = field(default_factory=list)


# ------------------------------------------------------------------ registration
@hookspec
def ocpkit_models() -> dict[str, Callable[..., "object"]]:
    """Models by name.

    Returns
    -------
    dict
        ``name → factory(**options) -> ocpkit.Model``; ``options`` are a task's
        ``[model_options]``.
    """


@hookspec
def ocpkit_components() -> dict[str, Callable[..., "object"]]:
    """Model components by name: ``factory(**options) -> ocpkit.Component``."""


@hookspec
def ocpkit_objectives() -> dict[str, Callable[..., "object"]]:
    """Objective terms by name: ``factory(**options) -> ocpkit.Objective`` (a task's
    ``[[objectives]] term``)."""


@hookspec
def ocpkit_constraints() -> dict[str, Callable[..., "object"]]:
    """Constraints by name: ``factory(**options) -> ocpkit.Constraint`` (a task's
    ``[[constraints]] type``)."""


@hookspec
def ocpkit_transcriptions() -> dict[str, Callable[..., "object"]]:
    """Transcriptions by name: ``factory(**options) -> ocpkit.Transcription``."""


@hookspec
def ocpkit_tasks() -> dict[str, Path]:
    """Built-in task files (TOML) by name, runnable with ``ocpkit solve NAME``."""


@hookspec
def ocpkit_pipelines() -> dict[str, Path]:
    """Pipeline files (TOML, docs/pipelines.md) by name, runnable with ``ocpkit run NAME``.

    Returns
    -------
    dict
        ``name → Path`` of the pipeline file.
    """


@hookspec
def ocpkit_studies() -> dict[str, Path]:
    """Study files (TOML, docs/studies.md) by name, runnable with ``ocpkit study NAME``.

    Returns
    -------
    dict
        ``name → Path`` of the study file.
    """


@hookspec
def ocpkit_data_readers() -> dict[str, Callable[..., "object"]]:
    """Readers of tracking-data files by file suffix.

    Returns
    -------
    dict
        ``suffix → reader(path) -> ocpkit.tracking.TrackingData``; the suffix is lower case
        with its dot (``".sto"``).  :func:`ocpkit.tracking.read_tracking` picks the reader by
        the suffix of the file (objective terms that track data use it).
    """


@hookspec
def ocpkit_guesses() -> dict[str, Callable[..., "object"]]:
    """Guess builders by name: initial guesses made from another task's result (a pipeline
    task's ``from_guess``, docs/pipelines.md) or from nothing but the task (a task's
    ``[initial_guess] type = "builder"``, docs/tasks.md).

    Returns
    -------
    dict
        ``name → builder(task, result, nlp, **options)``: ``task`` the built task to start
        (:class:`ocpkit.task.Task`), ``result`` the ``from`` task's :class:`ocpkit.results.Result`
        (None for ``type = "builder"``), ``nlp`` the task's assembled NLP, ``options`` the rest
        of the ``from_guess`` table (or ``initial_guess.options``).  The
        builder returns an NLP vector ``(nlp.n,)``, a Result or named trajectories
        (``{"x", "u", "params"}``, see :func:`ocpkit.guess.initial_guess`); the task's
        ``[initial_guess]`` offsets, ``advance`` and ``time_scale`` are applied to it.
    """


# ------------------------------------------------------------------ command line
@hookspec
def ocpkit_add_commands(subparsers: "argparse._SubParsersAction") -> None:
    """Add subcommands to the ``ocpkit`` command line.

    Parameters
    ----------
    subparsers
        The ``ocpkit`` parser's subparsers (:meth:`argparse.ArgumentParser.add_subparsers`).
        Add a parser with ``subparsers.add_parser(NAME, help=..., description=...)`` and set
        its handler with ``set_defaults(func=handler)``; ``handler(args) -> int`` returns the
        exit status (0 success, 1 not converged, 2 bad input: raise
        :class:`ocpkit.OcpkitError` for a one-line error).

    Returns
    -------
    None

    Called every time the parser is built, also for ``ocpkit --help``: import heavy modules
    inside the handler, not at module level.  A command name added twice is an error.
    """


# ------------------------------------------------------------------ results
@hookspec
def ocpkit_result_metrics(result: "Result", spec: dict) -> dict[str, float | bool | None] | None:
    """Metrics of one saved result (e.g. peak forces, a fitted radius, a flag).

    Parameters
    ----------
    result : ocpkit.results.Result
        The loaded result (trajectories, parameters, names).
    spec : dict
        The resolved task it was solved from (``result.task_spec``; empty for results
        written before it was recorded).

    Returns
    -------
    dict or None
        ``metric name → float | bool | None``; the dicts of all plugins are merged (a name
        given by two plugins is an error).  None (or ``{}``) when the result is not one this
        plugin knows.  Used by reports (``<task>/metrics.json``), multi-starts
        (``multistart.json`` rows; a pipeline's ``exclude``) and study summaries.
    """


@hookspec
def ocpkit_result_files(result: "Result", folder: Path) -> list[Path] | None:
    """Extra files for one result, e.g. OpenSim ``.sto``/``.mot`` files or figures.

    Parameters
    ----------
    result : ocpkit.results.Result
        The loaded result (``result.task_spec`` holds the resolved task).
    folder : Path
        The result's folder; write into it or into subfolders of it (atomically).

    Returns
    -------
    list of Path or None
        The files written (reports link them).  A plugin that raises is reported as a problem
        of that result; the other plugins' files are still written.
    """


@hookspec
def ocpkit_report_sections(out: Path, results: "dict[str, Result]") -> "list[Section] | None":
    """Sections of ``OUT/report.md`` for a folder of results.

    Parameters
    ----------
    out : Path
        The results folder (``OUT/<task>/result.json`` …); the files of
        :func:`ocpkit_result_files` are already written.
    results : dict
        ``task folder name → Result``, in pipeline order when known.

    Returns
    -------
    list of Section or None
        Sections (title, markdown, figures: paths relative to ``out``), appended to the
        report after the core's in plugin order.
    """


@hookspec(firstresult=True)
def ocpkit_animation(result: "Result", path: Path, fps: int) -> Path | None:
    """Animate one result into ``path`` (``.gif`` or ``.mp4``).

    Parameters
    ----------
    result : ocpkit.results.Result
        The loaded result (``result.task_spec`` holds the resolved task).
    path : Path
        The file to write (atomically).
    fps : int
        Frames per second (one frame per node); an implementation may leave it out of its
        signature.

    Returns
    -------
    Path or None
        The file written, or None when this plugin cannot animate this result (the next
        plugin is asked; ``firstresult``: the first non-None answer wins).
    """


@hookspec(firstresult=True)
def ocpkit_scene(result: "Result", model: object) -> "Scene | None":
    """What ``result`` looks like in 3-D: bodies, their poses at every node, shapes, contact
    points and force arrows (``ocpkit view``, ``ocpkit export-gltf``).

    Parameters
    ----------
    result : ocpkit.results.Result
        The loaded result (or a solve's iterate, ``ocpkit view --serve``).
    model : ocpkit.Model
        The result's model (:func:`ocpkit.postprocess.model_for`).

    Returns
    -------
    ocpkit.scene.Scene or None
        The scene (:class:`ocpkit.plugin.Scene`), or None when this plugin does not draw this
        model (the next plugin is asked; ``firstresult``: the first non-None answer wins).
    """
