"""Wall time, iterations and the share of time inside ocpkit's callbacks for each paper task.

Run:  .venv/bin/python benchmarks/tasks.py [--starts 1] [--out /tmp/ocpkit-bench] [--tasks ...]
Runs a pipeline (default the paper's, ``nitschke2020``: standing from N random starts →
straight running → curved running → curved running with clearance; ``--pipeline`` a name or
file) into a fresh folder and prints one line per task from the result files it wrote.
"""
from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

from ocpkit.pipeline import find_pipeline, load_pipeline, run_pipeline
from ocpkit.results import Result


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--starts", type=int, default=1)
    ap.add_argument("--out", default=None)
    ap.add_argument("--tasks", nargs="*", default=None)
    ap.add_argument("--pipeline", default="nitschke2020")
    a = ap.parse_args()
    pl = load_pipeline(find_pipeline(a.pipeline))
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="ocpkit-bench-")) / "paper"
    if out.exists():
        shutil.rmtree(out)
    t0 = time.perf_counter()
    failures = run_pipeline(pl, out, starts=a.starts, quiet=True, tasks=a.tasks)
    total = time.perf_counter() - t0
    print(f"{'task':24s} {'status':>6s} {'iters':>6s} {'wall s':>8s} {'cpu s':>8s} {'callbacks':>9s}")
    for name in pl.names():
        f = out / name / "result.json"
        if not f.exists():
            continue
        r = Result.load(out / name)
        share = r.callback_time / r.wall_time if r.wall_time else 0.0
        print(f"{name:24s} {r.status:6d} {r.iterations:6d} {r.wall_time:8.1f} {r.cpu_time:8.1f} {share:9.1%}")
    for name in pl.names():
        ms = out / name / "multistart.json"
        if ms.exists():
            s = json.loads(ms.read_text())
            toes = sum(1 for r in s["runs"] if r.get("success") and (r.get("metrics") or {}).get("on_toes"))
            print(f"{name} starts: {s['starts']}, converged {s['converged']}, on toes {toes}, "
                  f"CPU sum {s['cpu_time_sum']:.1f} s, mean {s['cpu_time_mean']:.1f} s, "
                  f"iterations mean {s['iterations_mean']:.0f}")
    print(f"pipeline wall time: {total:.1f} s; tasks not converged: {failures}; results in {out}")


if __name__ == "__main__":
    main()
