"""Optional dependencies: import one, or fail with a one-line error naming the extra to install."""

from __future__ import annotations

import importlib
from types import ModuleType

from .errors import OcpkitError


class MissingDependency(OcpkitError, ImportError):
    """An optional module is not installed (the message names the extra that provides it)."""


def require(module: str, extra: str, what: str | None = None) -> ModuleType:
    """Import ``module``; without it raise :class:`MissingDependency`, e.g. ``ocpkit: error:
    studies on Dask need the module 'dask' (pip install 'ocpkit[studies]')``.

    Parameters
    ----------
    module : str
        The module to import (``"dask.distributed"``).
    extra : str
        The extra of the ocpkit distribution that installs it (``"studies"``).
    what : str, optional
        What needs it, for the message (default: ``"this command"``).
    """
    try:
        return importlib.import_module(module)
    except ImportError as e:
        top = (e.name or module).split(".")[0]
        raise MissingDependency(
            f"{what or 'this command'} needs the module {top!r} (pip install 'ocpkit[{extra}]')"
        ) from None
