"""OpenSim Moco's example3DWalking (torque- and muscle-driven tracking) vs ocpkit's moco3d tasks.

Moco's problems are built through the opensim Python API as ``example3DWalking.cpp`` builds
them (opensim-core, ``OpenSim/Examples/Moco/example3DWalking/``): the model with the expression
forces, the contact spheres raised by 2 cm and their forces; MocoTrack of the coordinates and
their derivatives (global weight 0.05, pelvis_ty 0, its speed 0.1), control effort 0.1, the
MocoContactTrackingGoal of both feet (weight 5e-3, grf_walk.xml), the initial-state window,
the mtp bounds, t in [0.48, 1.61] s, mesh interval 0.02 s, LGR-3, Bordalba 2023, tolerances
1e-2 / 1e-4; the muscle-driven study (DeGrooteFregly2016, rigid tendons, no passive fibre
force, active width × 1.5, FunctionBasedPaths, periodicity) starts from the torque-driven
solution with zero controls.  ocpkit solves its tasks ``moco3d-torque`` and ``moco3d-muscle``
(the second from the first's solution).  Printed per solve: wall and CPU time, iterations,
objective, RMS errors against the references (rotational coordinates in degrees, GRF of both
feet in N) and the wall-time ratio.

    .venv/bin/python benchmarks/moco_3d.py [--ocpkit-only] [--moco-only]
        [--studies torque,muscle] [--moco-max-iter N] [--moco-threads N] [--transcription radau3]
        [--moco-dir DIR] [--moco-resume DIR/moco_torque_solution.sto --moco-prior JSON]
        [--moco-output-interval N] [--json FILE]

Moco may run for hours on a small machine; ``--moco-max-iter`` caps its iterations (a capped
solve is reported as not converged, with the figures it reached, and its ratio is then a lower
bound).  ``--moco-threads`` sets the threads of Moco's parallel evaluation (default: Moco's own,
one per core; ocpkit's solve is one process on one core).  A capped solve can be continued:
``--moco-resume`` starts the first study from the solution file it wrote into ``--moco-dir``,
and ``--moco-prior`` (its ``--json`` figures, or report.py's data file) makes the printed row
the sum of both legs.  Moco writes its files into ``--moco-dir`` (default: a temporary
folder), not into the repository; ``--moco-output-interval N`` makes it write its iterate there
every N iterations too.  Deleting the ``delete_this_to_stop_optimization*.txt`` file Moco puts
there stops its solve at the next iteration, which then is reported like a capped one.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
T0, T1 = 0.48, 1.61
SPHERES = (
    "contactHeel",
    "contactLateralRearfoot",
    "contactLateralMidfoot",
    "contactMedialMidfoot",
    "contactLateralToe",
    "contactMedialToe",
)
GRF = [f"ground_force_{s}_v{c}" for s in "rl" for c in "xyz"]
TRANSLATIONS = ("pelvis_tx", "pelvis_ty", "pelvis_tz")


def _data_dir() -> Path:
    try:
        from ocpkit.data import data_dir
    except ImportError:
        sys.path.insert(0, str(ROOT / "src"))
        from ocpkit.data import data_dir
    return data_dir() / "moco3d"


def reference():
    """(time, {coordinate: (n,)} in rad/m), (time, {grf label: (n,)} in N)."""
    sys.path.insert(0, str(ROOT / "plugins"))
    from ocpkit_osim.storage import coordinate_name, read_storage

    d = _data_dir()
    c = read_storage(d / "coordinates.sto")
    g = read_storage(d / "grf_walk.mot")
    return ((c.time, {coordinate_name(k): v for k, v in c.columns.items()}), (g.time, {k: g.columns[k] for k in GRF}))


def errors(t, q: dict, tg, grf: dict) -> dict:
    """RMS errors at the solution's time points: rotational coordinates (deg), GRF (N)."""
    (tc, cref), (tr, gref) = reference()
    names = [n for n in q if n in cref and n not in TRANSLATIONS and not n.endswith("_beta")]
    rot = np.sqrt(np.mean([(np.interp(t, tc, cref[n]) - q[n]) ** 2 for n in names]))
    gr = np.sqrt(np.mean([(np.interp(tg, tr, gref[n]) - grf[n]) ** 2 for n in GRF]))
    return {"coord_rms_deg": float(np.degrees(rot)), "grf_rms_N": float(gr), "n_coords": len(names)}


