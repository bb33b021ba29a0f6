"""OpenSim Moco's example2DWalking gaitTracking vs ocpkit's ``moco2d-tracking``, in one process.

Builds Moco's MocoTrack problem through the opensim Python API with the example's settings
(coordinates + speeds tracked, 6 Hz low-pass, state weight 1, control effort 10, GRF tracking
weight 1 projected onto the sagittal plane, left/right symmetry, the example's bounds,
MocoCasADiSolver with 50 mesh intervals, IPOPT tolerances 1e-4, max 1000 iterations), solves
it, then solves ocpkit's task (guess: bound midpoints + reference coordinates, as Moco's
``apply_tracked_states_to_guess``) with backward Euler (the task's transcription) and with
Hermite–Simpson (Moco's own transcription here), and prints wall times, iterations, objectives
and the tracking errors of every solution against the (unfiltered) reference data.

    .venv/bin/python benchmarks/moco_2d.py [--skip-moco] [--moco-max-iter N] [--moco-threads N] [--nodes 51]
        [--json FILE]
        [--transcriptions backward-euler,hermite-simpson]

Moco writes its helper files into a temporary folder, not into the repository.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _data_dir() -> Path:
    from ocpkit.data import data_dir

    return data_dir() / "moco2d"


def reference():
    """Unfiltered reference: (time, coords {name: (n,)}), (time, grf {label: (n,)})."""
    from ocpkit_osim.storage import coordinate_name, read_storage

    d = _data_dir()
    c = read_storage(d / "referenceCoordinates.sto")
    g = read_storage(d / "referenceGRF.sto")
    return ((c.time, {coordinate_name(k): v for k, v in c.columns.items()}), (g.time, dict(g.columns)))


ROT = [
    "pelvis_tilt",
    "hip_flexion_l",
    "hip_flexion_r",
    "knee_angle_l",
    "knee_angle_r",
    "ankle_angle_l",
    "ankle_angle_r",
    "lumbar",
]
TRANS = ["pelvis_tx", "pelvis_ty"]
GRF = ["ground_force_r_vx", "ground_force_r_vy", "ground_force_l_vx", "ground_force_l_vy"]


def errors(t, q: dict, tg, grf: dict) -> dict:
    """RMS errors against the reference at the solution's time points."""
    (tc, cref), (tr, gref) = reference()
    rot = np.sqrt(np.mean([(np.interp(t, tc, cref[n]) - q[n]) ** 2 for n in ROT]))
    tra = np.sqrt(np.mean([(np.interp(t, tc, cref[n]) - q[n]) ** 2 for n in TRANS]))
    gr = np.sqrt(np.mean([(np.interp(tg, tr, gref[n]) - grf[n]) ** 2 for n in GRF]))
    return {"coord_rms_deg": float(np.degrees(rot)), "trans_rms_mm": float(1e3 * tra), "grf_rms_N": float(gr)}


