"""Transcriptions compared on the same task as the mesh is refined.

For every transcription and number of mesh intervals N, solves the task (pendulum swing-up by
default) and prints the objective, IPOPT iterations, CPU and wall time of the solve (process CPU
time, user + system: the figure to compare on a shared machine), the difference to the reference
objective (the finest solution of all: the last transcription at the largest N) and the
observed order of convergence log2(|ΔJ(N)| / |ΔJ(2N)|) between consecutive meshes.

    .venv/bin/python benchmarks/transcriptions.py [--task pendulum-swingup]
        [--schemes backward-euler,hermite-simpson,radau3] [--intervals 10,20,40,80,160]

``--task moco2d-tracking`` solves Moco's 2-D tracking problem instead (minutes per solve; the
guess is the reference kinematics, as in benchmarks/moco_2d.py).
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def solve_one(task_name: str, scheme: str, intervals: int, options: dict | None = None):
    """Solve ``task_name`` with ``scheme`` on ``intervals`` mesh intervals; returns the Result, CPU s and wall s."""
    from ocpkit.solver import solve
    from ocpkit.task import load_task

    task = load_task(task_name, overrides={"transcription": scheme, "nodes": intervals + 1})
    guess = None
    if task_name.startswith("moco2d"):
        try:
            import ocpkit_moco2d  # noqa: F401
        except ImportError:
            sys.path.insert(0, str(ROOT / "plugins"))
        from ocpkit_moco2d.guess import reference_guess

        guess = reference_guess(task)
    opts = dict(task.solver_options, print_level=0)
    opts.update(options or {})
    c0, t0 = time.process_time(), time.perf_counter()
    res = solve(task.problem, task.transcription, opts, guess=guess, handle_sigint=False)
    return res, time.process_time() - c0, time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="pendulum-swingup")
    ap.add_argument("--schemes", default="backward-euler,hermite-simpson,radau3")
    ap.add_argument("--intervals", default="10,20,40,80,160")
    ap.add_argument("--max-iter", type=int, default=None)
    args = ap.parse_args(argv)
    schemes = [s.strip() for s in args.schemes.split(",")]
    meshes = sorted(int(n) for n in args.intervals.split(","))
    opts = {"max_iter": args.max_iter} if args.max_iter else {}
    rows = []
    for s in schemes:
        for n in meshes:
            res, cpu, wall = solve_one(args.task, s, n, opts)
            rows.append(
                {
                    "scheme": s,
                    "N": n,
                    "J": res.objective,
                    "iters": res.iterations,
                    "cpu": cpu,
                    "wall": wall,
                    "ok": res.success,
                    "viol": res.constraint_violation,
                }
            )
            print(
                f"  {s:16s} N={n:4d}  J={res.objective:.10f}  {res.iterations:4d} it  {cpu:6.2f} s CPU  {wall:6.2f} s"
                f"  {'ok' if res.success else 'NOT CONVERGED'}",
                flush=True,
            )
    ref = next(r for r in rows if r["scheme"] == schemes[-1] and r["N"] == meshes[-1])["J"]
    print(f"\ntask {args.task}; reference objective J* = {ref:.10f} ({schemes[-1]}, N = {meshes[-1]})\n")
    print(
        f"{'scheme':16s} {'N':>5s} {'objective':>14s} {'iters':>6s} {'cpu s':>7s} {'wall s':>7s} {'|J - J*|':>10s} {'order':>6s} ok"
    )
    for s in schemes:
        prev = None
        for r in (r for r in rows if r["scheme"] == s):
            d = abs(r["J"] - ref)
            last = r["scheme"] == schemes[-1] and r["N"] == meshes[-1]
            order = ""
            if prev is not None and prev > 0 and d > 0 and not last:
                order = f"{math.log2(prev / d):6.2f}"
            print(
                f"{s:16s} {r['N']:5d} {r['J']:14.10f} {r['iters']:6d} {r['cpu']:7.2f} {r['wall']:7.2f} "
                f"{'—' if last else f'{d:10.2e}':>10s} {order:>6s} {'yes' if r['ok'] else 'no'}"
            )
            prev = d
    return 0


if __name__ == "__main__":
    sys.exit(main())
