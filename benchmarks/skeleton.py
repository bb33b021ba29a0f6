"""Benchmark of the generated skeleton dynamics of an .osim model versus OpenSim inverse dynamics.

Run: .venv/bin/python benchmarks/skeleton.py [--model PATH|NAME] [--nodes 50] [--use-cache] [--json FILE]
NAME is one of the shared data models (runmad, moco2d, subject_walk_scaled, Rajagopal2016,
RajagopalLaiUhlrich2023, gait2392_thelen, gait2392_millard, gait10dof18musc, Hamner2010); PATH is
relative to the data folder ($OCPKIT_DATA) or absolute.  Generation and compile are timed in a
fresh temporary cache directory; ``--json`` also writes the figures as JSON (benchmarks/report.py
reads them).
"""

import argparse
import json
import os
import shutil
import tempfile
import time

import numpy as np

from ocpkit_osim.multibody import Skeleton
from ocpkit_osim.osim import read_osim

RUNMAD = "runmad/runMaD.osim"  # relative to the data folder ($OCPKIT_DATA)
NAMED = {
    "runmad": "runmad/runMaD.osim",
    "moco2d": "moco2d/2D_gait.osim",
    "subject_walk_scaled": "moco3d/subject_walk_scaled.osim",
    "Rajagopal2016": "osim-models/Rajagopal2016.osim",
    "RajagopalLaiUhlrich2023": "osim-models/RajagopalLaiUhlrich2023.osim",
    "gait2392_thelen": "osim-models/gait2392_thelen2003muscle.osim",
    "gait2392_millard": "osim-models/gait2392_millard2012muscle.osim",
    "gait10dof18musc": "osim-models/gait10dof18musc.osim",
    "Hamner2010": "osim-models/FullBodyModel_Hamner2010_v2_0.osim",
}


