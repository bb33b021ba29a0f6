"""matplotlib for files only (Agg backend, nothing displayed), imported when first needed."""

from __future__ import annotations

from pathlib import Path


def pyplot():
    """``matplotlib.pyplot`` with the Agg backend (imported on first use: ``ocpkit --help`` and
    the solvers never import matplotlib)."""
    from .optional import require

    matplotlib = require("matplotlib", "plots", "drawing figures")
    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def save_png(fig, path: str | Path, dpi: int = 110) -> Path:
    """Save ``fig`` as PNG to ``path`` atomically (temporary file + rename) and close it."""
    from .results import atomic_path

    plt = pyplot()
    path = Path(path)
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=dpi, format="png")
    finally:
        plt.close(fig)
    return path
