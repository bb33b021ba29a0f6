"""Initial guess of a motion from its standing solution and the trial's data.

The reference replicates the standing solution at every node (Nitschke et al. 2023); the
motion then has to travel 1.5–1.9 m from a pose with zero speeds, and IPOPT needs thousands of
iterations ("a couple of hours per simulation").  :func:`data_guess` keeps the standing
solution's activations and controls and replaces the kinematics by the trial's:
coordinates from the inverse-kinematics file (speeds by central differences), contact-point
positions from the skeleton's kinematics at those coordinates, each foot's measured GRF spread
evenly over its contact points, and fibre lengths that leave every tendon at its slack length.  It is only a starting point: the tracked data and the
problem are unchanged (docs/markertracking.md).
"""

from __future__ import annotations

import numpy as np

from ocpkit.data import data_file
from ocpkit.guess import initial_guess

from .data import read_trial_csv, trial_path
from .metrics import trial_of
from .terms import UNIT_FACTOR, _window


def data_guess(task, standing, nlp=None) -> np.ndarray:
    """NLP start vector of a motion ``task`` from ``standing`` (a Result) and the trial's data.

    Parameters
    ----------
    task : ocpkit.task.Task
        A built motion task (one node per sample of its trial window).
    standing : ocpkit.results.Result
        The standing solution (its non-kinematic states and its controls are replicated).
    nlp : NLP, optional
        The task's NLP (assembled when None).

    Returns
    -------
    ndarray, shape (n,)
        Clipped to the variable bounds.
    """
    prob = task.problem
    nlp = nlp or task.transcription.assemble(prob)
    lay, m = nlp.layout, prob.model
    z = initial_guess(nlp, standing)
    data, trial, window = trial_of(task)
    start, stop = _window(data, trial, "inverse", window, lay.n_nodes, task.name)
    inv = read_trial_csv(data_file(trial_path(data, trial, "inverse")))
    sk = m.skeleton
    X = z[lay.x].copy()
    names = m.state_names
    q = X[:, [names.index(c) for c in sk.coordinate_names]]
    for j, c in enumerate(sk.coordinate_names):
        typ = "translation" if c in ("pelvis_tx", "pelvis_ty", "pelvis_tz") else "angle"
        hit = [k for k in inv.select(typ) if inv.signals[k].name == c]
        if hit:
            q[:, j] = inv.window(start, stop, hit)[:, 0] / UNIT_FACTOR[inv.signals[hit[0]].unit]
    T = z[lay.params["duration"]]
    h = T / (lay.n_nodes - 1)
    qd = np.gradient(q, h, axis=0)
    for j, c in enumerate(sk.coordinate_names):
        X[:, names.index(c)] = q[:, j]
        X[:, names.index(f"{c}_speed")] = qd[:, j]
    contact = m.component("contact")
    O, R = sk.body_poses(q)
    bi = [sk.body_names.index(b) for b in contact.pbody]
    P = O[:, bi] + np.einsum("nkij,kj->nki", R[:, bi], contact.plocal)  # (n, k, 3)
    meas = read_trial_csv(data_file(trial_path(data, trial, "measured")))
    for side, s in (("right", "r"), ("left", "l")):
        pts = m.meta["feet"][side]
        for a in "xyz":
            col = meas.select("GRF", [f"GRF_{a}_{s}"])
            F = meas.window(start, stop, col)[:, 0] / UNIT_FACTOR[meas.signals[col[0]].unit] / len(pts)
            for p in pts:
                X[:, names.index(f"{p}_F{a}")] = F
    for k, p in enumerate(contact.pnames):
        for j, a in enumerate("xyz"):
            X[:, names.index(f"{p}_{a}")] = P[:, k, j]
    # fibre lengths with every tendon at its slack length (no tendon force): the standing
    # fibre lengths would stretch the tendons of the moving limbs to thousands of N
    mus = m.component("muscles")
    L = mus.paths.evaluate(X[:, mus.i_q], order=0).L
    X[:, mus.i_s] = (L - mus.p.Lslack) / mus.p.Lceopt
    z[lay.x] = X
    return np.clip(z, nlp.lb, nlp.ub)
