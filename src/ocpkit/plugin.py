"""The public surface for plugin authors: everything a plugin may import from ocpkit.

A plugin (built-in or third-party) imports the core only from here::

    from ocpkit.plugin import Binding, Objective, Pattern, TaskError, hookimpl

Every other module of the ``ocpkit`` package is private: it may change in any release.  The
names below change only as the deprecation policy of docs/api.md says, and :data:`API_VERSION`
tells which contract a running ocpkit offers; a plugin states the range it needs with a
module-level ``ocpkit_api = ">=1.0,<2"`` and the plugins it builds on with
``ocpkit_requires = ("osim",)`` (docs/plugins.md).

The names, by role:

* **hooks** — :data:`hookimpl`, :data:`API_VERSION`;
* **errors** — :class:`OcpkitError` and its kinds;
* **model contract** — :class:`Model`, :class:`Component`, :class:`ModelContext`,
  :class:`NodeData`, :class:`Output`, :class:`Variable`, :class:`Pattern`, :class:`Merger`;
* **options** — :class:`Option`, :data:`REQUIRED`, :func:`declare`, :func:`options_of`: the
  options a factory takes, derived from its signature and numpydoc, declared where those
  cannot say it;
* **terms and transcriptions** — :class:`Objective`, :class:`Constraint`, :class:`Binding`,
  :class:`Problem`, :class:`Layout`, :class:`DerivativeStencil`, :class:`Tracked`,
  :class:`Transcription`, :class:`NLP`, :func:`select_nodes`, :func:`select_names`;
* **data** — the data folder (:func:`data_dir`, :func:`data_file`), tracking data
  (:class:`TrackingData`, :func:`read_tracking`, …);
* **results** — :class:`Result` and its typed parts (:class:`SolverStats`, :class:`Stage`,
  :class:`Tracking`, :class:`Provenance`, :class:`Iterate`), :func:`model_for`, atomic
  writes, :class:`Section`, figures and animations, a running solve's iterate (:func:`read_iterate`);
* **3-D scenes** — :class:`Scene` and its parts, :func:`scene_for` (hook ``ocpkit_scene``);
* **generated C** — :func:`load_kernels` and the hash-keyed cache;
* **running** — tasks, guesses, pipelines, pipeline commands;
* **testing** — the derivative checks, samplers and Hypothesis strategies of
  :mod:`ocpkit.testing` (the strategies are imported when first asked for, so that this module
  works without Hypothesis installed).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from . import hookimpl
from .animate import animation_writer, save_animation
from .cbuild import (
    CFLAGS,
    BuildError,
    cache_root,
    compiler,
    cpu_key,
    discard,
    ensure_cache_dir,
    first_error_line,
    kernels_disabled,
    load_kernels,
    optional_kernel,
    record_hash,
    verified,
)
from .commands import pipeline_command
from .data import data_dir, data_file
from .errors import BoundsError, OcpkitError, PluginError, ResultError, SymbolicError, TaskError
from .exits import run_command
from .guess import initial_guess, resample_times
from .hookspecs import API_VERSION
from .model import Component, Model, ModelContext, ModelError, NodeData, Output
from .options import REQUIRED, Option, declare, options_of
from .pipeline import find_pipeline, load_pipeline, run_pipeline
from .plotting import pyplot, save_png
from .plugins import load_model, make, override, toml_files
from .postprocess import model_for
from .problem import Binding, Constraint, DerivativeStencil, Layout, Objective, Problem, Tracked
from .hookspecs import Section
from .report import write_report
from .results import Result, atomic_path, atomic_write_bytes, ensure_writable_dir
from .resultparts import Iterate, Provenance, SolverStats, Stage, StageStart, TermAgreement, Tracking
from .scene import Arrow, BodyPoint, MeshFile, Scene, SceneBody, Shape, quaternions, scene_for
from .snapshots import read_iterate
from .selection import select_names, select_nodes, select_points
from .sparse import Merger, Pattern
from .task import DEFAULT_DURATION, Task, build_task, load_task
from .testing import (
    CheckReport,
    check_constraint,
    check_hessian,
    check_model,
    check_model_hessian,
    check_nlp,
    check_objective,
    check_output,
    check_term_hessian,
    control_box,
    sample_nodes,
    sample_point,
    state_box,
    xdot_box,
)
from .tracking import DataError, Scalar, TrackingData, data_error, interp_extrap, not_utf8, read_tracking, short_repr
from .tracking import Variable as DataSeries
from .transcription import NLP, Transcription
from .variables import Variable

if TYPE_CHECKING:  # imported on first use (module __getattr__ below), named here for the checkers
    from .symbolic import (
        SymbolicComponent,
        SymbolicConstraint,
        SymbolicObjective,
        mechanics_component,
        logaddexp,
        logistic,
        mechanics_model,
        ramp2,
    )
    from .testing.strategies import controls, node_batches, nlp_points, state_derivatives, states, vectors

__all__ = [
    # hooks
    "API_VERSION",
    "hookimpl",
    "toml_files",
    # errors
    "OcpkitError",
    "PluginError",
    "TaskError",
    "BoundsError",
    "ResultError",
    "ModelError",
    "DataError",
    "BuildError",
    # model contract
    "Model",
    "Component",
    "ModelContext",
    "NodeData",
    "Output",
    "Variable",
    "Pattern",
    "Merger",
    "load_model",
    "make",
    "override",
    # terms and transcriptions
    "Objective",
    "Constraint",
    "Binding",
    "Problem",
    "Layout",
    "DerivativeStencil",
    "Tracked",
    "Transcription",
    "NLP",
    "select_nodes",
    "select_names",
    "select_points",
    # data
    "data_dir",
    "data_file",
    "TrackingData",
    "DataSeries",
    "Scalar",
    "read_tracking",
    "data_error",
    "not_utf8",
    "short_repr",
    "interp_extrap",
    # results
    "Result",
    "SolverStats",
    "Stage",
    "StageStart",
    "Tracking",
    "TermAgreement",
    "Provenance",
    "Iterate",
    "model_for",
    "atomic_path",
    "atomic_write_bytes",
    "ensure_writable_dir",
    "Section",
    "write_report",
    "pyplot",
    "save_png",
    "animation_writer",
    "save_animation",
    "read_iterate",
    # 3-D scenes
    "Scene",
    "SceneBody",
    "Shape",
    "MeshFile",
    "BodyPoint",
    "Arrow",
    "scene_for",
    "quaternions",
    # generated C
    "load_kernels",
    "kernels_disabled",
    "optional_kernel",
    "cache_root",
    "compiler",
    "first_error_line",
    "CFLAGS",
    "cpu_key",
    "discard",
    "ensure_cache_dir",
    "record_hash",
    "verified",
    # options of factories
    "Option",
    "REQUIRED",
    "declare",
    "options_of",
    # running
    "Task",
    "load_task",
    "build_task",
    "DEFAULT_DURATION",
    "initial_guess",
    "resample_times",
    "find_pipeline",
    "load_pipeline",
    "run_pipeline",
    "pipeline_command",
    "run_command",
    # testing
    "CheckReport",
    "check_model",
    "check_output",
    "check_objective",
    "check_constraint",
    "check_nlp",
    "sample_nodes",
    "sample_point",
    "state_box",
    "control_box",
    "xdot_box",
    "states",
    "controls",
    "state_derivatives",
    "node_batches",
    "nlp_points",
    "vectors",
    "check_hessian",
    "check_model_hessian",
    "check_term_hessian",
    # symbolic layer
    "SymbolicComponent",
    "SymbolicObjective",
    "SymbolicConstraint",
    "SymbolicError",
    "mechanics_model",
    "mechanics_component",
    "ramp2",
    "logistic",
    "logaddexp",
]

_STRATEGIES = ("states", "controls", "state_derivatives", "node_batches", "nlp_points", "vectors")
#: the symbolic layer imports SymPy: its names are imported on first use too (``ocpkit --help``
#: and models without SymPy expressions never import it)
_SYMBOLIC = (
    "SymbolicComponent",
    "SymbolicObjective",
    "SymbolicConstraint",
    "mechanics_model",
    "mechanics_component",
    "ramp2",
    "logistic",
    "logaddexp",
)


def __getattr__(name: str):
    if name in _STRATEGIES:  # Hypothesis strategies, imported on first use
        from .testing import strategies

        return getattr(strategies, name)
    if name in _SYMBOLIC:
        from . import symbolic

        return getattr(symbolic, name)
    raise AttributeError(f"module 'ocpkit.plugin' has no attribute {name!r}")
