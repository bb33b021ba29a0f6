"""Built-in transcriptions: backward Euler (the paper's), midpoint, trapezoid, static,
Hermite–Simpson (Moco's default) and Legendre–Gauss–Radau of degree 3 (docs/transcriptions.md).

Also node-to-node constraints: periodicity with an affine map ``x_N = R·x_0 + t``.
"""

from __future__ import annotations

from ocpkit import hookimpl

from .hermite_simpson import HermiteSimpson
from .radau import Radau3
from .schemes import BackwardEuler, Midpoint, Static, Trapezoid
from .periodic import AffinePeriodicity, TranslationPeriodicity


@hookimpl
def ocpkit_transcriptions():
    return {
        "backward-euler": BackwardEuler,
        "midpoint": Midpoint,
        "trapezoid": Trapezoid,
        "static": Static,
        "hermite-simpson": HermiteSimpson,
        "radau3": Radau3,
    }


@hookimpl
def ocpkit_constraints():
    return {"periodic": AffinePeriodicity, "periodic-translation": TranslationPeriodicity}