def median_time(fn, repeats):
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default=RUNMAD)
    ap.add_argument("--nodes", type=int, default=50)
    ap.add_argument("--repeats", type=int, default=50)
    ap.add_argument(
        "--use-cache",
        action="store_true",
        help="use the default cache (a cached build is reloaded, build times are not shown)",
    )
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    args = ap.parse_args()
    from ocpkit.data import data_file

    args.model = str(data_file(NAMED.get(args.model, args.model)))
    fig = {"model": os.path.basename(args.model), "nodes": args.nodes}
    is_runmad = os.path.basename(args.model) == "runMaD.osim"
    kw = dict(massless_bodies=("talus_r", "talus_l")) if is_runmad else {}
    loaded = ("calcn_r", "toes_r", "calcn_l", "toes_l") if is_runmad else ()
    model = read_osim(args.model, **kw)

    cache = None if args.use_cache else tempfile.mkdtemp(prefix="ocpkit_bench_")
    try:
        t0 = time.perf_counter()
        sk = Skeleton.from_osim(model, loaded_bodies=loaded, cache_dir=cache)
        t_total = time.perf_counter() - t0
        tm = sk.meta.get("timings", {"generate_s": float("nan"), "compile_s": float("nan")})
        dep = [d.name for d in model.dependent_coordinates]
        print(
            f"model: {args.model}  ndof={sk.ndof}  bodies={len(sk.body_names)}  loaded={list(loaded)}"
            + (f"  eliminated (coupled) coordinates={dep}" if dep else "")
        )
        if sk.timings.get("cached"):
            print(
                f"loaded from the cache in {t_total:.2f} s (when built: generation "
                f"{tm['generate_s']:.2f} s, compile {tm['compile_s']:.2f} s)"
            )
        else:
            print(
                f"generation: {tm['generate_s']:.2f} s   compile: {tm['compile_s']:.2f} s   "
                f"(total first build {t_total:.2f} s, {os.cpu_count()} cores)"
            )
        ncfiles = sk.meta["n_tau_groups"] + sk.meta["n_kin_groups"] + 1
        print(f"C size: {sk.meta['c_bytes'] / 1e6:.2f} MB in {ncfiles} .c files; tape nodes {sk.meta['tape_nodes']}")
        nnz = {k: len(v[0]) for k, v in sk.id_pattern.items()}
        dense = {"q": sk.ndof**2, "qdot": sk.ndof**2, "qddot": sk.ndof**2, "wrench": sk.ndof * sk.nwrench}
        print(
            "Jacobian non-zeros: " + ", ".join(f"{k} {nnz[k]}/{dense[k]}" for k in nnz) + f", total {sum(nnz.values())}"
        )
        t0 = time.perf_counter()
        Skeleton.from_osim(model, loaded_bodies=loaded, cache_dir=cache)
        t_reload = time.perf_counter() - t0
        print(f"cached reload: {1e3 * t_reload:.1f} ms")
        fig.update(
            ndof=sk.ndof,
            bodies=len(sk.body_names),
            generate_s=tm["generate_s"],
            compile_s=tm["compile_s"],
            first_build_s=t_total,
            c_mb=sk.meta["c_bytes"] / 1e6,
            c_files=ncfiles,
            tape_nodes=sk.meta["tape_nodes"],
            jacobian_nnz=nnz,
            jacobian_dense=dense,
            reload_ms=1e3 * t_reload,
        )
    finally:
        if cache is not None:
            shutil.rmtree(cache, ignore_errors=True)

    n = args.nodes
    rng = np.random.default_rng(0)
    q = rng.uniform(sk.q_lower, sk.q_upper, (n, sk.ndof))
    qd = rng.uniform(-5, 5, (n, sk.ndof))
    qdd = rng.uniform(-30, 30, (n, sk.ndof))
    w = rng.normal(0, 100, (n, sk.nwrench))
    t_res = median_time(lambda: sk.inverse_dynamics(q, qd, qdd, w), args.repeats) / n * 1e6
    t_jac = median_time(lambda: sk.inverse_dynamics_jacobian(q, qd, qdd, w), args.repeats) / n * 1e6
    print(
        f"residual alone: {t_res:.2f} us/node    residual + all Jacobians: {t_jac:.2f} us/node "
        f"(batched over {n} nodes, median of {args.repeats})"
    )
    t_kin = median_time(lambda: sk.body_kinematics(q, qd, sk.body_names), 10) / n * 1e6
    print(f"body_kinematics (all {len(sk.body_names)} bodies, with Jacobians): {t_kin:.2f} us/node")
    if loaded:
        t_kin4 = median_time(lambda: sk.body_kinematics(q, qd, loaded), 20) / n * 1e6
        print(f"body_kinematics (the {len(loaded)} loaded bodies, with Jacobians): {t_kin4:.2f} us/node")
        fig.update(kinematics_loaded_us=t_kin4, loaded_bodies=len(loaded))
    fig.update(residual_us=t_res, jacobian_us=t_jac, kinematics_all_us=t_kin)

    def dump():
        if args.json:
            with open(args.json, "w") as f:
                json.dump(fig, f, indent=1)
                f.write("\n")

    try:
        import opensim  # noqa: F401
        from ocpkit_osim.opensim_oracle import OpenSimOracle
    except ImportError:
        print("OpenSim not available: no comparison")
        dump()
        return
    tmpd = tempfile.mkdtemp(prefix="ocpkit_bench_osim_")
    try:
        path = os.path.join(tmpd, "skeleton.osim")
        sk.to_osim(path)
        orc = OpenSimOracle(path, sk.coordinate_names, dependent=model.dependent_coordinates)
        osim = orc.osim
        orc.set_state(q[0], qd[0])
        udot = osim.Vector(orc.nu, 0.0)
        for i, k in enumerate(orc.uidx):
            udot.set(k, float(qdd[0, i]))
        reps = 200
        t_os = median_time(lambda: orc.solver.solve(orc.state, udot), reps) * 1e6
        k = [0]

        def full():
            i = k[0] % n
            k[0] += 1
            orc.inverse_dynamics(q[i], qd[i], qdd[i])

        t_os_full = median_time(full, reps) * 1e6
    finally:
        shutil.rmtree(tmpd, ignore_errors=True)
    print(
        f"OpenSim InverseDynamicsSolver: {t_os:.1f} us/call on a realised state, "
        f"{t_os_full:.1f} us/call including setting Q/U + realize"
    )
    print(f"ratio OpenSim/ours (residual): {t_os / t_res:.1f}x (realised), {t_os_full / t_res:.1f}x (with set+realize)")
    fig.update(opensim_realised_us=t_os, opensim_full_us=t_os_full)
    dump()


if __name__ == "__main__":
    main()
