"""Built-in transcriptions: backward Euler (the paper's), midpoint, trapezoid, static.

Also node-to-node constraints: periodicity with an affine map ``x_N = R·x_0 + t``.
"""
from __future__ import annotations

from ocpkit import hookimpl

from .schemes import BackwardEuler, Midpoint, Static, Trapezoid
from .periodic import AffinePeriodicity, TranslationPeriodicity


@hookimpl
def ocpkit_transcriptions():
    return {"backward-euler": BackwardEuler, "midpoint": Midpoint, "trapezoid": Trapezoid, "static": Static}


@hookimpl
def ocpkit_constraints():
    return {"periodic": AffinePeriodicity, "periodic-translation": TranslationPeriodicity}
