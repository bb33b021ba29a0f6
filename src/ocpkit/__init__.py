"""ocpkit — musculoskeletal optimal control with implicit dynamics, collocation and IPOPT."""

from __future__ import annotations

import pluggy

hookimpl = pluggy.HookimplMarker("ocpkit")
"""Marker for plugin hook implementations (``@ocpkit.hookimpl``)."""

from .errors import OcpkitError, PluginError, TaskError, BoundsError, ResultError  # noqa: E402
from .variables import Variable  # noqa: E402
from .sparse import Pattern  # noqa: E402
from .model import Component, Model, ModelError, NodeData, Output, ModelContext  # noqa: E402
from .problem import Binding, Constraint, Layout, Objective, Problem, Tracked  # noqa: E402
from .transcription import NLP, Transcription  # noqa: E402
from .plugins import load_model, make, register, registry, unregister  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "hookimpl",
    "OcpkitError",
    "PluginError",
    "TaskError",
    "BoundsError",
    "ResultError",
    "Variable",
    "Pattern",
    "Component",
    "Model",
    "ModelError",
    "NodeData",
    "Output",
    "ModelContext",
    "Binding",
    "Constraint",
    "Layout",
    "Objective",
    "Problem",
    "Tracked",
    "NLP",
    "Transcription",
    "load_model",
    "make",
    "register",
    "registry",
    "unregister",
    "__version__",
]