# -- Moco ----------------------------------------------------------------------------------
def _moco_base_model(osim):
    d = _data_dir()
    model = osim.Model(str(d / "subject_walk_scaled.osim"))
    model.initSystem()
    for m in model.getComponentsList():
        mm = osim.Millard2012EquilibriumMuscle.safeDownCast(m)
        if mm is not None:
            mm.setMinimumActivation(0.0)
            mm.setMinControl(0.0)
    efs = osim.ForceSet(str(d / "subject_walk_scaled_ExpressionBasedCoordinateForceSet.xml"))
    for i in range(efs.getSize()):
        model.addComponent(efs.get(i).clone())
    cgs = osim.ContactGeometrySet(str(d / "subject_walk_scaled_ContactGeometrySet.xml"))
    for i in range(cgs.getSize()):
        g = cgs.get(i).clone()
        if g.getName() != "floor":
            loc = g.get_location()
            g.set_location(osim.Vec3(loc.get(0), loc.get(1) + 0.02, loc.get(2)))
        model.addContactGeometry(g)
    cfs = osim.ForceSet(str(d / "subject_walk_scaled_ContactForceSet.xml"))
    for i in range(cfs.getSize()):
        model.addComponent(cfs.get(i).clone())
    model.finalizeConnections()
    return model


def _vec(osim, items):
    v = osim.StdVectorString()
    for s in items:
        v.append(s)
    return v


