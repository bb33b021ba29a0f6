"""CPU time of one evaluation of each NLP callback of a marker-tracking motion, and its Jacobian's shape.

Run:  .venv/bin/python benchmarks/markertracking_callbacks.py STANDING [--task vcut-marker]
                                                              [--guess data|standing] [--repeat 5]

STANDING is a standing result folder (``standing-marker`` or ``standing-angle`` of the
marker-tracking pipeline): its ``cp_offset`` goes into the motion model, and the guess is
built from it as the pipeline builds it (``data``: :func:`ocpkit_markertracking.guess.data_guess`;
``standing``: the standing solution at every node).  Prints the NLP's size, the CPU seconds of
one objective, gradient, constraint and Jacobian evaluation (mean of ``--repeat``, each
constraint evaluation uncached), the gradient of each objective term and the Jacobian of each
constraint term, the largest number of Jacobian entries in a row and in a free and a fixed
column, and the number of empty rows.  IPOPT's own share of an iteration (MUMPS) is measured by
``benchmarks/ipopt_split.py``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ocpkit.guess import initial_guess
from ocpkit.results import Result
from ocpkit_markertracking.guess import data_guess
from ocpkit_markertracking.pipeline import motion_task


def cpu(fn, repeat: int) -> float:
    """Mean CPU seconds of ``fn()`` over ``repeat`` calls."""
    t = time.process_time()
    for _ in range(repeat):
        fn()
    return (time.process_time() - t) / repeat


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("standing")
    ap.add_argument("--task", default="vcut-marker")
    ap.add_argument("--guess", choices=("data", "standing"), default="data")
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    st = Result.load(Path(a.standing))
    task = motion_task(a.task, st)
    nlp = task.transcription.assemble(task.problem)
    z = data_guess(task, st, nlp) if a.guess == "data" else initial_guess(nlp, st)
    print(
        f"{a.task} from the {a.guess} guess: {nlp.n} variables, {nlp.m} constraints, {nlp.pattern.nnz} Jacobian entries"
    )

    def uncached(f):
        def call():
            nlp._cache_key = None  # every call evaluates (IPOPT's calls hit the cache only for the same z)
            f(z)

        return call

    for name, f in (
        ("objective", nlp.objective),
        ("gradient", nlp.gradient),
        ("constraints", nlp.constraints_fn),
        ("jacobian", nlp.jacobian),
    ):
        print(f"  {name:34s} {cpu(uncached(f), a.repeat):8.4f} s CPU")
    for b in nlp.objectives:
        print(f"  gradient of {b.term.name:22s} {cpu(lambda: b.evaluate(z[b.index], True), a.repeat):8.4f} s CPU")
    for b in nlp.constraints:
        print(f"  jacobian of {b.term.name:22s} {cpu(lambda: b.evaluate(z[b.index], True), a.repeat):8.4f} s CPU")
    r, c = nlp.jacobian_structure()
    rows, cols = np.bincount(r, minlength=nlp.m), np.bincount(c, minlength=nlp.n)
    free = nlp.lb < nlp.ub
    print(
        f"entries per row: max {rows.max()}, empty rows {int((rows == 0).sum())}; per free column: max "
        f"{cols[free].max()}; per fixed column: max {cols[~free].max() if (~free).any() else 0} "
        f"({int((~free).sum())} fixed variables, which IPOPT removes)"
    )


if __name__ == "__main__":
    main()