def run_moco(max_iter: int = 1000, threads: int | None = None):
    import opensim as osim

    d = _data_dir()
    work = tempfile.mkdtemp(prefix="moco2d-bench-")
    cwd = os.getcwd()
    os.chdir(work)
    try:
        osim.Logger.setLevelString("error")
        pi = np.pi
        track = osim.MocoTrack()
        track.setName("gaitTracking")
        mp = osim.ModelProcessor(str(d / "2D_gait.osim"))
        track.setModel(mp)
        tp = osim.TableProcessor(str(d / "referenceCoordinates.sto"))
        tp.append(osim.TabOpLowPassFilter(6))
        track.setStatesReference(tp)
        track.set_states_global_tracking_weight(1.0)
        track.set_allow_unused_references(True)
        track.set_track_reference_position_derivatives(True)
        track.set_apply_tracked_states_to_guess(True)
        track.set_initial_time(0.0)
        # the example's 0.47008941 s; Moco's filtered table ends 7e-8 s earlier (padding/trimming
        # round-off), which MocoTrack.initialize() rejects, so clip to it
        t_end = float(np.asarray(tp.process().getIndependentColumn())[-1])
        track.set_final_time(min(0.47008941, t_end))
        study = track.initialize()
        problem = study.updProblem()
        sym = osim.MocoPeriodicityGoal("symmetryGoal")
        problem.addGoal(sym)
        model = mp.process()
        model.initSystem()
        swap = lambda s, a, b: s.replace(a, b)  # noqa: E731  (the example's regex_replace)
        cs = model.getCoordinateSet()
        for i in range(cs.getSize()):
            c = cs.get(i)
            nm = c.getName()
            sv = c.getStateVariableNames()
            for k in range(2):
                s = sv.get(k)
                if nm.endswith("_r"):
                    sym.addStatePair(osim.MocoPeriodicityGoalPair(s, swap(s, "_r", "_l")))
                elif nm.endswith("_l"):
                    sym.addStatePair(osim.MocoPeriodicityGoalPair(s, swap(s, "_l", "_r")))
                elif not nm.endswith("_tx"):
                    sym.addStatePair(osim.MocoPeriodicityGoalPair(s, s))
        sym.addStatePair(osim.MocoPeriodicityGoalPair("/jointset/groundPelvis/pelvis_tx/speed"))
        sym.addControlPair(osim.MocoPeriodicityGoalPair("/lumbarAct"))
        ms = model.getMuscles()
        for i in range(ms.getSize()):
            mu = ms.get(i)
            s = mu.getStateVariableNames().get(0)
            if mu.getName().endswith("_r"):
                sym.addStatePair(osim.MocoPeriodicityGoalPair(s, swap(s, "_r", "_l")))
            elif mu.getName().endswith("_l"):
                sym.addStatePair(osim.MocoPeriodicityGoalPair(s, swap(s, "_l", "_r")))
        effort = osim.MocoControlGoal.safeDownCast(problem.updGoal("control_effort"))
        effort.setWeight(10.0)
        contact = osim.MocoContactTrackingGoal("contact", 1.0)
        contact.setExternalLoadsFile(str(d / "referenceGRF.xml"))
        for side, ext in (("r", "Right_GRF"), ("l", "Left_GRF")):
            v = osim.StdVectorString()
            v.append(f"contactHeel_{side}")
            v.append(f"contactFront_{side}")
            contact.addContactGroup(v, ext)
        contact.setProjection("plane")
        contact.setProjectionVector(osim.Vec3(0, 0, 1))
        problem.addGoal(contact)
        deg = pi / 180
        for path, lo, hi in (
            ("groundPelvis/pelvis_tilt", -20 * deg, -10 * deg),
            ("groundPelvis/pelvis_tx", 0.0, 1.0),
            ("groundPelvis/pelvis_ty", 0.75, 1.25),
            ("hip_l/hip_flexion_l", -10 * deg, 60 * deg),
            ("hip_r/hip_flexion_r", -10 * deg, 60 * deg),
            ("knee_l/knee_angle_l", -50 * deg, 0.0),
            ("knee_r/knee_angle_r", -50 * deg, 0.0),
            ("ankle_l/ankle_angle_l", -15 * deg, 25 * deg),
            ("ankle_r/ankle_angle_r", -15 * deg, 25 * deg),
            ("lumbar/lumbar", 0.0, 20 * deg),
        ):
            problem.setStateInfo(f"/jointset/{path}/value", [lo, hi])
        solver = osim.MocoCasADiSolver.safeDownCast(study.updSolver())
        solver.set_num_mesh_intervals(50)
        solver.set_verbosity(0)
        solver.set_optim_solver("ipopt")
        solver.set_optim_convergence_tolerance(1e-4)
        solver.set_optim_constraint_tolerance(1e-4)
        solver.set_optim_max_iterations(int(max_iter))
        if threads is not None:  # Moco's `parallel`: 0 serial, 1 one thread per core, N > 1 N threads
            solver.set_parallel(0 if threads == 1 else int(threads))
        t0 = time.perf_counter()
        sol = study.solve()
        wall = time.perf_counter() - t0
        ok = sol.success()
        if not ok:
            sol.unseal()
        t = np.asarray(sol.getTimeMat()).ravel()
        q = {}
        for i in range(cs.getSize()):
            c = cs.get(i)
            q[c.getName()] = np.asarray(sol.getStateMat(c.getStateVariableNames().get(0))).ravel()
        vr, vl = osim.StdVectorString(), osim.StdVectorString()
        for s in ("contactHeel_r", "contactFront_r"):
            vr.append(s)
        for s in ("contactHeel_l", "contactFront_l"):
            vl.append(s)
        tab = osim.createExternalLoadsTableForGait(model, sol, vr, vl)
        tg = np.asarray(tab.getIndependentColumn())
        grf = {n: tab.getDependentColumn(n).to_numpy() for n in GRF}
        return {
            "name": "Moco (CasADi, Hermite-Simpson)",
            "threads": threads if threads is not None else os.cpu_count(),
            "wall": wall,
            "iterations": sol.getNumIterations(),
            "objective": sol.getObjective(),
            "success": ok,
            "status": sol.getStatus(),
            **errors(t, q, tg, grf),
        }
    finally:
        os.chdir(cwd)


