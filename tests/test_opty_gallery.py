"""benchmarks/opty_gallery.py's own logic (no solve, no opty needed): the summary line, the
same-optimum rule, rows completed after their first part, the one-line exit without opty."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
try:
    import opty_gallery as og
finally:
    sys.path.pop(0)


def _row(name, J_opty, cpu_opty, J_exact, cpu_exact, J_lbfgs=None, cpu_lbfgs=1.0, status=0):
    return {
        "script": name,
        "row": name,
        "summary": {"N": 11, "method": "backward euler"},
        "opty": {"objective": J_opty, "cpu": cpu_opty, "wall": cpu_opty, "status": 0, "iterations": 10},
        "ocpkit": {
            "lbfgs": {
                "objective": J_exact if J_lbfgs is None else J_lbfgs,
                "cpu": cpu_lbfgs,
                "status": 0,
                "iterations": 9,
            },
            "exact": {"objective": J_exact, "cpu": cpu_exact, "status": status, "iterations": 5},
        },
    }


def test_summary_line_counts_and_medians():
    rows = [
        _row("a", 1.0, 2.0, 1.0 + 0.5e-4, 1.0),  # same (|ΔJ| ≤ 1e-4·max(|J|, 1)), 2×
        _row("b", 200.0, 1.0, 200.015, 4.0),  # same relative to |J| = 200 (0.015 ≤ 0.02), 0.25×
        _row("c", 1.0, 6.0, 1.2, 1.0),  # another optimum, 6×
        _row("d", 1.0, 3.0, 1.0, 1.0, status=-1),  # ocpkit did not converge: not the same optimum
        {"script": "e", "skipped": "needs a package that is not on PyPI"},
        {"script": "f", "row": "f", "opty": {"objective": 1.0, "cpu": 1.0}, "ocpkit": {"error": "not mapped"}},
    ]
    line = og.summary(rows)
    assert line == "opty gallery: 4 problems, 2 same optimum, ocpkit faster on 3, median ratio 2.5× (L-BFGS: 2.5×)"
    f = og.figures(rows[1])
    assert f["exact_same"] and f["exact_ratio"] == pytest.approx(0.25)
    assert not og.figures(rows[2])["exact_same"] and not og.figures(rows[3])["exact_same"]


def test_a_rows_complete_version_replaces_its_first_part(tmp_path):
    first = {"script": "s", "row": "s", "opty": {"objective": 1.0}, "ocpkit": {"error": "did not finish"}}
    full = _row("s", 1.0, 1.0, 1.0, 1.0)
    other = _row("s#2", 1.0, 1.0, 1.0, 1.0)
    assert og.complete([first, full, other]) == [full, other]
    p = tmp_path / "rows.jsonl"
    import json

    p.write_text("\n".join(json.dumps(r) for r in (first, full, other)) + "\n")
    assert og.read_rows(p) == [full, other]


def test_the_gallery_order_names_thirty_scripts_and_the_skips_and_restatements_are_among_them():
    names = [n for group in og.GALLERY_ORDER for n in group]
    assert len(names) == len(set(names)) == 30
    assert set(og.SKIP) <= set(names) and set(og.OBJECTIVES) <= set(names)
    assert og.restated("sliding_block", 2) == og.OBJECTIVES["sliding_block"][1]
    assert og.restated("sliding_block", 3) is None and og.restated("drone", 1) is None


def test_without_opty_one_line_and_exit_2(monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "opty", None)  # import opty fails
    assert og.main([]) == 2
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1 and "opty 1.5.0 is not installed" in out[0] and "make bench-setup" in out[0]


def _split(iterations, cb, lin, other, setup=0.0, reg=0):
    cpu = cb + lin + other + setup
    return {
        "iterations": iterations,
        "cpu": cpu,
        "split": {
            "callback_cpu": cb,
            "linear_solver_cpu": lin,
            "ipopt_other_cpu": other,
            "setup_cpu": setup,
            "regularised_iterations": reg,
        },
    }


def test_the_reason_of_a_slower_solve_is_its_largest_measured_part():
    opty = _split(100, 0.1, 0.5, 0.4)  # 10 ms per iteration
    # twice the iterations at the same cost per iteration: the iterations
    why = og.reason(opty, _split(200, 0.2, 1.0, 0.8))
    assert why.startswith("more iterations (200 vs 100)") and "+1 of +1 s" in why
    # the same iterations, the callbacks five times dearer
    why = og.reason(opty, _split(100, 0.5, 0.5, 0.4))
    assert why.startswith("callbacks 5.00 vs 1.00 ms per iteration")
    # fewer iterations but a dearer factorisation with inertia corrections
    why = og.reason(opty, _split(80, 0.08, 1.6, 0.32, reg=60))
    assert why.startswith("linear solver 20.00 vs 5.00 ms per iteration (60 of 80 iterations")
    # set-up outside IPOPT
    assert og.reason(opty, _split(100, 0.1, 0.5, 0.4, setup=0.5)).startswith("ocpkit's set-up")
    # not slower, or no split: no reason
    assert og.reason(opty, _split(50, 0.05, 0.25, 0.2)) is None
    assert og.reason(opty, {"iterations": 10, "cpu": 5.0}) is None


def test_ipopt_timing_reads_the_table_ipopt_writes(tmp_path):
    """IPOPT's own timing and iteration tables, written by a real (tiny) solve, are read back."""
    cyipopt = pytest.importorskip("cyipopt")
    import numpy as np

    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import opty_adapter as oa
    finally:
        sys.path.pop(0)

    class Rosenbrock:
        def objective(self, x):
            return float(100 * (x[1] - x[0] ** 2) ** 2 + (1 - x[0]) ** 2)

        def gradient(self, x):
            return np.array([-400 * x[0] * (x[1] - x[0] ** 2) - 2 * (1 - x[0]), 200 * (x[1] - x[0] ** 2)])

        def constraints(self, x):
            return np.array([x[0] + x[1]])

        def jacobian(self, x):
            return np.array([1.0, 1.0])

        def jacobianstructure(self):
            return np.array([0, 0]), np.array([0, 1])

    p = cyipopt.Problem(n=2, m=1, problem_obj=Rosenbrock(), lb=[-5, -5], ub=[5, 5], cl=[-10.0], cu=[10.0])
    path = str(tmp_path / "ipopt.txt")
    for k, v in dict(oa.ipopt_timing_options(path), hessian_approximation="limited-memory", print_level=0).items():
        p.add_option(k, v)
    x, info = p.solve(np.array([-1.2, 1.0]))
    assert info["status"] == 0
    t = oa.ipopt_timing(path)
    assert set(t) >= {"ipopt_total", "linear_solver", "regularised_iterations", "line_search_trials"}
    assert t["line_search_trials"] >= 1 and t["ipopt_total"] >= t["linear_solver"] >= 0.0
    assert oa.ipopt_timing(str(tmp_path / "missing.txt")) == {}
