"""Wall time, iterations and the share of time inside ocpkit's callbacks for each paper task.

Run:  .venv/bin/python benchmarks/tasks.py [--starts 1] [--out DIR] [--tasks ...] [--json FILE]

Runs the main job, ``ocpkit paper --out DIR --starts N`` (standing from N random starts →
straight running → curved running, with and without leg clearance), into a fresh folder
(default: a new temporary folder; an existing ``--out`` is replaced), and prints one line per
task from the result files it wrote (:func:`results_table.read_results`).  ``--json`` also
writes those figures as JSON (benchmarks/report.py reads them).
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from results_table import read_results


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--starts", type=int, default=1)
    ap.add_argument("--out", default=None)
    ap.add_argument("--tasks", nargs="*", default=None)
    ap.add_argument("--json", metavar="FILE", help="also write the figures as JSON")
    a = ap.parse_args()
    out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="ocpkit-bench-")) / "paper"
    if out.exists():
        shutil.rmtree(out)
    cmd = [
        str(Path(sys.executable).with_name("ocpkit")),
        "paper",
        "--out",
        str(out),
        "--starts",
        str(a.starts),
        "--quiet",
    ] + (["--tasks", *a.tasks] if a.tasks else [])
    t0 = time.perf_counter()
    rc = subprocess.call(cmd)
    total = time.perf_counter() - t0
    figs = read_results(out)
    figs.update(command=" ".join(["ocpkit", *cmd[1:]]), exit_code=rc, command_wall_time=total, starts=a.starts)
    print(f"{'task':24s} {'status':>6s} {'iters':>6s} {'wall s':>8s} {'cpu s':>8s} {'callbacks':>9s}")
    for r in figs["tasks"]:
        print(
            f"{r['task']:24s} {r['status']:6d} {r['iterations']:6d} {r['wall_time']:8.1f} "
            f"{r['cpu_time']:8.1f} {r['callback_share']:9.1%}"
        )
        ms = r.get("multistart")
        if ms:
            print(
                f"  starts: {ms['starts']}, converged {ms['converged']}, on toes {ms['on_toes']}, "
                f"CPU sum {ms['cpu_time_sum']:.1f} s, iterations mean {ms['iterations_mean']:.0f}"
            )
    print(f"whole command: {total:.1f} s (exit {rc}); results in {out}")
    if a.json:
        Path(a.json).write_text(json.dumps(figs, indent=1) + "\n")
    return 0 if rc in (0, 1) else rc


if __name__ == "__main__":
    sys.exit(main())