def run_moco(
    study: str,
    max_iter: int,
    work: Path,
    guess_file: str | None = None,
    threads: int | None = None,
    resume: str | None = None,
    output_interval: int = 0,
) -> dict:
    """Moco's solve of one study ('torque' or 'muscle'); returns the figures.

    ``resume``: a Moco solution file of this same study (e.g. the ``moco_<study>_solution.sto``
    a capped solve wrote) to start from, states and controls as they are.
    ``output_interval``: Moco's ``output_interval``; > 0 writes the iterate into ``work`` every
    so many iterations (Moco's own file names), so a long solve leaves its progress on disk.
    """
    import opensim as osim

    d = _data_dir()
    cwd = os.getcwd()
    os.chdir(work)
    try:
        osim.Logger.setLevelString("error")
        model = _moco_base_model(osim)
        muscle = study == "muscle"
        if not muscle:
            for side in "lr":
                ca = osim.CoordinateActuator(f"mtp_angle_{side}")
                ca.setName(f"mtp_angle_{side}_actuator")
                ca.setOptimalForce(10)
                ca.setMinControl(-1.0)
                ca.setMaxControl(1.0)
                model.addForce(ca)
        model.initSystem()
        mp = osim.ModelProcessor(model)
        if muscle:
            mp.append(osim.ModOpIgnoreTendonCompliance())
            mp.append(osim.ModOpReplaceMusclesWithDeGrooteFregly2016())
            mp.append(osim.ModOpIgnorePassiveFiberForcesDGF())
            mp.append(osim.ModOpScaleActiveFiberForceCurveWidthDGF(1.5))
            mp.append(
                osim.ModOpReplacePathsWithFunctionBasedPaths(str(d / "subject_walk_scaled_FunctionBasedPathSet.xml"))
            )
        else:
            mp.append(osim.ModOpRemoveMuscles())
            mp.append(osim.ModOpAddReserves(500, 1.0, True, True))
        tp = osim.TableProcessor(str(d / "coordinates.sto"))
        tp.append(osim.TabOpUseAbsoluteStateNames())
        tp.append(osim.TabOpAppendCoupledCoordinateValues())
        tp.append(osim.TabOpAppendCoordinateValueDerivativesAsSpeeds())
        track = osim.MocoTrack()
        track.setName(f"{study}_driven_tracking")
        track.setModel(mp)
        track.setStatesReference(tp)
        track.set_states_global_tracking_weight(0.05)
        track.set_control_effort_weight(0.1)
        track.set_allow_unused_references(True)
        track.set_track_reference_position_derivatives(True)
        track.set_initial_time(T0)
        track.set_final_time(T1)
        track.set_mesh_interval(0.02)
        ws = osim.MocoWeightSet()
        ws.cloneAndAppend(osim.MocoWeight("/jointset/ground_pelvis/pelvis_ty/value", 0.0))
        ws.cloneAndAppend(osim.MocoWeight("/jointset/ground_pelvis/pelvis_ty/speed", 0.1))
        track.set_states_weight_set(ws)
        mstudy = track.initialize()
        problem = mstudy.updProblem()
        problem.setStateInfoPattern("/jointset/mtp_.*/value", [-1.0, 1.0], [], [])
        problem.setStateInfoPattern("/jointset/mtp_.*/speed", [-20.0, 20.0], [], [])
        ct = osim.MocoContactTrackingGoal("grf_tracking", 5e-3)
        ct.setExternalLoadsFile(str(d / "grf_walk.xml"))
        for side, ext in (("r", "Right_GRF"), ("l", "Left_GRF")):
            grp = osim.MocoContactTrackingGoalGroup(
                _vec(osim, [f"/{s}_{side}" for s in SPHERES]), ext, _vec(osim, [f"/bodyset/toes_{side}"])
            )
            ct.addContactGroup(grp)
        problem.addGoal(ct)
        upd = tp.process(model)
        idx = int(upd.getNearestRowIndexForTime(T0))
        for lab in upd.getColumnLabels():
            v = upd.getDependentColumn(lab).to_numpy()[idx]
            w = 0.1 if "/speed" in lab else 0.05
            problem.setStateInfo(lab, [], [v - w, v + w])
        if muscle:
            per = osim.MocoPeriodicityGoal("periodicity")
            for c in model.getComponentsList():
                co = osim.Coordinate.safeDownCast(c)
                if co is None:
                    continue
                if co.getName().endswith("_beta"):
                    continue
                sv = co.getStateVariableNames()
                if not co.getName().endswith("_tx"):
                    per.addStatePair(osim.MocoPeriodicityGoalPair(sv.get(0)))
                per.addStatePair(osim.MocoPeriodicityGoalPair(sv.get(1)))
            pm = mp.process()
            pm.initSystem()
            for c in pm.getComponentsList():
                mu = osim.Muscle.safeDownCast(c)
                if mu is not None:
                    per.addStatePair(osim.MocoPeriodicityGoalPair(mu.getStateVariableNames().get(0)))
                    per.addControlPair(osim.MocoPeriodicityGoalPair(mu.getAbsolutePathString()))
                    continue
                ca = osim.CoordinateActuator.safeDownCast(c)
                if ca is not None:
                    per.addControlPair(osim.MocoPeriodicityGoalPair(ca.getAbsolutePathString()))
            problem.addGoal(per)
        solver = osim.MocoCasADiSolver.safeDownCast(mstudy.updSolver())
        solver.set_transcription_scheme("legendre-gauss-radau-3")
        solver.set_kinematic_constraint_method("Bordalba2023")
        solver.set_optim_convergence_tolerance(1e-2)
        solver.set_optim_constraint_tolerance(1e-4)
        solver.set_optim_max_iterations(int(max_iter))
        if threads is not None:  # Moco's `parallel`: 0 serial, 1 one thread per core, N > 1 N threads
            solver.set_parallel(0 if threads == 1 else int(threads))
        if output_interval > 0:
            solver.set_output_interval(int(output_interval))
        solver.resetProblem(problem)
        guess = solver.createGuess()
        if resume:
            guess = osim.MocoTrajectory(resume)
        elif muscle and guess_file and Path(guess_file).exists():
            ig = osim.MocoTrajectory(guess_file)
            guess.insertStatesTrajectory(ig.exportToStatesTable(), True)
            ctab = guess.exportToControlsTable()
            ctab.updMatrix().setToZero()
            guess.insertControlsTrajectory(ctab, True)
        solver.setGuess(guess)
        c0, t0 = time.process_time(), time.perf_counter()
        sol = mstudy.solve()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        ok = sol.success()
        if not ok:
            sol.unseal()
        out_file = str(work / f"moco_{study}_solution.sto")
        sol.write(out_file)
        t = np.asarray(sol.getTimeMat()).ravel()
        pm = mp.process()
        pm.initSystem()
        q = {}
        cs = pm.getCoordinateSet()
        names = list(sol.getStateNames())
        for i in range(cs.getSize()):
            c = cs.get(i)
            s = c.getStateVariableNames().get(0)
            if s in names:
                q[c.getName()] = np.asarray(sol.getStateMat(s)).ravel()
        tab = osim.createExternalLoadsTableForGait(
            pm, sol, _vec(osim, [f"/{s}_r" for s in SPHERES]), _vec(osim, [f"/{s}_l" for s in SPHERES])
        )
        tg = np.asarray(tab.getIndependentColumn())
        grf = {n: tab.getDependentColumn(n).to_numpy() for n in GRF}
        return {
            "name": f"Moco {study} (CasADi, LGR-3)",
            "threads": threads if threads is not None else os.cpu_count(),
            "wall": wall,
            "cpu": cpu,
            "iterations": sol.getNumIterations(),
            "objective": sol.getObjective(),
            "success": ok,
            "status": sol.getStatus(),
            "file": out_file,
            "resumed_from": Path(resume).name if resume else "",
            **errors(t, q, tg, grf),
        }
    finally:
        os.chdir(cwd)


