"""Small task graphs end to end: what each solve reached, to hold two versions of ocpkit against each other.

Run:  .venv/bin/python benchmarks/engine_graphs.py OUT [--only NAME ...] [--in-process]

Runs, in this order, the small graphs every part of the run engine takes part in — a pendulum
pipeline (a multi-start of 6 random starts, a task from its distinct starts through a coarse
stage with a guess builder, ``from_params``, two tasks side by side, ``restart_from``), the
documented example pipeline (docs/pipelines.md), a chained and an unchained study, the Moco 2-D
early start (tracking from a perturbed solution, prediction from its 5th iterate), ``ocpkit
solve`` with a coarse stage and with ``--guess``, two distinct coarse starts through two
coarse stages (``distinct``), and L-BFGS solves through coarse stages (``lbfgs-stages``: the
Moco 2-D tracking with a coarse stage alone in the command's process, and beside a pendulum in a
pool worker) — into ``OUT/<graph>/``, and prints one line per result folder:
its status, IPOPT iterations, objective and the first 16 hex digits of the SHA-256 of its NLP
vector ``z`` and of its constraint multipliers.  Run it with each version (the same command, on
the same machine) and compare the two listings: equal lines are bit-identical results.

Each graph runs in a fresh Python process of its own: the L-BFGS paths of the Moco 2-D solves
depend on the process's heap (ocpkit.forking), so a graph run after others in one process
need not give what it gives alone.  ``--in-process`` runs them all in this one process instead
(then only whole runs of the script compare).
"""

from __future__ import annotations

import argparse
import hashlib
import io
import subprocess
import sys
from pathlib import Path

import numpy as np

import ocpkit
from ocpkit.guess import initial_guess
from ocpkit.pipeline import load_pipeline, parse_pipeline, run_pipeline
from ocpkit.results import Result

ROOT = Path(__file__).resolve().parents[1]
GRAPHS = ("pipeline", "docs", "study-chained", "study", "early", "solve", "distinct", "lbfgs-stages")


class Builders:
    """A guess builder for ``from_guess`` (the result as it is)."""

    @ocpkit.hookimpl
    def ocpkit_guesses(self):
        return {"toy-record": lambda task, result, nlp, tag="none": initial_guess(nlp, result)}


PIPELINE = {
    "name": "equiv",
    "tasks": [
        {"name": "ms", "task": "pendulum-swingup", "starts": 6, "overrides": {"nodes": 31, "initial_guess": {"type": "random"}}},
        {"name": "cont", "task": "pendulum-swingup", "from": "ms", "distinct": 2, "from_guess": {"type": "toy-record", "tag": "x"}, "overrides": {"nodes": 41, "continuation": {"nodes": [21]}}},
        {"name": "fp", "task": "pendulum-swingup", "from": "cont", "from_params": {"model_options.gravity": "duration"}, "overrides": {"nodes": 41}, "group": "g"},
        {"name": "slow", "task": "pendulum-swingup", "from": "cont", "overrides": {"nodes": 41, "duration": {"value": 3.5}}, "group": "g", "restart_from": "fp"},
    ],
}  # fmt: skip
STUDY = 'base = "pendulum-swingup"\nchain = {chain}\n[overrides]\nnodes = 31\n[sweep]\nmode = "list"\n"duration.value" = [3.0, 3.05, 3.1]\n'


def digest(a) -> str:
    return hashlib.sha256(np.ascontiguousarray(np.asarray(a, float)).tobytes()).hexdigest()[:16]


def listing(folder: Path, graph: str) -> list[str]:
    lines = []
    for p in sorted(folder.rglob("result.json")):
        r = Result.load(p.parent)
        mult = digest(r.multipliers["g"]) if r.multipliers else "-"
        lines.append(
            f"{graph}/{p.parent.relative_to(folder)}  {r.status:4d} {r.iterations:6d}  {r.objective!r}  z {digest(r.z)}  mult {mult}"
        )
    return lines


