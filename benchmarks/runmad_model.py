"""Speed of the composed runMaD model: residual + all Jacobians for 50 nodes, split by component.

Run:  .venv/bin/python benchmarks/runmad_model.py [--json FILE]
Prints µs per node (median of repeats) for the whole model and for each component's own work
(the skeleton's compiled inverse dynamics and kinematics, muscles, contact, …), the non-zeros of
the model Jacobian per node, and the share of the chain-rule assembly.

The whole-model figures are printed twice: with glibc's default malloc settings, and after
:func:`ocpkit.cbuild.tune_malloc` (what :func:`ocpkit.solver.solve` sets up for IPOPT's
callbacks), where freed arrays are reused instead of page-faulted in again on every call.  The
split is measured with the tuned settings, in CPU time.  Each time is the median wall time of the repeats;
the CPU time (``process_time``) is printed next to it, which is the more stable figure when
other jobs share the cores.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np

import ocpkit
from ocpkit.cbuild import CFLAGS, tune_malloc
from ocpkit.testing import sample_nodes

N_NODES = 50
REPEATS = 30


def timeit(fn, repeats=REPEATS, cpu=False) -> float:
    fn()
    clock = time.process_time if cpu else time.perf_counter
    ts = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        ts.append(clock() - t0)
    return statistics.median(ts)


def whole(m, x, xd, u, label):
    per = 1e6 / N_NODES
    t_res = timeit(lambda: m.evaluate(x, xd, u, jac=False))
    t_jac = timeit(lambda: m.evaluate(x, xd, u, jac=True))
    c_res = timeit(lambda: m.evaluate(x, xd, u, jac=False), cpu=True)
    c_jac = timeit(lambda: m.evaluate(x, xd, u, jac=True), cpu=True)
    print(f"[{label}]")
    print(f"residual only:              {t_res * per:8.1f} µs/node   (CPU {c_res * per:.1f})")
    print(f"residual + all Jacobians:   {t_jac * per:8.1f} µs/node   (CPU {c_jac * per:.1f}; target ≤ 50)")
    return c_jac, {
        "residual_us": t_res * per,
        "residual_cpu_us": c_res * per,
        "jacobian_us": t_jac * per,
        "jacobian_cpu_us": c_jac * per,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON (benchmarks/report.py)")
    args = ap.parse_args()
    t0 = time.perf_counter()
    m = ocpkit.load_model("runmad")
    t_load = time.perf_counter() - t0
    print(
        f"model load (cached build): {time.perf_counter() - t0:.2f} s; C flags: {' '.join(CFLAGS)}"
        " (OCPKIT_PORTABLE=1: without -march=native)"
    )
    x, xd, u = sample_nodes(m, N_NODES, 0)
    print(
        f"states {m.nx}, controls {m.nu}, residuals {m.nf}; Jacobian non-zeros per node: {m.pattern.nnz} "
        f"(x {m.block_pattern('x').nnz}, xdot {m.block_pattern('xdot').nnz}, u {m.block_pattern('u').nnz})"
    )
    _, default = whole(m, x, xd, u, "default malloc")
    tuned = tune_malloc()
    t_jac, tuned_fig = whole(m, x, xd, u, "tuned malloc" if tuned else "tune_malloc() had no effect")
    per = 1e6 / N_NODES
    # split by component (each component's own evaluation on fresh node data)
    parts = {}
    for c in m.components:

        def run(c=c):
            data = m.node_data(x, xd, u)
            if c.contribution_patterns():
                c.contribute(data, True)
            if c.residual_names():
                inputs = {ch: np.zeros((N_NODES, d)) for ch, d in m.ctx.channels.items()}
                c.residual(data, inputs, True)

        parts[c.name] = timeit(run, cpu=True)
    # the skeleton's compiled kinematics is shared by contact and drag; time it on its own
    sk = m.skeleton
    q, qd = x[:, : sk.ndof], x[:, sk.ndof : 2 * sk.ndof]
    t_kin = timeit(lambda: sk.body_kinematics(q, qd, list(sk.loaded_bodies)), cpu=True)
    t_id = timeit(
        lambda: sk.inverse_dynamics_jacobian(q, qd, xd[:, sk.ndof : 2 * sk.ndof], np.zeros((N_NODES, sk.nwrench))),
        cpu=True,
    )
    print("split (CPU µs/node, tuned malloc, each component evaluated alone, residual + Jacobians):")
    for k, v in parts.items():
        print(f"  {k:10s} {v * per:8.1f}")
    print(
        f"  of which compiled inverse dynamics + Jacobians {t_id * per:.1f}, body kinematics + Jacobians "
        f"{t_kin * per:.1f} (used by contact and drag)"
    )
    rest = t_jac - sum(parts.values())
    print(f"  assembly (channels, chain rule, merge) {rest * per:8.1f}")
    if args.json:
        fig = {
            "load_s": t_load,
            "cflags": list(CFLAGS),
            "nodes": N_NODES,
            "nx": m.nx,
            "nu": m.nu,
            "nf": m.nf,
            "nnz": {"all": m.pattern.nnz, **{b: m.block_pattern(b).nnz for b in ("x", "xdot", "u")}},
            "default_malloc": default,
            "tuned_malloc": tuned_fig if tuned else None,
            "split_cpu_us": {k: v * per for k, v in parts.items()},
            "inverse_dynamics_cpu_us": t_id * per,
            "body_kinematics_cpu_us": t_kin * per,
            "assembly_cpu_us": rest * per,
        }
        with open(args.json, "w") as f:
            json.dump(fig, f, indent=1)
            f.write("\n")


if __name__ == "__main__":
    main()