# -- ocpkit --------------------------------------------------------------------------------
def run_ocpkit(
    study: str,
    transcription: str | None = None,
    guess=None,
    nodes: int | None = None,
    max_iter: int | None = None,
    save: Path | None = None,
    verbose: bool = False,
):
    """ocpkit's solve of ``moco3d-<study>``; returns (figures, result)."""
    sys.path.insert(0, str(ROOT / "plugins"))
    from ocpkit.solver import solve
    from ocpkit.task import load_task
    from ocpkit_moco3d.guess import reference_guess, solution_guess

    over = {}
    if transcription:
        over["transcription"] = transcription
    if nodes:
        over["nodes"] = nodes
    if max_iter:
        over["solver"] = {"max_iter": max_iter}
    c_setup, t_setup = time.process_time(), time.perf_counter()
    task = load_task(f"moco3d-{study}", overrides=over)
    g = reference_guess(task) if guess is None else solution_guess(task, guess)
    setup = time.perf_counter() - t_setup
    opts = dict(task.solver_options)
    if verbose:
        opts["print_level"] = 5
    c0, t0 = time.process_time(), time.perf_counter()
    res = solve(task.problem, task.transcription, opts, guess=g)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    if save is not None:
        res.save(Path(save) / f"moco3d-{study}")
    m, lay = task.problem.model, task.problem.layout
    X, U = res.z[lay.xp], res.z[lay.up]
    t = T0 + lay.times(res.z[lay.param("duration")])
    q = {n: X[:, m.state_names.index(n)] for n in m.meta["coordinates"]}
    y, _ = m.output("grf", X, np.zeros_like(X), U)
    lab = m.outputs["grf"].labels
    grf = {n: y[:, lab.index(n)] for n in GRF}
    return (
        {
            "name": f"ocpkit {study} ({task.transcription.name}, {lay.n_nodes - 1} intervals)",
            "threads": 1,
            "wall": wall,
            "cpu": cpu,
            "setup": setup,
            "setup_cpu": time.process_time() - c_setup - cpu,
            "iterations": res.iterations,
            "objective": res.objective,
            "success": res.success,
            "status": res.status,
            **errors(t, q, t, grf),
        },
        (task, res),
    )


def _table(rows):
    print()
    print(
        f"{'solver':46s} {'wall s':>8s} {'CPU s':>8s} {'iters':>6s} {'objective':>10s} {'ok':>3s} "
        f"{'coord RMS deg':>13s} {'GRF RMS N':>9s}"
    )
    for r in rows:
        print(
            f"{r['name']:46s} {r['wall']:8.1f} {r['cpu']:8.1f} {r['iterations']:6d} {r['objective']:10.4f} "
            f"{'yes' if r['success'] else 'no':>3s} {r['coord_rms_deg']:13.2f} {r['grf_rms_N']:9.1f}",
            flush=True,
        )


def prior_row(path: str, name: str) -> dict:
    """The row called ``name`` in a figures JSON (``{"rows": [...]}``) or in report.py's data file."""
    d = json.loads(Path(path).read_text())
    rows = d.get("rows") or d.get("benchmarks", {}).get("moco_3d_moco", {}).get("figures", {}).get("rows", [])
    for r in rows:
        if r.get("name") == name:
            return r
    raise SystemExit(f"{path}: no row {name!r} (rows: {', '.join(r.get('name', '?') for r in rows) or 'none'})")


