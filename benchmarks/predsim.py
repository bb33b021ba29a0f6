"""PredSim's reference predictive simulation (Falisse et al. 2022) in ocpkit, beside PredSim's result.

Run:  .venv/bin/python benchmarks/predsim.py [--task predsim] [--out DIR] [--json FILE]
          [--pipeline predsim]                (run that pipeline, report its --task stage)
          [--reuse DIR]                       (read a solved task folder instead of solving)
          [--transcription-option KEY=VALUE]  (e.g. derivatives=variables)
          [--option KEY=VALUE]                (IPOPT options, e.g. max_iter=300)
          [--at-reference]                    (only ocpkit's cost terms at PredSim's optimum)

Solves the task (default ``predsim``: LGR-3 on 50 intervals from PredSim's data-free
quasi-random guess; ``predsim-euler`` is the backward-Euler variant) into ``--out`` (default a
temporary folder) and prints: wall and CPU time of the solve, iterations, seconds per
iteration, every cost term under PredSim's labels beside PredSim's
(``R.objective.absoluteValues``), the cost of transport (when the energy models give it), the
stride frequency, stance, swing and double support, step width and distance per cycle beside
``R.spatiotemp``, the RMS difference of every joint angle from PredSim's gait cycle
(``R.kinematics``), the ratio of PredSim's 5 630 s to ocpkit's wall time — PredSim's ran on
other hardware (Windows, IPOPT 3.14.11 with MUMPS 5.4.1, CasADi 3.6.4; ``stats`` of its .mat)
— and ocpkit's cost terms evaluated at PredSim's own optimum (``w_opt`` on the task's variables)
beside ocpkit's optimum.  ``--pipeline NAME`` runs that pipeline into ``--out`` instead (e.g.
``predsim``: backward Euler from the data-free guess, then LGR-3 from it) and reports its task
named ``--task``, with the wall and CPU time of every stage and of the whole pipeline: the times
that count are the pipeline's, all of it from the data-free guess; with ``--reuse DIR`` and
``--pipeline``, DIR is the pipeline's folder.  ``--at-reference`` solves nothing: it prints ocpkit's cost terms at
PredSim's optimum beside PredSim's and their relative differences.  ``--json FILE`` writes the figures (for ``benchmarks/report.py``).
The CPU time is the figure to compare on a shared machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np


def _value(s: str):
    for conv in (int, float):
        try:
            return conv(s)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(s, s)


def _pairs(items):
    out = {}
    for kv in items:
        k, _, v = kv.partition("=")
        out[k] = _value(v)
    return out


def pipeline_stages(folder: Path, names: list[str] | None = None) -> list[dict]:
    """The solved tasks of a pipeline folder in the order it ran them (``pipeline.json``, or
    ``names`` when the run was interrupted before writing it): name, transcription, iterations,
    wall and CPU time (s), IPOPT's message."""
    log = folder / "pipeline.json"
    order = list(json.loads(log.read_text())["tasks"]) if log.is_file() else list(names or [])
    out = []
    for name in order:
        f = folder / name / "result.json"
        if not f.is_file():
            continue
        r = json.loads(f.read_text())
        out.append(
            {
                "name": name,
                "transcription": r.get("transcription", ""),
                "iterations": int(r.get("iterations", 0)),
                "wall_time": float(r.get("wall_time", 0.0)),
                "cpu_time": float(r.get("cpu_time", 0.0)),
                "message": r.get("message", ""),
            }
        )
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="predsim")
    ap.add_argument("--out", help="result folder (default: a temporary folder)")
    ap.add_argument("--reuse", help="a solved task folder to read instead of solving")
    ap.add_argument("--json", help="write the figures to this file")
    ap.add_argument("--transcription-option", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--option", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--at-reference", action="store_true", help="only the cost terms at PredSim's optimum")
    ap.add_argument("--pipeline", help="run this pipeline and report its task --task (times: every stage's)")
    a = ap.parse_args(argv)

    from ocpkit.postprocess import result_metrics
    from ocpkit.results import Result
    from ocpkit.run import run_task
    from ocpkit.task import load_task
    from ocpkit_predsim.compare import LABELS, compare, reference_figures, terms_at_reference

    over: dict = {}
    if a.transcription_option:
        over["transcription_options"] = _pairs(a.transcription_option)
    if a.option:
        over["solver"] = _pairs(a.option)
    task = load_task(a.task, overrides=over or None)
    if a.at_reference:
        at, ref = terms_at_reference(task), reference_figures()["costs"]
        print(f"{task.name}: ocpkit's cost terms at PredSim's optimum (w_opt on the task's variables)")
        print(f"  {'cost term (PredSim label)':30s}{'ocpkit':>14s}{'PredSim':>14s}{'difference':>12s}")
        worst = 0.0
        for lab in LABELS.values():
            mine, theirs = at[lab], ref[lab]
            rel = (mine - theirs) / theirs
            worst = max(worst, abs(rel))
            print(f"  {lab:30s}{mine:14.6g}{theirs:14.6g}{100 * rel:+11.3f}%")
        tot, rtot = sum(at[k] for k in LABELS.values()), sum(ref.values())
        print(f"  {'total':30s}{tot:14.6g}{rtot:14.6g}{100 * (tot - rtot) / rtot:+11.3f}%")
        print(f"  largest relative difference of a term: {100 * worst:.3f}%")
        if a.json:
            Path(a.json).write_text(json.dumps({"task": task.name, "at_reference": at, "reference": ref}, indent=1))
        return 0
    stages: list[dict] = []
    if a.pipeline:
        from ocpkit.plugin import find_pipeline, load_pipeline, run_pipeline

        folder = Path(a.reuse or a.out or tempfile.mkdtemp(prefix="predsim-bench-"))
        pl = load_pipeline(find_pipeline(a.pipeline))
        if not a.reuse:
            run_pipeline(pl, folder)
        stages = pipeline_stages(folder, [t.name for t in pl.tasks])
        if a.task not in {st["name"] for st in stages}:
            print(f"{folder}: the pipeline has no solved task {a.task!r}", file=sys.stderr)
            return 2
        res = Result.load(folder / a.task)
    elif a.reuse:
        res = Result.load(a.reuse)
    else:
        out = Path(a.out) if a.out else Path(tempfile.mkdtemp(prefix="predsim-bench-")) / task.name
        res = run_task(task, out, quiet=False)
    metrics = result_metrics(res)
    c = compare(res, task=task, metrics=metrics)
    it = max(int(res.iterations), 1)
    print(f"\n{task.name}: {res.message} ({res.status}); {res.iterations} iterations")
    print(
        f"  wall {res.wall_time:.1f} s, CPU {res.cpu_time:.1f} s; {res.wall_time / it:.3f} s wall, "
        f"{res.cpu_time / it:.3f} s CPU per iteration"
    )
    wall, cpu = res.wall_time, res.cpu_time
    if stages:
        wall, cpu = sum(st["wall_time"] for st in stages), sum(st["cpu_time"] for st in stages)
        print(f"  pipeline {a.pipeline}, every stage from the data-free guess on:")
        for st in stages:
            print(
                f"    {st['name']:24s} {st['transcription']:16s} {st['iterations']:5d} iterations  "
                f"wall {st['wall_time']:8.1f} s  CPU {st['cpu_time']:8.1f} s  {st['message']}"
            )
        print(
            f"    {'total':24s} {'':16s} {sum(st['iterations'] for st in stages):5d} iterations  "
            f"wall {wall:8.1f} s  CPU {cpu:8.1f} s"
        )
    ratio = c["reference_seconds"] / wall if wall else None
    print(
        f"  PredSim's reference: {c['reference_iterations']} iterations, {c['reference_seconds']:.0f} s "
        f"(other hardware); ratio PredSim / ocpkit {ratio:.1f}× wall"
        + (f", {c['reference_seconds'] / cpu:.1f}× ocpkit's CPU" if cpu else "")
    )
    print("\n  cost term (PredSim's label)     ocpkit optimum  PredSim optimum  ocpkit at PredSim's optimum")
    labels = list(dict.fromkeys(list(LABELS.values()) + list(c["costs"])))
    for lab in labels:
        mine = c["costs"].get(lab)
        ref = c["costs_reference"].get(lab)
        at = c["costs_at_reference"].get(lab)
        if mine is None and ref is None:
            continue

        def f(v):
            return f"{v:16.6g}" if v is not None else f"{'–':>16s}"

        print(f"  {lab:30s}{f(mine)} {f(ref)} {f(at)}")
    print(f"  {'total':30s}{c['objective']:16.6g} {c['objective_reference']:16.6g}")
    cot = c["cost_of_transport"]
    print(
        f"\n  cost of transport (J/kg/m)     {cot if cot is not None else '– (no energy model in the task)'}"
        f"   PredSim {c['cost_of_transport_reference']:.3f}"
    )
    for k, v in c["spatiotemporal"].items():
        ref = c["spatiotemporal_reference"].get(k)
        print(f"  {k:30s}{v if v is None else round(v, 4)!s:>16s} {'' if ref is None else round(ref, 4)!s:>16s}")
    r = c["joint_angle_rmse"]
    worst = sorted(r.items(), key=lambda kv: -kv[1])[:5]
    print(
        f"\n  joint angles vs PredSim's gait cycle: RMS difference mean {c['joint_angle_rmse_mean']:.2f}°, "
        f"max {c['joint_angle_rmse_max']:.2f}° ({', '.join(f'{k} {v:.1f}°' for k, v in worst)})"
    )
    if a.json:
        data = {
            "task": task.name,
            "transcription": task.spec.get("transcription"),
            "transcription_options": task.spec.get("transcription_options", {}),
            "status": res.status,
            "message": res.message,
            "iterations": res.iterations,
            "wall_time": res.wall_time,
            "cpu_time": res.cpu_time,
            "pipeline_wall_time": wall if stages else None,
            "pipeline_cpu_time": cpu if stages else None,
            "ratio_wall": ratio,
            "pipeline": a.pipeline,
            "stages": stages,
            "metrics": {k: v for k, v in metrics.items() if isinstance(v, (int, float)) or v is None},
            **{k: v for k, v in c.items()},
        }
        Path(a.json).write_text(json.dumps(data, indent=1, default=float))
    return 0 if res.success else 1


if __name__ == "__main__":
    np.set_printoptions(precision=4)
    sys.exit(main())
