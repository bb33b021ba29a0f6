"""Where an IPOPT iteration of a paper task spends its time (what dominates the pipeline).

Run:  .venv/bin/python benchmarks/ipopt_split.py GUESS [--task straight-running] [--iters 30]
          [--option KEY=VALUE ...]   (extra IPOPT options, e.g. mumps_pivot_order=2)
          [--log FILE]               (keep IPOPT's and MUMPS's console output)
          [--model-option KEY=VALUE ...]  (model options of the task, e.g. cp_offset=-0.0148)
          [--transcription-option KEY=VALUE ...]  (e.g. derivatives=variables for radau3)
          [--blas LIB]               (load this BLAS globally first: its dgemm_ & co. replace
                                      the ones MUMPS links, e.g. Debian's OpenBLAS)

Which MUMPS runs follows ``OCPKIT_MUMPS`` (:mod:`ocpkit.linsolve`; ``OCPKIT_MUMPS=wheel`` for
the wheel's, the default takes a compatible system MUMPS with the SCOTCH ordering).

GUESS is a result folder to start from (e.g. ``paper-results/straight-running`` or its
``continuation/11`` stage).  Runs ``--iters`` IPOPT iterations of the task with the task's own
options plus ``print_timing_statistics``, captures IPOPT's timing table and prints, per
iteration: the whole algorithm, the linear solver (MUMPS factorisation + back-solves, i.e.
``PDSystemSolverTotal``), its back-solves alone (IPOPT's own factorisation timer stays at 0
with MUMPS), and ocpkit's callbacks
(``Function Evaluations``).  It also prints the KKT size IPOPT reports and, from the iteration
table, how many iterations needed Hessian regularisation (inertia correction), the mean number
of line-search trials and the restoration-phase iterations.  From IPOPT's detailed output
(``file_print_level = 7``, written to a temporary file) it prints the MUMPS ordering used and
the size of the factors (MUMPS ``INFO(9)``, doubles), and it names the BLAS that MUMPS runs on,
with its build configuration (threaded or not).  From MUMPS's own statistics
(``mumps_print_level = 2`` unless ``--option`` sets another) it prints the KKT order and
entries, the ordering MUMPS *effectively* used (``INFOG(7)``: Debian's MUMPS has no METIS, and
``mumps_pivot_order=5`` silently runs SCOTCH), the estimated operations of a factorisation
(``RINFOG(1)``), the entries of the factors (``INFOG(29)``), the delayed pivots and MUMPS's own
timer of each factorisation; ``--log FILE`` keeps the whole console output.
"""

from __future__ import annotations

import argparse
import ctypes
import os
import re
import sys
import tempfile

from ocpkit.linsolve import ORDERINGS, openblas_config
from ocpkit.results import Result
from ocpkit.solver import solve
from ocpkit.task import load_task

ROWS = {
    "OverallAlgorithm": "whole IPOPT algorithm",
    "PDSystemSolverTotal": "linear solver (MUMPS factorisation + solves)",
    "LinearSystemBackSolve": "  of which back-solves",
    "Function Evaluations": "ocpkit callbacks (model, objective, Jacobian)",
}


def parse_value(val: str):
    """A command-line value: int, else float, else the string (TOML-like booleans too)."""
    for conv in (int, float):
        try:
            return conv(val)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(val, val)


def parse_options(pairs: list[str]) -> dict:
    """``["KEY=VALUE", …]`` → dict with :func:`parse_value` values."""
    out = {}
    for kv in pairs:
        key, _, val = kv.partition("=")
        out[key] = parse_value(val)
    return out


def blas_config() -> str:
    """Path and build of each OpenBLAS with plain (unprefixed) symbols mapped into this process:
    the one the IPOPT wheel's MUMPS calls."""
    with open("/proc/self/maps") as f:
        paths = sorted({line.split()[-1] for line in f if "openblas" in line.rsplit("/", 1)[-1]})
    out = []
    for path in paths:
        config, lib = openblas_config(path)
        if lib is not None:
            out.append(f"{path}: {config}, {lib.openblas_get_num_threads()} thread(s)")
    return "; ".join(out) or "no OpenBLAS with plain symbols mapped"


