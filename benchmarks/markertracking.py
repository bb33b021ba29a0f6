"""Wall time, iterations, objective and RMSEs of the marker-tracking simulations.

Run:  .venv/bin/python benchmarks/markertracking.py --out DIR [--tasks NAME ...] [--starts 10]
                                                   [--guess data|standing] [--report-only]
Runs the marker-tracking pipeline (``ocpkit run markertracking``, ocpkit_markertracking.pipeline:
standing by marker and by angle tracking from random starts, then straight running, curved
running and the v-cut by both, each from its standing result) into DIR (resuming what is there),
writes DIR/report.md, and prints one line per simulation from the files it wrote (result.json,
multistart.json, metrics.json): status, iterations, wall and CPU time, objective, and the RMSE
against the measured markers (mm), the measured GRF (BW%), the inverse-kinematics angles (deg)
and pelvis translations (mm).  The last lines are the inverse-kinematics marker errors (IK
markers against measured ones) of each trial window, from report.md.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from ocpkit_markertracking.pipeline import GUESSES, SIMULATIONS, run
from ocpkit_markertracking.report import write_report


def _read(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (FileNotFoundError, json.JSONDecodeError):
        return {}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("--tasks", nargs="*", default=None)
    ap.add_argument("--starts", type=int, default=None)
    ap.add_argument("--guess", choices=GUESSES, default=None)
    ap.add_argument("--report-only", action="store_true")
    a = ap.parse_args()
    out = Path(a.out)
    t0 = time.perf_counter()
    if a.report_only:
        write_report(out)
        status = 0
    else:
        resume = out.exists() and any(out.iterdir())
        try:
            status = run(out, tasks=a.tasks, starts=a.starts, guess=a.guess, resume=resume, quiet=True)
        except KeyboardInterrupt:
            status = 130
    total = time.perf_counter() - t0
    print(
        f"{'simulation':24s} {'status':>6s} {'iters':>6s} {'wall s':>8s} {'cpu s':>8s} {'objective':>10s} "
        f"{'marker mm':>9s} {'GRF BW%':>8s} {'angle deg':>9s} {'transl mm':>9s}"
    )
    nan = float("nan")
    for name in SIMULATIONS:
        r = _read(out / name / "result.json")
        if not r:
            continue
        m = _read(out / name / "metrics.json").get("metrics", {})
        wall = r["wall_time"]
        ms = _read(out / name / "multistart.json")
        if ms:  # the batch's wall time, not only the best start's
            wall = ms["wall_time"]
        print(
            f"{name:24s} {r['status']:6d} {r['iterations']:6d} {wall:8.1f} {r.get('cpu_time', nan):8.1f} "
            f"{r['objective']:10.4g} {m.get('rmse_marker_mm', nan):9.2f} {m.get('rmse_grf_bw_percent', nan):8.2f} "
            f"{m.get('rmse_angle_deg', nan):9.2f} {m.get('rmse_translation_mm', nan):9.2f}"
        )
    rep = (out / "report.md").read_text() if (out / "report.md").exists() else ""
    for line in rep.splitlines():
        if "inverse kinematics |" in line:
            cells = [c.strip() for c in line.strip("|").split("|")]
            print(f"{cells[0]:40s} marker RMSE {cells[1]} mm")
    print(f"total {total:.1f} s (exit status {status})")


if __name__ == "__main__":
    main()
