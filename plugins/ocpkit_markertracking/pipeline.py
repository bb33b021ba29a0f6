"""The eight marker-tracking simulations in one run (Nitschke et al. 2023).

1. ``standing-marker`` and ``standing-angle``: best of ``starts`` random starts each (N-pose).
2. For each motion (straight running, curved running, v-cut): ``<motion>-marker`` from
   ``standing-marker`` and ``<motion>-angle`` from ``standing-angle``, the two side by side
   (two forked processes); each motion model carries its standing solution's contact-point
   offset (model option ``cp_offset``).
3. Per simulation ``metrics.json`` (RMSE against markers, GRF, IK angles and translations),
   OpenSim files (``opensim/``), figures and ``report.md`` (:mod:`.report`).

Every result goes to ``OUT/<task>/``.  Resume: a task whose ``result.json`` converged is not
solved again; an interrupted or unconverged one continues from its saved iterate.  Ctrl-C stops
the running solves after their current iteration (each saves its iterate) and the run exits
with 130.  A motion that does not converge keeps its best iterate; the others are still solved.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from ocpkit.errors import OcpkitError
from ocpkit.forking import ForkExecutor
from ocpkit.results import RESULT_JSON, Result, atomic_write_bytes, ensure_writable_dir
from ocpkit.run import multistart, run_task
from ocpkit.task import load_task

MOTIONS = ("straight-running", "curved-running", "vcut")
KINDS = ("marker", "angle")
STANDING = tuple(f"standing-{k}" for k in KINDS)
SIMULATIONS = STANDING + tuple(f"{m}-{k}" for m in MOTIONS for k in KINDS)
#: how a motion is started: "data" (standing muscles/controls, the trial's kinematics; the
#: default, see guess.py) or "standing" (the standing solution at every node, the reference's)
GUESSES = ("data", "standing")


def motion_task(name: str, standing: Result):
    """The motion task ``name`` with its standing solution's contact-point offset."""
    off = standing.params.get("cp_offset")
    if off is None:
        raise OcpkitError(f"{name}: the standing result has no parameter cp_offset")
    return load_task(name, overrides={"model_options": {"cp_offset": float(off)}})


def _done(folder: Path) -> Result | None:
    if (folder / RESULT_JSON).exists():
        r = Result.load(folder)
        return r
    return None


def solve_motion(name: str, out: Path, guess: str = "data", quiet: bool = True, log: Path | None = None) -> dict:
    """Solve one motion task into ``out/name`` from ``out/standing-<kind>`` (resuming if possible)."""
    from .guess import data_guess

    kind = name.rsplit("-", 1)[1]
    standing = _done(out / f"standing-{kind}")
    if standing is None:
        raise OcpkitError(f"{name}: no standing-{kind} result in {out}")
    task = motion_task(name, standing)
    prev = _done(out / name)
    if prev is not None and prev.success:
        return {"name": name, "status": prev.status, "reused": True}
    if prev is not None:  # interrupted or not converged: continue from its iterate
        z = prev.z
    elif guess == "data":
        z = data_guess(task, standing)
    else:
        z = standing
    res = run_task(task, out / name, guess=z, quiet=quiet, log=log, handle_sigint=True)
    res.extra["initial_guess"] = "saved iterate" if prev is not None else guess
    res.extra["cp_offset"] = float(standing.params["cp_offset"])
    res.save(out / name)
    return {"name": name, "status": res.status, "iterations": res.iterations, "wall_time": res.wall_time}


def _chain(names: list[str], out: Path, guess: str, quiet: bool) -> list[dict]:
    rows = []
    for n in names:
        row = solve_motion(n, out, guess=guess, quiet=quiet, log=out / n / "progress.log" if quiet else None)
        rows.append(row)
        if row["status"] == -100:
            break
    return rows


def run(
    out: str | Path,
    tasks=None,
    starts: int = 10,
    seed: int = 0,
    guess: str = "data",
    quiet: bool = False,
    workers: int = 2,
    report: bool = True,
) -> int:
    """Run the marker-tracking simulations into ``out``; returns the exit status (0, 1, 130).

    Parameters
    ----------
    out : str or Path
    tasks : list of str, optional
        Only these simulations (their standing results must exist or be selected too).
    starts : int
        Random starts of each standing problem.
    guess : str
        ``data`` or ``standing`` (see :data:`GUESSES`).
    workers : int
        Motions solved side by side (2: the marker and the angle chain).
    """
    if guess not in GUESSES:
        raise OcpkitError(f"markertracking: guess must be one of {GUESSES}; got {guess!r}")
    out = ensure_writable_dir(Path(out))
    sel = list(SIMULATIONS) if not tasks else list(tasks)
    bad = [t for t in sel if t not in SIMULATIONS]
    if bad:
        raise OcpkitError(f"markertracking: unknown simulation {bad[0]!r} (one of {', '.join(SIMULATIONS)})")
    t0 = time.perf_counter()
    times = {}
    for s in STANDING:
        if s not in sel:
            continue
        prev = _done(out / s)
        if prev is not None and prev.success and (out / s / "multistart.json").exists():
            continue
        t1 = time.perf_counter()
        summary = multistart(s, starts, out / s, seed=seed, quiet=quiet)
        times[s] = time.perf_counter() - t1
        if summary["best"] is None:
            print(f"markertracking: {s}: no start converged", file=sys.stderr)
    chains = {k: [f"{m}-{k}" for m in MOTIONS if f"{m}-{k}" in sel] for k in KINDS}
    chains = {k: v for k, v in chains.items() if v}
    interrupted = False
    if chains:
        ex = ForkExecutor(max_workers=max(1, min(workers, len(chains))))
        try:
            futs = {k: ex.submit(_chain, v, out, guess, True) for k, v in chains.items()}
            for k, f in futs.items():
                for row in f.result():
                    interrupted |= row["status"] == -100
                    if not quiet:
                        print(
                            f"[{row['name']}] status {row['status']} {row.get('iterations', '')} iterations "
                            f"{row.get('wall_time', 0.0):.0f} s",
                            file=sys.stderr,
                            flush=True,
                        )
        except KeyboardInterrupt:
            interrupted = True
        finally:
            ex.shutdown(wait=True, cancel_futures=True)
    wall = time.perf_counter() - t0
    summary = {"simulations": sel, "wall_time": wall, "standing_wall_time": times, "guess": guess}
    atomic_write_bytes(out / "pipeline.json", (json.dumps(summary, indent=1) + "\n").encode())
    if interrupted:
        return 130
    if report:
        from .report import write_report

        write_report(out)
    results = [_done(out / s) for s in sel]
    return 0 if all(r is not None and r.success for r in results) else 1