LABELS = {
    "backward-euler": "backward Euler",
    "hermite-simpson": "Hermite-Simpson",
    "radau3": "LGR-3",
    "trapezoid": "trapezoid",
    "midpoint": "midpoint",
}


def run_ocpkit(nodes: int = 51, transcription: str = "backward-euler"):
    try:
        import ocpkit_moco2d  # noqa: F401
    except ImportError:
        sys.path.insert(0, str(ROOT / "plugins"))
    import ocpkit
    from ocpkit.plugins import registry

    if "moco2d" not in registry().names("models"):
        import ocpkit_moco2d.plugin as P

        ocpkit.register(P, name="moco2d-bench")
    from ocpkit.solver import solve
    from ocpkit.task import load_task
    from ocpkit_moco2d.guess import reference_guess

    t_setup = time.perf_counter()
    task = load_task("moco2d-tracking", overrides={"nodes": nodes, "transcription": transcription})
    guess = reference_guess(task)
    setup = time.perf_counter() - t_setup
    t0 = time.perf_counter()
    res = solve(task.problem, task.transcription, task.solver_options, guess=guess)
    wall = time.perf_counter() - t0
    m = task.problem.model
    lay = task.problem.layout
    X, U = res.z[lay.xp], res.z[lay.up]  # every point (nodes, and midpoints for Hermite-Simpson)
    T = res.z[lay.param("duration")]
    t = lay.times(T)
    q = {n: X[:, m.state_names.index(n)] for n in ROT + TRANS}
    y, _ = m.output("grf", X, np.zeros_like(X), U)
    lab = m.outputs["grf"].labels
    grf = {n: y[:, lab.index(n)] for n in GRF}
    return {
        "name": f"ocpkit ({LABELS.get(transcription, transcription)}, {nodes - 1} intervals)",
        "wall": wall,
        "setup": setup,
        "iterations": res.iterations,
        "objective": res.objective,
        "success": res.success,
        "status": res.status,
        **errors(t, q, t, grf),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--skip-moco", action="store_true", help="only ocpkit")
    ap.add_argument("--moco-max-iter", type=int, default=1000)
    ap.add_argument(
        "--moco-threads", type=int, default=None, help="threads of Moco's parallel evaluation (default: one per core)"
    )
    ap.add_argument("--nodes", type=int, default=51)
    ap.add_argument(
        "--transcriptions",
        default="backward-euler,hermite-simpson",
        help="comma-separated ocpkit transcriptions to solve with",
    )
    ap.add_argument("--json", metavar="FILE", help="also write the rows as JSON (benchmarks/report.py)")
    args = ap.parse_args(argv)
    rows = []
    try:
        import opensim  # noqa: F401

        have_osim = True
    except ImportError:
        have_osim = False
    if have_osim and not args.skip_moco:
        print("solving Moco gaitTracking (this takes minutes) ...", flush=True)
        rows.append(run_moco(args.moco_max_iter, args.moco_threads))
    elif not have_osim:
        print("opensim not installed: Moco part skipped", flush=True)
    for tr in args.transcriptions.split(","):
        print(f"solving ocpkit moco2d-tracking ({tr}) ...", flush=True)
        rows.append(run_ocpkit(args.nodes, tr.strip()))
    print()
    print(
        f"{'solver':42s} {'wall s':>8s} {'iters':>6s} {'objective':>10s} {'ok':>3s} "
        f"{'coord RMS deg':>13s} {'pelvis t mm':>11s} {'GRF RMS N':>9s}"
    )
    for r in rows:
        print(
            f"{r['name']:42s} {r['wall']:8.1f} {r['iterations']:6d} {r['objective']:10.4f} "
            f"{'yes' if r['success'] else 'no':>3s} {r['coord_rms_deg']:13.2f} {r['trans_rms_mm']:11.1f} "
            f"{r['grf_rms_N']:9.1f}"
        )
    if rows and rows[0]["name"].startswith("Moco"):
        print()
        for r in rows[1:]:
            print(
                f"wall-time ratio Moco / {r['name']}: {rows[0]['wall'] / r['wall']:.1f}x "
                f"(ocpkit set-up incl. model build {r['setup']:.1f} s not included)"
            )
    if args.json:
        import json

        Path(args.json).write_text(json.dumps({"rows": rows}, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
