"""Initial guess of the tracking task as Moco builds it (``apply_tracked_states_to_guess``).

Moco's default guess is the midpoint of every finite bound (activations and excitations 0.505,
the lumbar control 0); MocoTrack then overwrites the tracked states with the reference.
"""

from __future__ import annotations

import numpy as np

from .terms import TrackStorage


def reference_guess(task) -> dict:
    """``{"x", "u", "params"}`` for :func:`ocpkit.solver.solve`: bound midpoints, tracked states
    (and speeds) from the task's ``track-sto`` state references at the node times (and at every
    point, under ``"points"``, for a transcription with interior points)."""
    prob = task.problem
    m = prob.model
    if prob.layout is None:  # binding needs the layout only (no NLP assembly)
        prob.layout = task.transcription.layout(prob)
    lay = prob.layout
    nn = lay.n_points  # the nodes, plus the interior points of Hermite–Simpson or Radau
    xl, xh = m.state_bounds()
    ul, uh = m.control_bounds()
    mid = lambda lo, hi, neu: np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), neu)  # noqa: E731
    x0 = mid(xl, xh, m.neutral_state())
    u0 = mid(ul, uh, m.neutral_controls())
    X = np.tile(x0, (nn, 1))
    U = np.tile(u0, (nn, 1))
    for _, term in prob.objectives:
        if isinstance(term, TrackStorage) and term.output is None:
            b = term.bind(prob)
            X[:, b.sel_x] = b.ref
    out = {
        "x": X[lay.node_points],
        "u": U[lay.node_points],
        "params": {p.name: p.neutral for p in prob.all_parameters()},
    }
    if lay.interior:
        out["points"] = {"tau": lay.tau.copy(), "x": X, "u": U}
    return out