def run(name: str, out: Path) -> None:
    quiet = {"quiet": True, "stream": io.StringIO()}
    if name == "pipeline":
        run_pipeline(parse_pipeline(PIPELINE, "equiv.toml"), out, **quiet)
    elif name == "docs":
        run_pipeline(load_pipeline(ROOT / "docs" / "examples" / "pendulum-pipeline.toml"), out, **quiet)
    elif name.startswith("study"):
        from ocpkit.study import run_study

        f = out.parent / f"{name}.toml"
        f.write_text(STUDY.format(chain="true" if name == "study-chained" else "false"))
        run_study(f, out, quiet=True)
    elif name == "early":
        from ocpkit.run import run_task
        from ocpkit.task import load_task

        seed = run_task(load_task("moco2d-tracking"), out / "seed", quiet=True)
        seed.x = 0.9 * seed.x
        seed.save(out / "seed")
        early = {"window": 5, "settle": 1e9, "feasible": float("inf")}
        tasks = [{"name": "seed"}, {"name": "moco2d-tracking", "from": "seed"}, {"name": "moco2d-prediction", "from": "moco2d-tracking", "early": early}]  # fmt: skip
        run_pipeline(parse_pipeline({"name": "two", "tasks": tasks}), out, resume=True, **quiet)
    elif name == "solve":
        t = out.parent / "solve.toml"
        base = (
            (ROOT / "plugins/ocpkit_pendulum/tasks/pendulum-swingup.toml")
            .read_text()
            .replace("nodes = 101", "nodes = 51")
        )
        t.write_text(base + "\n[continuation]\nnodes = [26]\n")
        cli = [sys.executable, "-m", "ocpkit.cli", "solve"]
        subprocess.run([*cli, str(t), "--out", str(out / "coarse"), "--quiet"], check=True, capture_output=True)
        subprocess.run([*cli, "pendulum-swingup", "--guess", str(out / "coarse"), "--out", str(out / "guess"), "--quiet"], check=True, capture_output=True)  # fmt: skip
    elif name == "distinct":
        distinct(out)
    elif name == "lbfgs-stages":
        tasks = [
            {"name": "t", "task": "moco2d-tracking", "overrides": {"continuation": {"nodes": [26], "options": {"max_iter": 150}}}},
            {"name": "a", "task": "pendulum-swingup", "group": "g", "overrides": {"nodes": 41, "continuation": {"nodes": [26]}}},
            {"name": "b", "task": "moco2d-tracking", "group": "g", "overrides": {"continuation": {"nodes": [21]}, "solver": {"max_iter": 300}}},
        ]  # fmt: skip
        run_pipeline(parse_pipeline({"name": "lbfgs", "tasks": tasks}, "lbfgs.toml"), out, **quiet)


def distinct(out: Path) -> None:
    """Two distinct starts of a batch (a solution and a scaled copy of it, objectives 30 % apart)
    each start the first of two coarse stages; the better continues through the second."""
    import json

    from ocpkit.run import run_task
    from ocpkit.task import load_task

    sol = run_task(load_task("pendulum-swingup", overrides={"nodes": 31}), out / "src", quiet=True)
    runs = []
    for i, (f, obj) in enumerate(((1.0, sol.objective), (0.8, 1.3 * sol.objective))):
        r = Result.load(out / "src")
        r.x, r.u = f * r.x, f * r.u
        r.save(out / "ms" / "starts" / f"{i:03d}")
        runs.append({"seed": i, "folder": str(out / "ms" / "starts" / f"{i:03d}"), "success": True, "objective": obj, "metrics": {}})  # fmt: skip
    sol.save(out / "ms")
    (out / "ms" / "multistart.json").write_text(json.dumps({"runs": runs, "starts": 2, "converged": 2}))
    random = {"nodes": 31, "initial_guess": {"type": "random"}}
    tasks = [
        {"name": "ms", "task": "pendulum-swingup", "starts": 2, "overrides": random},
        {"name": "cont", "task": "pendulum-swingup", "from": "ms", "distinct": 2, "overrides": {"nodes": 41, "continuation": {"nodes": [11, 21]}}},
    ]  # fmt: skip
    pl = parse_pipeline({"name": "distinct", "tasks": tasks}, "distinct.toml")
    run_pipeline(pl, out, tasks=["cont"], resume=True, quiet=True, stream=io.StringIO())


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path, help="an empty or absent folder")
    ap.add_argument("--only", nargs="+", choices=GRAPHS, default=list(GRAPHS))
    ap.add_argument("--in-process", action="store_true", help="run every graph in this one process")
    ap.add_argument("--graph", choices=GRAPHS, help=argparse.SUPPRESS)  # one graph, in a process of its own
    args = ap.parse_args(argv)
    if args.graph or args.in_process:
        ocpkit.register(Builders(), name="engine-graphs-guesses")
    if args.graph:
        run(args.graph, args.out / args.graph)
        return 0
    for name in args.only:
        if args.in_process:
            run(name, args.out / name)
        else:
            subprocess.run([sys.executable, __file__, str(args.out), "--graph", name], check=True)
        print("\n".join(listing(args.out / name, name)), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
