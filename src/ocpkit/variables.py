"""Named variables with bounds and neutral values."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np


@dataclass(frozen=True)
class Variable:
    """One scalar variable (a state, a control or a problem parameter).

    Parameters
    ----------
    name : str
        Unique name within its kind (states, controls, parameters).
    lower, upper : float
        Default bounds (may be ``-inf``/``inf``).
    neutral : float
        A physically neutral value (used e.g. as the default initial guess).
    unit : str
        Unit, for reports.
    """

    name: str
    lower: float = -np.inf
    upper: float = np.inf
    neutral: float = 0.0
    unit: str = ""


def bounds_arrays(variables: Sequence[Variable]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return ``(lower, upper, neutral)`` arrays of shape ``(len(variables),)``."""
    lo = np.array([v.lower for v in variables], dtype=float)
    hi = np.array([v.upper for v in variables], dtype=float)
    nu = np.array([v.neutral for v in variables], dtype=float)
    return lo, hi, nu


def index_map(variables: Sequence[Variable]) -> dict[str, int]:
    """Map names to positions; raises ``ValueError`` on duplicates."""
    out: dict[str, int] = {}
    for i, v in enumerate(variables):
        if v.name in out:
            raise ValueError(f"duplicate variable name {v.name!r}")
        out[v.name] = i
    return out
