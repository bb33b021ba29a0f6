"""Hypothesis strategies for node variables and NLP vectors, within finite boxes.

See :mod:`ocpkit.testing.sampling` for how infinite bounds become a finite box.
"""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

from .sampling import control_box, nlp_box, state_box, xdot_box


def vectors(lo, hi):
    """1-D float arrays with ``lo[i] ≤ v[i] ≤ hi[i]`` (finite, no NaN, no subnormals)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    elems = [
        st.floats(float(a), float(b), allow_nan=False, allow_infinity=False, allow_subnormal=False)
        for a, b in zip(lo, hi)
    ]
    return st.tuples(*elems).map(lambda t: np.array(t, dtype=float).reshape(lo.size))


def states(model, lower=None, upper=None):
    """States ``(nx,)`` within the model bounds (or ``lower``/``upper``), infinite sides boxed."""
    return vectors(*state_box(model, lower, upper))


def state_derivatives(model):
    """State derivatives ``(nx,)`` in ``±meta["check_xdot_box"]`` (default ±10)."""
    return vectors(*xdot_box(model))


def controls(model, lower=None, upper=None):
    """Controls ``(nu,)`` within the model bounds, infinite sides boxed."""
    return vectors(*control_box(model, lower, upper))


def node_batches(model, n: int):
    """``(x (n, nx), xdot (n, nx), u (n, nu))`` for ``n`` nodes."""

    def stack(rows, k):
        return np.array(rows, dtype=float).reshape(n, k)

    return st.tuples(
        st.lists(states(model), min_size=n, max_size=n).map(lambda r: stack(r, model.nx)),
        st.lists(state_derivatives(model), min_size=n, max_size=n).map(lambda r: stack(r, model.nx)),
        st.lists(controls(model), min_size=n, max_size=n).map(lambda r: stack(r, model.nu)),
    )


def nlp_points(nlp):
    """NLP vectors ``(n,)`` within the NLP bounds (infinite sides boxed)."""
    return vectors(*nlp_box(nlp))
