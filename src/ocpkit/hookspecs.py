"""Hook specifications: what a plugin can add to ocpkit.

Every hook returns a mapping ``name → factory``.  Plugins are found through the entry-point
group ``ocpkit`` (the built-in plugins use it too) and implement hooks with
:data:`ocpkit.hookimpl`::

    from ocpkit import hookimpl

    @hookimpl
    def ocpkit_objectives():
        return {"my-term": MyTerm}
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable

import pluggy

hookspec = pluggy.HookspecMarker("ocpkit")


@hookspec
def ocpkit_models() -> dict[str, Callable[..., "object"]]:
    """Models by name: ``factory(**options) -> ocpkit.Model``."""


@hookspec
def ocpkit_components() -> dict[str, Callable[..., "object"]]:
    """Model components by name: ``factory(**options) -> ocpkit.Component``."""


@hookspec
def ocpkit_objectives() -> dict[str, Callable[..., "object"]]:
    """Objective terms by name: ``factory(**options) -> ocpkit.Objective``."""


@hookspec
def ocpkit_constraints() -> dict[str, Callable[..., "object"]]:
    """Constraints by name: ``factory(**options) -> ocpkit.Constraint``."""


@hookspec
def ocpkit_transcriptions() -> dict[str, Callable[..., "object"]]:
    """Transcriptions by name: ``factory(**options) -> ocpkit.Transcription``."""


@hookspec
def ocpkit_tasks() -> dict[str, Path]:
    """Built-in task files (TOML) by name, runnable with ``ocpkit solve NAME``."""
