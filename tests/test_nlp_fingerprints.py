"""benchmarks/nlp_fingerprints.py: the same NLP gives the same line; a last-bit change of one weight does not."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _module():
    spec = importlib.util.spec_from_file_location("nlp_fingerprints", ROOT / "benchmarks" / "nlp_fingerprints.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_a_fingerprint_repeats_and_sees_a_one_ulp_change(monkeypatch):
    fp = _module()
    line = fp.fingerprint("pendulum-swingup")
    assert line == fp.fingerprint("pendulum-swingup")
    assert line.split()[0] == "pendulum-swingup" and " grad " in line and " jac " in line

    load = fp.load_task

    def nudged(name):
        task = load(name)
        w, term = task.problem.objectives[0]
        task.problem.objectives[0] = (np.nextafter(float(w), np.inf), term)
        return task

    monkeypatch.setattr(fp, "load_task", nudged)
    other = fp.fingerprint("pendulum-swingup")
    assert other != line
    # the constraints do not see an objective weight
    assert other.split(" g ")[1] == line.split(" g ")[1]
