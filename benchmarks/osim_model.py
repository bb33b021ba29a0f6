"""Per-node cost of the ``osim`` model of Moco's 3-D walking model (subject_walk_scaled).

Builds the model as Moco's muscle-driven 3-D example does (80 DeGrooteFregly2016 muscles with
rigid tendons, passive fibre forces off, active force–length width × 1.5, the
FunctionBasedPathSet, the ExpressionBasedCoordinateForces, 12 contact spheres raised by 2 cm,
reserves) and times ``Model.evaluate`` (residual + every Jacobian, batched over the nodes) at
random states near the default pose; prints the time per node, total and per component.

The whole-model figures are printed with glibc's default malloc settings and again after
:func:`ocpkit.cbuild.tune_malloc` (what :func:`ocpkit.solver.solve` sets up for IPOPT's
callbacks: freed arrays are reused instead of page-faulted in again on every call); the split
by component is measured with the tuned settings.

    .venv/bin/python benchmarks/osim_model.py [--nodes 100] [--repeat 50] [--compliant] [--json FILE]
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def build(compliant: bool = False):
    import ocpkit
    from ocpkit.data import data_dir

    d = data_dir() / "moco3d"
    extra = [
        d / f"subject_walk_scaled_{s}.xml"
        for s in ("FunctionBasedPathSet", "ContactGeometrySet", "ContactForceSet", "ExpressionBasedCoordinateForceSet")
    ]
    return ocpkit.load_model(
        "osim",
        file=str(d / "subject_walk_scaled.osim"),
        extra=[str(e) for e in extra],
        tendon="compliant" if compliant else "rigid",
        ignore_passive_fiber_force=True,
        active_force_width_scale=1.5,
        reserves=1.0,
        sphere_offset=[0, 0.02, 0],
    )


def sample(model, n, rng):
    x0 = model.neutral_state()
    lo, hi = model.state_bounds()
    x = np.clip(x0 + rng.normal(0, 0.1, (n, model.nx)), lo, hi)
    xd = rng.normal(0, 1.0, (n, model.nx))
    ulo, uhi = model.control_bounds()
    u = np.clip(rng.uniform(0, 1, (n, model.nu)), ulo, uhi)
    return x, xd, u


def best(fn, repeat):
    """Best wall time and best CPU time of ``repeat`` calls (s); CPU time is what a loaded
    machine does not inflate by time-slicing."""
    ts, cs = [], []
    for _ in range(repeat):
        c0, t0 = time.process_time(), time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
        cs.append(time.process_time() - c0)
    return min(ts), min(cs)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--nodes", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=50)
    ap.add_argument("--compliant", action="store_true", help="compliant tendons (implicit)")
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON (benchmarks/report.py)")
    a = ap.parse_args(argv)
    fig: dict = {"nodes": a.nodes, "repeat": a.repeat, "components": []}
    t0 = time.perf_counter()
    model = build(a.compliant)
    print(
        f"model {model.name}: nx {model.nx}, nu {model.nu}, nf {model.nf}, Jacobian nnz/node "
        f"{model.pattern.nnz}; muscles {len(model.meta['muscles'])} ({model.meta['tendon']} tendon); "
        f"built in {time.perf_counter() - t0:.1f} s (includes cached code)"
    )
    fig.update(
        model=model.name,
        nx=model.nx,
        nu=model.nu,
        nnz_per_node=int(model.pattern.nnz),
        muscles=len(model.meta["muscles"]),
        tendon=model.meta["tendon"],
    )
    rng = np.random.default_rng(0)
    x, xd, u = sample(model, a.nodes, rng)
    model.evaluate(x, xd, u, jac=True)
    n = a.nodes
    from ocpkit.cbuild import tune_malloc

    for label in ("default malloc", "tuned malloc"):
        if label == "tuned malloc" and not tune_malloc():
            print("[tune_malloc() had no effect]")
            break
        tb, tc = best(lambda: model.evaluate(x, xd, u, jac=True), a.repeat)
        fb, fc = best(lambda: model.evaluate(x, xd, u, jac=False), a.repeat)
        print(f"[{label}]")
        print(
            f"residual + all Jacobians, {n} nodes: {tb * 1e6 / n:.1f} us/node wall, {tc * 1e6 / n:.1f} us/node "
            f"CPU (best of {a.repeat})"
        )
        print(f"residual only,            {n} nodes: {fb * 1e6 / n:.1f} us/node wall, {fc * 1e6 / n:.1f} us/node CPU")
        fig[label.replace(" ", "_")] = {
            "jacobian_wall_us": tb * 1e6 / n,
            "jacobian_cpu_us": tc * 1e6 / n,
            "residual_wall_us": fb * 1e6 / n,
            "residual_cpu_us": fc * 1e6 / n,
        }
    # per component (contributions and residual rows, with Jacobians)
    from ocpkit.model import NodeData

    zeros = {ch: np.zeros((n, d)) for ch, d in model.ctx.channels.items()}
    for c in model.components:

        def run(c=c):
            data = NodeData(x, xd, u, providers=model._providers)
            if c.contribution_patterns():
                c.contribute(data, True)
            if c.residual_names():
                c.residual(data, zeros, True)

        cb, cc = best(run, max(5, a.repeat // 5))
        print(f"  {c.name:<18s} {cb * 1e6 / n:7.1f} us/node wall {cc * 1e6 / n:7.1f} CPU")
        fig["components"].append({"name": c.name, "wall_us": cb * 1e6 / n, "cpu_us": cc * 1e6 / n})
    if a.json:
        import json

        with open(a.json, "w") as fh:
            json.dump(fig, fh, indent=1)
            fh.write("\n")


if __name__ == "__main__":
    main()