def combine_legs(first: dict, second: dict) -> dict:
    """One row for a solve made in two legs (a capped solve, then resumed from its iterate): times
    and iterations summed, the rest from the second leg, both legs kept under ``legs``.  IPOPT's
    restart re-estimates the multipliers and the barrier, so the total is not exactly what one
    uninterrupted solve would have taken."""
    keep = ("wall", "cpu", "iterations", "objective", "success", "status", "coord_rms_deg", "grf_rms_N")
    legs = [{k: leg.get(k) for k in keep} for leg in (first, second)]
    out = dict(second)
    out.update(
        wall=first["wall"] + second["wall"],
        cpu=first["cpu"] + second["cpu"],
        iterations=first["iterations"] + second["iterations"],
        name=second["name"] + ", 2 legs",
        legs=legs,
    )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ocpkit-only", action="store_true", help="skip Moco")
    ap.add_argument("--moco-only", action="store_true", help="skip ocpkit")
    ap.add_argument("--studies", default="torque,muscle")
    ap.add_argument("--moco-max-iter", type=int, default=3000)
    ap.add_argument("--transcription", default=None, help="ocpkit transcription (default: the task's radau3)")
    ap.add_argument("--moco-dir", default=None, help="folder for Moco's files (default: a temporary one)")
    ap.add_argument("--save", default=None, help="folder to save ocpkit's results in")
    ap.add_argument(
        "--torque-result",
        default=None,
        help="a saved ocpkit torque-driven result folder to start the muscle-driven study from",
    )
    ap.add_argument(
        "--moco-resume",
        metavar="FILE",
        default=None,
        help="start Moco's first study from this Moco solution file of the same study (the file a capped "
        "solve wrote into --moco-dir), to continue a capped solve",
    )
    ap.add_argument(
        "--moco-torque-solution",
        metavar="FILE",
        default=None,
        help="with --studies muscle: start Moco's muscle-driven study from this torque-driven Moco solution "
        "(e.g. DIR/moco_torque_solution.sto of an earlier run) instead of solving the torque-driven study first",
    )
    ap.add_argument(
        "--moco-prior",
        metavar="JSON",
        default=None,
        help="with --moco-resume: the figures of the capped solve it continues (this script's --json file, or "
        "benchmarks/report.py's data file); the row printed is then the sum of both legs",
    )
    ap.add_argument("--verbose", action="store_true", help="print IPOPT's iterations of ocpkit's solves")
    ap.add_argument(
        "--moco-threads", type=int, default=None, help="threads of Moco's parallel evaluation (default: one per core)"
    )
    ap.add_argument(
        "--moco-output-interval",
        type=int,
        default=0,
        metavar="N",
        help="write Moco's iterate into --moco-dir every N iterations (Moco's output_interval; default 0: "
        "only the solution at the end)",
    )
    ap.add_argument("--json", metavar="FILE", help="also write the rows as JSON (benchmarks/report.py)")
    args = ap.parse_args(argv)
    studies = [s.strip() for s in args.studies.split(",")]
    rows = []
    try:
        import opensim  # noqa: F401

        have_osim = True
    except ImportError:
        have_osim = False
    if not have_osim:
        print("opensim not installed: Moco part skipped", flush=True)
    if have_osim and not args.ocpkit_only:
        work = Path(args.moco_dir or tempfile.mkdtemp(prefix="moco3d-bench-"))
        work.mkdir(parents=True, exist_ok=True)
        gfile = args.moco_torque_solution
        for s in studies:
            print(f"solving Moco {s}-driven tracking (max {args.moco_max_iter} iterations) ...", flush=True)
            r = run_moco(
                s,
                args.moco_max_iter,
                work,
                gfile,
                args.moco_threads,
                args.moco_resume if s == studies[0] else None,
                args.moco_output_interval,
            )
            gfile = r["file"]
            if args.moco_resume and args.moco_prior and s == studies[0]:
                r = combine_legs(prior_row(args.moco_prior, r["name"]), r)
            rows.append(r)
            _table([r])
    if not args.moco_only:
        prev = None
        if args.torque_result:
            from ocpkit.results import Result

            prev = (None, Result.load(args.torque_result))
        for s in studies:
            print(f"solving ocpkit moco3d-{s} ...", flush=True)
            r, prev = run_ocpkit(
                s, args.transcription, guess=prev[1] if prev else None, save=args.save, verbose=args.verbose
            )
            rows.append(r)
            _table([r])
        tot = [r for r in rows if r["name"].startswith("ocpkit")]
        if tot:
            print(
                f"\nocpkit total: wall {sum(r['wall'] for r in tot):.1f} s, CPU {sum(r['cpu'] for r in tot):.1f} s "
                f"(set-up incl. model build and code generation: {sum(r['setup'] for r in tot):.1f} s wall)"
            )
    _table(rows)
    moco = {r["name"].split()[1]: r for r in rows if r["name"].startswith("Moco")}
    for r in rows:
        if r["name"].startswith("ocpkit") and r["name"].split()[1] in moco:
            mr = moco[r["name"].split()[1]]
            print(
                f"ratio Moco / {r['name']}: wall {mr['wall'] / r['wall']:.1f}x, CPU {mr['cpu'] / r['cpu']:.1f}x"
                + ("" if mr["success"] else " (Moco not converged: a lower bound)")
            )
    if args.json:
        import json

        keep = [{k: v for k, v in r.items() if k != "file"} for r in rows]
        Path(args.json).write_text(json.dumps({"rows": keep}, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
