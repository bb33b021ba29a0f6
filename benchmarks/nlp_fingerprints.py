"""Fingerprints of every built-in task's NLP: one evaluation, hashed, to hold two versions of ocpkit against each other.

Run:  .venv/bin/python benchmarks/nlp_fingerprints.py [--only TASK ...] [--seed 0]

For each built-in task (``ocpkit tasks``; the data a task reads must be in ``$OCPKIT_DATA``)
the script assembles the task's NLP on its own mesh and evaluates it at three seeded random
points within the variable bounds (an infinite bound replaced by the neutral start ± 1,
:func:`ocpkit.guess.initial_guess`), and prints one line: the number of variables and
constraint rows, the first point's objective to the last bit (``repr``) and the first 12 hex
digits of the SHA-256 of the gradients, the constraint values and the Jacobian values at the
three points.

Run it with each version (the same command on the same machine) and compare the listings: a
changed line means the task's NLP changed in some floating-point bit, which is enough to move
the L-BFGS path of the shipped pipelines (their bit-for-bit reproducibility, docs/pipelines.md)
— the cheap check before re-running the pipelines themselves.  A task that cannot be built
(missing data, a missing optional dependency) prints its one-line error instead.
"""

from __future__ import annotations

import argparse
import hashlib

import numpy as np

from ocpkit.errors import OcpkitError
from ocpkit.guess import initial_guess
from ocpkit.plugins import registry
from ocpkit.task import load_task


def _h(a) -> str:
    return hashlib.sha256(np.ascontiguousarray(np.asarray(a, dtype=float)).tobytes()).hexdigest()[:12]


def fingerprint(name: str, seed: int = 0, points: int = 3) -> str:
    """One line: ``name n m objective grad g jac`` of the task's NLP at ``points`` random points.

    Each point is uniform within the variable bounds (an infinite bound replaced by the neutral
    start ± 1): random values exercise every bit of the arithmetic, where a smooth start can hide
    a last-bit change.  The objective printed is that of the first point; the hashes cover all.
    """
    task = load_task(name)
    nlp = task.transcription.assemble(task.problem)
    z0 = initial_guess(nlp)
    lo = np.where(np.isfinite(nlp.lb), nlp.lb, z0 - 1.0)
    hi = np.where(np.isfinite(nlp.ub), nlp.ub, z0 + 1.0)
    rng = np.random.default_rng(seed)
    f, grad, g, jac = [], [], [], []
    for _ in range(points):
        z = lo + (hi - lo) * rng.random(nlp.n)
        f.append(nlp.objective(z))
        grad.append(nlp.gradient(z))
        g.append(nlp.constraints_fn(z))
        jac.append(nlp.jacobian(z))
    return f"{name:30s} n {nlp.n:6d} m {nlp.m:6d}  J {f[0]!r:24s} grad {_h(grad)} g {_h(g)} jac {_h(jac)}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=None, help="these tasks (default: every built-in task)")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    names = a.only or sorted(registry().entries["tasks"])
    for name in names:
        try:
            print(fingerprint(name, a.seed), flush=True)
        except (OcpkitError, ImportError, FileNotFoundError) as e:
            print(f"{name:30s} not built: {e}", flush=True)


if __name__ == "__main__":
    main()
