"""How the straight-running coarse stage depends on which standing solution starts it.

Run:  .venv/bin/python benchmarks/coarse_from_standing.py STANDING [STANDING ...] [--nodes 11]
          [--duration T0] [--track-scale K] [--advance] [--max-iter 2000] [--option KEY=VALUE ...]

Each STANDING is a standing result folder (e.g. ``paper-results/standing`` for the best of the
multi-start, or ``paper-results/standing/starts/041`` for one start).  For each, the
straight-running task is solved on ``--nodes`` nodes (the first `[continuation]` stage of the
task: tol 1e-2, at most 2000 iterations) from that standing solution replicated, and one line
is printed: the standing objective, then the coarse status, iterations, objective, duration
and wall time.  This is the stage that decides which basin the 50-interval solve starts in.
Variants: ``--duration`` sets the initial duration (task default 1.1 s), ``--track-scale``
multiplies both tracking weights, ``--advance`` moves the replicated standing guess forward at
the prescribed speed (pelvis and contact points, and the pelvis velocities), ``--option`` sets
IPOPT options of the coarse solve (e.g. ``nlp_scaling_max_gradient=10``).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from ipopt_split import parse_options

from ocpkit.results import Result
from ocpkit.run import run_task
from ocpkit.task import find_task, load_task, read_task


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("standing", nargs="+")
    ap.add_argument("--nodes", type=int, default=11)
    ap.add_argument("--max-iter", type=int, default=2000)
    ap.add_argument("--duration", type=float, default=None)
    ap.add_argument("--track-scale", type=float, default=None)
    ap.add_argument("--advance", action="store_true")
    ap.add_argument("--option", action="append", default=[], metavar="KEY=VALUE")
    a = ap.parse_args()
    print(
        f"{'standing result':40s} {'J stand':>10s} {'status':>6s} {'iters':>6s} {'J coarse':>9s} {'T s':>6s} {'wall s':>7s}"
    )
    for ref in a.standing:
        st = Result.load(ref)
        ov = {
            "nodes": a.nodes,
            "continuation": {"nodes": []},
            "solver": {"tol": 1e-2, "max_iter": a.max_iter, **parse_options(a.option)},
        }
        if a.duration is not None:
            ov["duration"] = {"initial": a.duration}
        if a.track_scale is not None:
            spec = read_task(find_task("straight-running"))
            ov["objectives"] = [
                dict(o, weight=o["weight"] * a.track_scale) if o["name"].startswith("track_") else o
                for o in spec["objectives"]
            ]
        if a.advance:
            ov["initial_guess"] = {
                "type": "task",
                "task": "standing",
                "advance": {"speed_x": ["pelvis_tx", "CP_*_x"], "speed_z": ["pelvis_tz", "CP_*_z"]},
                "offset": {"pelvis_tx_speed": 4.001098, "pelvis_tz_speed": -0.007782},
            }
        task = load_task("straight-running", overrides=ov)
        with tempfile.TemporaryDirectory() as tmp:
            r = run_task(task, Path(tmp) / "coarse", guess=st, quiet=True, continuation=False)
        print(
            f"{ref:40s} {st.objective:10.3g} {r.status:6d} {r.iterations:6d} {r.objective:9.3f} "
            f"{r.params['duration']:6.3f} {r.wall_time:7.1f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
