"""Solve small built-in tasks one after the other and print iterations, wall time and objective.

Run:  .venv/bin/python benchmarks/small_tasks.py [TASK ...] [--json FILE]

Each TASK (default: double-integrator, pendulum-swingup) is a built-in task or a task file whose
initial guess needs no other task.  It is solved once with ``ocpkit.run.run_task`` into a
temporary folder (the model is built before the clock starts), and one line is printed: IPOPT's
status, iterations, wall time, the share of it inside ocpkit's callbacks, and the objective.
``--json`` also writes the rows as JSON (benchmarks/report.py reads them; its ``--quick`` mode
runs this script on the two default tasks, which take about a second).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from ocpkit.run import run_task
from ocpkit.task import load_task

DEFAULT = ["double-integrator", "pendulum-swingup"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("tasks", nargs="*", default=DEFAULT)
    ap.add_argument("--json", metavar="FILE", help="also write the rows as JSON")
    a = ap.parse_args()
    rows = []
    print(f"{'task':20s} {'status':>6s} {'iters':>6s} {'wall s':>8s} {'callbacks':>9s} {'objective':>14s}")
    with tempfile.TemporaryDirectory(prefix="ocpkit-small-") as tmp:
        for name in a.tasks:
            t0 = time.perf_counter()
            task = load_task(name)
            build = time.perf_counter() - t0
            r = run_task(task, Path(tmp) / Path(name).stem, quiet=True)
            row = {
                "task": Path(name).stem,
                "model": r.model,
                "transcription": r.transcription,
                "nodes": r.n_nodes,
                "status": r.status,
                "success": r.success,
                "iterations": r.iterations,
                "wall_time": r.wall_time,
                "callback_share": r.callback_time / r.wall_time if r.wall_time else 0.0,
                "objective": r.objective,
                "build_time": build,
            }
            rows.append(row)
            print(
                f"{row['task']:20s} {r.status:6d} {r.iterations:6d} {r.wall_time:8.3f} "
                f"{row['callback_share']:9.1%} {r.objective:14.8g}"
            )
    if a.json:
        Path(a.json).write_text(json.dumps({"rows": rows}, indent=1) + "\n")
    return 0 if all(r["success"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
