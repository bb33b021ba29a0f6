"""L-BFGS against exact Hessians (ocpkit.hessian) on one task: iterations, wall time, objective.

Run:  .venv/bin/python benchmarks/hessian_modes.py TASK [--seeds 0 1 2] [--max-iter N]

TASK is a built-in task or a TOML file whose initial guess needs no other task (e.g. standing,
pendulum-swingup, double-integrator, moco2d-tracking).  With ``--seeds`` a random-guess task is
solved once per seed (standing's 50-start batch uses the same seeds).  Each solve runs in this
process, one after the other, with the task's own IPOPT options and only
``hessian_approximation`` changed.  For a warm-started 50-interval running solve use
``benchmarks/solve_variant.py TASK GUESS --option hessian_approximation=exact``.
"""
from __future__ import annotations

import argparse

from ocpkit.run import prepare_guess
from ocpkit.solver import solve
from ocpkit.task import load_task

MODES = ("limited-memory", "exact")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("task")
    ap.add_argument("--seeds", type=int, nargs="*", default=[None])
    ap.add_argument("--max-iter", type=int)
    a = ap.parse_args()
    print(f"{'task':18s} {'seed':>4s} {'hessian':15s} {'status':>6s} {'iter':>6s} {'wall s':>8s} "
          f"{'hessian s':>9s} {'objective':>14s}")
    totals = {m: [0, 0.0] for m in MODES}
    for seed in a.seeds:
        for mode in MODES:
            task = load_task(a.task)
            guess = prepare_guess(task, seed=seed)
            opts = dict(task.solver_options, hessian_approximation=mode)
            if a.max_iter:
                opts["max_iter"] = a.max_iter
            r = solve(task.problem, task.transcription, opts, guess=guess, handle_sigint=False)
            hs = r.extra["callback_seconds"].get("hessian", 0.0)
            totals[mode][0] += r.iterations
            totals[mode][1] += r.wall_time
            print(f"{a.task:18s} {'' if seed is None else seed:>4} {mode:15s} {r.status:6d} {r.iterations:6d} "
                  f"{r.wall_time:8.2f} {hs:9.2f} {r.objective:14.8g}", flush=True)
    for mode, (it, wall) in totals.items():
        print(f"total {mode:15s} iterations {it}, wall {wall:.1f} s")


if __name__ == "__main__":
    main()
