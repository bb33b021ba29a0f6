"""OpenSim model reader and generated C multibody dynamics for ocpkit.

The names below are imported on first use (PEP 562), so that loading the plugin (every
``ocpkit`` command, ``--help`` included) does not import SymPy.
"""

from __future__ import annotations

import importlib

_LAZY = {
    "CoupledCoordinate": ".osim",
    "OsimError": ".osim",
    "OsimModel": ".osim",
    "read_osim": ".osim",
    "BuildError": ".build",
    "Skeleton": ".multibody",
}

__all__ = ["CoupledCoordinate", "OsimError", "OsimModel", "read_osim", "BuildError", "Skeleton"]


def __getattr__(name: str):
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name], __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
