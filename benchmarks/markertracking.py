"""Wall time, iterations, objective and RMSEs of the marker-tracking simulations.

Run:  .venv/bin/python benchmarks/markertracking.py --out DIR [--tasks NAME ...] [--starts 10]
                                                   [--guess data|standing] [--report-only]
Runs the marker-tracking pipeline (ocpkit_markertracking.pipeline: standing by marker and by
angle tracking from random starts, then straight running, curved running and the v-cut by both,
each from its standing result) into DIR (resuming what is there), writes DIR/report.md, and
prints one line per simulation from the files it wrote: status, iterations, wall and CPU time,
objective, and the RMSE against the measured markers (mm), the measured GRF (BW%), the
inverse-kinematics angles (deg) and pelvis translations (mm).  The last lines are the
inverse-kinematics marker errors (IK markers against measured ones) of each trial window.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from ocpkit_markertracking.pipeline import GUESSES, SIMULATIONS, run
from ocpkit_markertracking.report import write_report


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--tasks", nargs="*", default=None)
    ap.add_argument("--starts", type=int, default=10)
    ap.add_argument("--guess", choices=GUESSES, default="data")
    ap.add_argument("--report-only", action="store_true")
    a = ap.parse_args()
    out = Path(a.out)
    t0 = time.perf_counter()
    if a.report_only:
        write_report(out)
        status = 0
    else:
        status = run(out, tasks=a.tasks, starts=a.starts, guess=a.guess, quiet=True)
    total = time.perf_counter() - t0
    print(
        f"{'simulation':24s} {'status':>6s} {'iters':>6s} {'wall s':>8s} {'cpu s':>8s} {'objective':>10s} "
        f"{'marker mm':>9s} {'GRF BW%':>8s} {'angle deg':>9s} {'transl mm':>9s}"
    )
    for name in SIMULATIONS:
        f = out / name / "metrics.json"
        if not f.exists():
            continue
        m = json.loads(f.read_text())
        wall = m["wall_time"]
        if "multistart" in m:  # the batch's wall time, not only the best start's
            wall = m["multistart"]["wall_time"]
        print(
            f"{name:24s} {m['status']:6d} {m['iterations']:6d} {wall:8.1f} {m['cpu_time']:8.1f} "
            f"{m['objective']:10.4g} {m['marker_mm']:9.2f} {m['grf_bw_percent']:8.2f} {m['angle_deg']:9.2f} "
            f"{m['translation_mm']:9.2f}"
        )
    rep = (out / "report.md").read_text() if (out / "report.md").exists() else ""
    for line in rep.splitlines():
        if "inverse kinematics |" in line:
            cells = [c.strip() for c in line.strip("|").split("|")]
            print(f"{cells[0]:40s} marker RMSE {cells[5]} mm")
    print(f"total {total:.1f} s (exit status {status})")


if __name__ == "__main__":
    main()