def mumps_stats(text: str) -> None:
    """Print what MUMPS itself reports (``mumps_print_level`` ≥ 2) about its factorisations: the
    KKT order and entries, the ordering it effectively used (INFOG(7): a requested ordering that
    MUMPS was built without falls back silently), the estimated operations (RINFOG(1)), the
    entries of the factors (INFOG(29)), the delayed pivots (INFOG(13)) and its own timer of each
    numerical factorisation."""
    nnz = re.search(r"JOB, N, NNZ =\s+1\s+(\d+)\s+(\d+)", text)
    used = re.findall(r"Ordering option effectively used\s*=\s*(\d+)", text)
    flops = re.findall(r"RINFOG\(1\) Operations during elimination \(estim\)=\s*([\d.]+)D([+-]\d+)", text)
    entries = [int(v) for v in re.findall(r"INFOG\(29\)\s+Number of entries in factors\s*=\s*(\d+)", text)]
    delayed = [int(v) for v in re.findall(r"INFOG\(13\)\s+Number of delayed pivots\s*=\s*(\d+)", text)]
    fact = [float(v) for v in re.findall(r"Elapsed time for factorization\s*=\s*([\d.]+)", text)]
    if not (nnz or used or fact):
        print("MUMPS printed no statistics (mumps_print_level < 2?)")
        return
    if nnz:
        print(f"MUMPS: KKT matrix of order {nnz.group(1)} with {nnz.group(2)} entries (one triangle)")
    if used:
        names = sorted({ORDERINGS.get(int(u), u) for u in used})
        print(f"MUMPS: ordering effectively used (INFOG(7)): {', '.join(names)}")
    if flops:
        print(
            f"MUMPS: estimated operations per factorisation (RINFOG(1)): {float(flops[0][0]) * 10 ** int(flops[0][1]):.3g}"
        )
    if entries:
        print(
            f"MUMPS: entries in the factors (INFOG(29)): {max(entries)}; delayed pivots (INFOG(13)): {max(delayed or [0])}"
        )
    if fact:
        print(
            f"MUMPS: {len(fact)} numerical factorisations, {sum(fact) / len(fact):.2f} s each (MUMPS's own timer, wall)"
        )


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("guess")
    ap.add_argument("--task", default="straight-running")
    ap.add_argument("--iters", type=int, default=30)
    ap.add_argument("--option", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--blas", metavar="LIB", help="a BLAS library to load with global scope before IPOPT")
    ap.add_argument(
        "--log",
        metavar="FILE",
        help="write IPOPT's console output there, with what MUMPS prints itself (mumps_print_level)",
    )
    ap.add_argument(
        "--model-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a model option of the task (e.g. cp_offset=-0.0148 for a marker-tracking motion)",
    )
    ap.add_argument(
        "--transcription-option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a transcription option of the task (e.g. derivatives=variables for radau3)",
    )
    a = ap.parse_args()
    if a.blas:
        ctypes.CDLL(a.blas, mode=ctypes.RTLD_GLOBAL)  # before cyipopt: its symbols win
    mopts = parse_options(a.model_option)
    topts = parse_options(a.transcription_option)
    over: dict = {}
    if mopts:
        over["model_options"] = mopts
    if topts:
        over["transcription_options"] = topts
    task = load_task(a.task, overrides=over or None)
    opts = dict(task.solver_options)
    opts.update(parse_options(a.option))
    # mumps_print_level 2: MUMPS prints its own statistics (the ordering it effectively used,
    # the operations and the entries of each factorisation) to the console, captured below
    opts.setdefault("mumps_print_level", 2)
    opts.update(max_iter=a.iters, print_level=5, print_timing_statistics="yes", sb="yes")
    detail = tempfile.NamedTemporaryFile(suffix=".ipopt", delete=False)
    detail.close()
    opts.update(output_file=detail.name, file_print_level=7)
    with tempfile.TemporaryFile(mode="w+") as tmp:
        sys.stdout.flush()
        saved = os.dup(1)
        os.dup2(tmp.fileno(), 1)  # IPOPT prints from C to file descriptor 1
        try:
            r = solve(task.problem, task.transcription, opts, guess=Result.load(a.guess), task=a.task)
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)
        tmp.seek(0)
        text = tmp.read()
    if a.log:
        with open(a.log, "w") as f:
            f.write(text)
    with open(detail.name) as f:
        more = f.read()
    os.unlink(detail.name)
    n = max(r.iterations, 1)
    for key in (
        "Total number of variables",
        "Total number of equality constraints",
        "Number of nonzeros in equality constraint Jacobian",
    ):
        m = re.search(re.escape(key) + r"\.*:\s*(\d+)", text)
        if m:
            print(f"{key}: {m.group(1)}")
    order = re.search(r"MUMPS used permuting_scaling (\d+) and pivot_order (\d+)", more)
    sizes = [int(v) for v in re.findall(r"INFO\(9\)\) = (\d+)", more)]
    if order:
        print(
            f"MUMPS pivot_order {order.group(2)} (permuting_scaling {order.group(1)}); "
            f"factors {max(sizes) if sizes else 'n/a'} doubles (INFO(9), largest of {len(sizes)} reports)"
        )
    mumps_stats(text)
    ls = r.solver_stats.linear_solver
    print(f"MUMPS: {ls['kind']} {ls['path']}")
    print(f"BLAS: {blas_config()}")
    print(f"{a.task}: {r.iterations} iterations from {a.guess}; seconds per iteration (wall, CPU):")
    for key, label in ROWS.items():
        m = re.search(re.escape(key) + r"\.*:\s*([\d.]+) \(sys:\s*([\d.]+) wall:\s*([\d.]+)\)", text)
        if m:
            cpu = float(m.group(1)) + float(m.group(2))
            print(f"  {label:48s} {float(m.group(3)) / n:8.4f} {cpu / n:8.4f}")
        else:
            print(f"  {label:48s}     n/a (IPOPT printed no {key!r} line)")
    # the iteration table: regularised iterations (lg(rg) given), line-search trials, restoration
    rows = re.findall(r"^\s*\d+(r?)\s+\S+\s+\S+\s+\S+\s+\S+\s+\S+\s+(\S+)\s+\S+\s+\S+\s+(\d+)\s*$", text, re.M)
    if rows:
        reg = sum(1 for _, rg, _ in rows if rg != "-")
        ls = sum(int(t) for _, _, t in rows) / len(rows)
        rest = sum(1 for r_, _, _ in rows if r_)
        print(
            f"iterations with Hessian regularisation {reg}/{len(rows)}, mean line-search trials {ls:.2f}, "
            f"restoration iterations {rest}"
        )


if __name__ == "__main__":
    main()
