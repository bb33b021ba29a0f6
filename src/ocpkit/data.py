"""Where third-party data lives: ``$OCPKIT_DATA``, an explicit argument, or ``../shared/data``."""

from __future__ import annotations

import os
from pathlib import Path

from .errors import OcpkitError


def data_dir(override: str | os.PathLike | None = None, must_exist: bool = True) -> Path:
    """The data folder.

    Order: ``override`` argument, environment variable ``OCPKIT_DATA``, then ``../shared/data``
    seen from the project root (the folder that holds ``pyproject.toml``), then
    ``../shared/data`` seen from the current directory.
    """
    if override is not None:
        p = Path(override).expanduser()
        src = "argument"
    elif os.environ.get("OCPKIT_DATA"):
        p = Path(os.environ["OCPKIT_DATA"]).expanduser()
        src = "OCPKIT_DATA"
    else:
        root = Path(__file__).resolve().parents[2]
        p = root.parent / "shared" / "data"
        src = "default"
        if not p.is_dir():
            p = Path.cwd().parent / "shared" / "data"
    if must_exist and not p.is_dir():
        raise OcpkitError(f"data folder {p} ({src}) does not exist; set OCPKIT_DATA or pass data_dir=")
    return p


def data_file(relative: str | os.PathLike, override: str | os.PathLike | None = None) -> Path:
    """A file inside the data folder (absolute paths pass through); one-line error if missing."""
    rel = Path(relative)
    p = rel if rel.is_absolute() else data_dir(override) / rel
    if not p.is_file():
        raise OcpkitError(f"data file {p} does not exist")
    return p
