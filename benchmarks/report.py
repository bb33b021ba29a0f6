"""Run the benchmarks and write docs/benchmarks.md (and the README's figures) from what they measured.

Run:  .venv/bin/python benchmarks/report.py                 # every benchmark (tens of minutes)
      .venv/bin/python benchmarks/report.py --quick         # the small-task benchmark only (seconds)
      .venv/bin/python benchmarks/report.py --paper DIR     # … plus the stage table of a results folder
      .venv/bin/python benchmarks/report.py --reuse --only --paper DIR   # only re-read DIR

Each benchmark script of :data:`BENCHMARKS` is run in its own process (``nice``-able with
``--nice``) with ``--json FILE``; its figures are collected into the data file
(``--data``, default ``docs/benchmarks.json``), together with the machine it ran on (CPU model,
cores, memory, load, Python, compiler, IPOPT, the MUMPS and BLAS IPOPT uses) and the date.  The
page (``--out``, default ``docs/benchmarks.md``) is then written from the template
``benchmarks/report_template.md``: its prose explains the figures, the tables come from the data.
With ``--reuse`` the benchmarks not run now keep their figures from the existing data file (each
section states when and where it was measured).  ``--paper DIR`` reads a results folder of the
main job (``paper.json`` or ``pipeline.json`` and ``<task>/result.json``, see
``results_table.py``) for the stage table.  The README's block between ``<!-- figures:begin -->``
and ``<!-- figures:end -->`` is rewritten too (``--readme``; not in ``--quick`` mode).

``--quick`` runs only ``small_tasks`` and, unless ``--out``/``--data`` are given, prints the page
to stdout and writes no data file: the tests run it to check the generator itself.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import os
import platform
import re
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any, Callable

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(HERE))

from results_table import read_results  # noqa: E402

# name → (script, arguments, what it measures)
BENCHMARKS: dict[str, tuple[str, list[str], str]] = {
    "small_tasks": ("small_tasks.py", [], "small tasks (double integrator, pendulum swing-up)"),
    "skeleton": ("skeleton.py", [], "the generated runMaD skeleton vs OpenSim"),
    "runmad_model": ("runmad_model.py", [], "the composed runMaD model, per component"),
    "tasks": ("tasks.py", ["--starts", "1"], "the main job with one standing start (its own run)"),
    "moco_2d": ("moco_2d.py", [], "OpenSim Moco's 2-D walking example, Moco vs ocpkit"),
    "osim_model": ("osim_model.py", [], "the osim model of Moco's 3-D walking model, per component"),
    "moco_3d": ("moco_3d.py", ["--ocpkit-only"], "Moco's 3-D walking example: ocpkit's two solves"),
    "moco_3d_moco": ("moco_3d.py", ["--moco-only"], "Moco's 3-D walking example: Moco's own two solves (hours)"),
    "predsim": (
        "predsim.py",
        ["--pipeline", "predsim"],
        "PredSim's reference walking (Falisse et al. 2022) from the data-free guess: backward Euler, then LGR-3 on 50 intervals",
    ),
    "predsim_euler": (
        "predsim.py",
        ["--task", "predsim-euler"],
        "the same with backward Euler (ocpkit's quicker variant)",
    ),
    "symbolic_components": ("symbolic_components.py", [], "symbolic components against the hand-written ones"),
    "exact_hessian": ("exact_hessian.py", [], "the exact Hessian against L-BFGS on the symbolic examples"),
    "opty_gallery": ("opty_gallery.py", [], "opty's own example gallery, solved by opty and by ocpkit"),
}
QUICK = ["small_tasks"]
#: run only when named with ``--only``: Moco's 3-D solves take hours on a small machine; the main
#: job with one start repeats what ``--paper DIR`` reads from a run of the main job itself
#: job with one start repeats what ``--paper DIR`` reads from a run of the main job itself; opty's
#: gallery needs opty (``make bench-setup``) and an hour or more
SLOW = ["moco_3d_moco", "tasks", "opty_gallery"]
TEMPLATE = HERE / "report_template.md"
README_BEGIN, README_END = "<!-- figures:begin -->", "<!-- figures:end -->"
PICTURE_BEGIN, PICTURE_END = "<!-- picture:begin -->", "<!-- picture:end -->"
FIGURE_SOURCE = "curved-running/figures/stick.png"  # in the --paper folder
FIGURE_TARGET = "docs/images/curved-running.png"  # shown by the README
FIGURE_MAX_BYTES = 300_000
#: the README's picture: the viewer's page of the main job's curved-running result, as
#: benchmarks/viewer_screenshot.py takes it (else the stick figure above)
VIEWER_SOURCE = "curved-running"  # in the --paper folder
VIEWER_TARGET = "docs/images/viewer-curved-running.png"


# ---------------------------------------------------------------------------------------------
# the machine


def _first(path: str, key: str) -> str:
    try:
        for line in Path(path).read_text().splitlines():
            if line.lower().startswith(key.lower()):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def _cmd(*args: str) -> str:
    try:
        return subprocess.run(args, capture_output=True, text=True, timeout=20).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def machine() -> dict[str, Any]:
    """What the figures were measured on (plain data)."""
    mem = _first("/proc/meminfo", "MemTotal")
    mem_gb = round(int(mem.split()[0]) / 2**20, 1) if mem else None
    probe = (
        "import json, ocpkit.linsolve as l; c = l.select_mumps(); import cyipopt, numpy; "
        "print(json.dumps({'ipopt': '.'.join(map(str, getattr(cyipopt, 'IPOPT_VERSION', ()))), "
        "'mumps': c.as_dict(), 'numpy': numpy.__version__}))"
    )
    try:
        solver = json.loads(_cmd(sys.executable, "-c", probe).splitlines()[-1])
    except (ValueError, IndexError):
        solver = {}
    mumps = solver.get("mumps") or {}
    return {
        "date": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "cpu": _first("/proc/cpuinfo", "model name") or platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "memory_gb": mem_gb,
        "load": [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None,
        "os": f"{platform.system()} {platform.release()}",
        "python": platform.python_version(),
        "numpy": solver.get("numpy", ""),
        "compiler": (_cmd("gcc", "--version").splitlines() or [""])[0],
        "ipopt": solver.get("ipopt", ""),
        "mumps": f"{mumps.get('kind', '?')} MUMPS {mumps.get('version', '')}".strip()
        + (f" ({Path(mumps['path']).name})" if mumps.get("path") else ""),
        "blas": mumps.get("blas", ""),
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "(ocpkit's default: 1)"),
        "commit": _cmd("git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"),
    }


def machine_table(m: dict[str, Any]) -> str:
    rows = [
        ("date", m.get("date")),
        ("CPU", m.get("cpu")),
        ("cores", m.get("cores")),
        ("memory", f"{m.get('memory_gb')} GB"),
        ("load average (1, 5, 15 min) at the start", ", ".join(map(str, m.get("load") or []))),
        ("OS", m.get("os")),
        ("Python / numpy", f"{m.get('python')} / {m.get('numpy')}"),
        ("C compiler", m.get("compiler")),
        ("IPOPT", m.get("ipopt")),
        ("linear solver", m.get("mumps")),
        ("BLAS under MUMPS", m.get("blas") or "the wheel's"),
        ("OPENBLAS_NUM_THREADS", m.get("openblas_threads")),
        ("ocpkit commit", m.get("commit")),
    ]
    return "| | |\n|---|---|\n" + "\n".join(f"| {k} | {v} |" for k, v in rows)


# ---------------------------------------------------------------------------------------------
# running


def run_benchmark(name: str, nice: int, extra: list[str] | None = None, verbose: bool = False) -> dict[str, Any]:
    """Run one benchmark script with ``--json``; its figures, command line, output and machine.

    ``extra``: more arguments for the script (``--bench-args NAME=ARGS``), recorded in the command;
    ``verbose``: pass the script's output on to stderr while it runs.
    """
    script, args, _ = BENCHMARKS[name]
    args = [*args, *(extra or [])]
    with tempfile.TemporaryDirectory(prefix="ocpkit-report-") as tmp:
        out = Path(tmp) / "figures.json"
        cmd = [sys.executable, str(HERE / script), *args, "--json", str(out)]
        if nice:
            cmd = ["nice", "-n", str(nice), *cmd]
        print(f"[report] {name}: {' '.join(cmd[-len(args) - 3 :])} …", file=sys.stderr, flush=True)
        if verbose:  # the script's output as it comes (a long benchmark can be watched)
            lines = []
            with subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT) as q:
                assert q.stdout is not None
                for line in q.stdout:
                    sys.stderr.write(f"[{name}] {line}")
                    lines.append(line)
            p = subprocess.CompletedProcess(cmd, q.returncode, "".join(lines), "")
        else:
            p = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        if not out.is_file():
            sys.stderr.write(p.stdout[-4000:] + p.stderr[-4000:])
            raise SystemExit(f"report: benchmark {name} wrote no figures (exit {p.returncode})")
        figures = json.loads(out.read_text())
    return {
        "command": " ".join(["python", f"benchmarks/{script}", *map(shlex.quote, args)]),
        "exit_code": p.returncode,
        "printed": p.stdout.strip(),
        "figures": figures,
        "machine": machine(),
    }


# ---------------------------------------------------------------------------------------------
# rendering


def _f(x: Any, fmt: str = ".1f", none: str = "–") -> str:
    if x is None:
        return none
    try:
        return format(float(x), fmt)
    except (TypeError, ValueError):
        return str(x)


def _mins(s: Any) -> str:
    if s is None:
        return "–"
    s = float(s)
    return f"{s:.1f} s" if s < 90 else f"{int(s // 60)} min {s % 60:02.0f} s"


def _measured(entry: dict[str, Any]) -> str:
    m = entry.get("machine", {})
    load = ", ".join(map(str, m.get("load") or []))
    return (
        f"Measured with `{entry.get('command', '?')}` on {m.get('cores', '?')} cores of {m.get('cpu', '?')}, "
        f"finished {m.get('date', '?')} (load average then, over 1, 5 and 15 min: {load})."
    )


def render_small_tasks(e: dict[str, Any]) -> str:
    rows = e["figures"]["rows"]
    t = [
        "| task | model | transcription | nodes | status | iterations | wall time | in ocpkit's callbacks | objective |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        t.append(
            f"| {r['task']} | {r['model']} | {r['transcription']} | {r['nodes']} | {r['status']} | "
            f"{r['iterations']} | {_f(r['wall_time'], '.3f')} s | {_f(100 * r['callback_share'], '.0f')} % | "
            f"{_f(r['objective'], '.8g')} |"
        )
    return "\n".join(t)


def render_skeleton(e: dict[str, Any]) -> str:
    f = e["figures"]
    nnz = f.get("jacobian_nnz", {})
    dense = f.get("jacobian_dense", {})
    t = [
        "| figure | value |",
        "|---|---:|",
        f"| degrees of freedom / bodies | {f.get('ndof')} / {f.get('bodies')} |",
        f"| code generation (SymPy) | {_f(f.get('generate_s'), '.2f')} s |",
        f"| compilation | {_f(f.get('compile_s'), '.2f')} s |",
        f"| generated C | {_f(f.get('c_mb'), '.2f')} MB in {f.get('c_files')} files |",
        f"| reload from the cache | {_f(f.get('reload_ms'), '.1f')} ms |",
        f"| inverse dynamics, residual only | {_f(f.get('residual_us'), '.2f')} µs/node |",
        f"| inverse dynamics + all Jacobians | {_f(f.get('jacobian_us'), '.2f')} µs/node |",
        f"| body kinematics with Jacobians, all bodies | {_f(f.get('kinematics_all_us'), '.2f')} µs/node |",
    ]
    if "kinematics_loaded_us" in f:
        t.append(
            f"| body kinematics with Jacobians, the {f.get('loaded_bodies')} loaded bodies | "
            f"{_f(f['kinematics_loaded_us'], '.2f')} µs/node |"
        )
    if "opensim_realised_us" in f:
        t.append(
            f"| OpenSim InverseDynamicsSolver, state already realised | {_f(f['opensim_realised_us'], '.1f')} µs/call |"
        )
        t.append(f"| OpenSim, setting the state + realising + solving | {_f(f['opensim_full_us'], '.1f')} µs/call |")
    t.append(
        "| Jacobian non-zeros ("
        + ", ".join(nnz)
        + ") | "
        + ", ".join(f"{nnz[k]}/{dense.get(k, '?')}" for k in nnz)
        + " |"
    )
    return "\n".join(t)


def _malloc_table(default: dict[str, Any], tuned: dict[str, Any], wall: str) -> list[str]:
    """Rows of µs per node, residual and residual + Jacobians, wall and CPU, under glibc's
    default malloc and :func:`ocpkit.cbuild.tune_malloc`; ``wall``: the suffix of the wall-time
    keys (``residual<wall>``; the CPU keys are ``residual_cpu_us``)."""
    t = [
        "| µs per node | default malloc, wall | CPU | tuned malloc, wall | CPU |",
        "|---|---:|---:|---:|---:|",
    ]
    for key, label in (("residual", "residual only"), ("jacobian", "residual + all Jacobians")):
        t.append(
            f"| {label} | {_f(default.get(key + wall))} | {_f(default.get(key + '_cpu_us'))} | "
            f"{_f(tuned.get(key + wall))} | {_f(tuned.get(key + '_cpu_us'))} |"
        )
    return t


def render_runmad_model(e: dict[str, Any]) -> str:
    f = e["figures"]
    d, tm = f.get("default_malloc") or {}, f.get("tuned_malloc") or {}
    t = [
        f"{f.get('nx')} states, {f.get('nu')} controls, {f.get('nf')} residual rows; "
        f"{f.get('nnz', {}).get('all')} Jacobian non-zeros per node; {f.get('nodes')} nodes per call; "
        f"C flags `{' '.join(f.get('cflags', []))}`.",
        "",
        *_malloc_table(d, tm, wall="_us"),
        "",
        "| component (residual + Jacobians, alone) | CPU µs/node |",
        "|---|---:|",
    ]
    for k, v in (f.get("split_cpu_us") or {}).items():
        t.append(f"| {k} | {_f(v)} |")
    t.append(
        f"| of these: the skeleton's compiled inverse dynamics + Jacobians | {_f(f.get('inverse_dynamics_cpu_us'))} |"
    )
    t.append(
        f"| of these: body kinematics + Jacobians (shared by contact and drag) | {_f(f.get('body_kinematics_cpu_us'))} |"
    )
    t.append(f"| assembly (channels, chain rule, merge) | {_f(f.get('assembly_cpu_us'))} |")
    return "\n".join(t)


def stage_table(res: dict[str, Any]) -> str:
    """Markdown table of a results folder's tasks (:func:`results_table.read_results`)."""
    t = ["| task | status | iterations | wall time | CPU time | result |", "|---|---:|---:|---:|---:|---|"]
    for r in res["tasks"]:
        notes, wall, iters = [], _mins(r["wall_time"]), str(r["iterations"])
        ms = r.get("multistart")
        cpu = _mins(ms.get("cpu_time_sum") if ms else r.get("cpu_time"))
        if ms:
            iters = f"mean {_f(ms.get('iterations_mean'), '.0f')}"
            notes.append(
                f"{ms.get('converged')}/{ms.get('starts')} starts converged, {ms.get('on_toes')} on the toes, "
                f"best objective {_f(ms.get('best_objective'), '.6g')} (seed {ms.get('best_seed')})"
            )
        else:
            notes.append(f"objective {_f(r.get('objective'), '.6g')}")
        if r.get("stages"):
            parts = [
                f"{s['nodes']} nodes ({s['starts']} start{'s' if s['starts'] > 1 else ''}): "
                f"{s['iterations']} it., {_mins(s['wall_time'])}"
                for s in r["stages"]
            ]
            fin = r.get("final_stage") or {}
            parts.append(f"{r.get('n_nodes')} nodes: {fin.get('iterations')} it., {_mins(fin.get('wall_time'))}")
            notes.append("; ".join(parts))
        if r.get("within_1sd_all") is not None:
            notes.append(f"{_f(100 * r['within_1sd_all'], '.1f')} % of the tracked samples within ±1 SD")
        g = r.get("initial_guess")
        if g and g.get("iteration") is not None:
            notes.append(
                f"started from iteration {g['iteration']} of {Path(str(g.get('task', ''))).name or 'its parent'}"
            )
        if r.get("solves"):
            notes.append(f"{r['solves']} solves (restart kept)")
        status = f"{r['status']}" + (
            "" if r["success"] else " (interrupted, iterate saved)" if r["status"] == -100 else " (not converged)"
        )
        t.append(f"| {r['task']} | {status} | {iters} | {wall} | {cpu} | {'; '.join(notes)} |")
    if res.get("pipeline_wall_time") is not None:
        t.append(f"| **whole pipeline** | | | **{_mins(res['pipeline_wall_time'])}** | | the pipeline's own clock |")
    return "\n".join(t)


def render_tasks(e: dict[str, Any]) -> str:
    f = e["figures"]
    code = f.get("exit_code")
    why = {0: "", 1: ", a task did not converge", 130: ", interrupted"}.get(code, "")
    return stage_table(f) + f"\n\nThe whole command took {_mins(f.get('command_wall_time'))} (exit {code}{why})."


def render_moco_2d(e: dict[str, Any]) -> str:
    rows = e["figures"]["rows"]
    t = [
        "| solver | wall time | iterations | objective | converged | coordinates RMS (°) | pelvis translations RMS (mm) | GRF RMS (N) |",
        "|---|---:|---:|---:|---|---:|---:|---:|",
    ]
    for r in rows:
        threads = f", {r['threads']} thread{'s' if r['threads'] != 1 else ''}" if r.get("threads") else ""
        t.append(
            f"| {r['name']}{threads} | {_f(r['wall'])} s | {r['iterations']} | {_f(r['objective'], '.4f')} | "
            f"{'yes' if r['success'] else 'no'} | {_f(r['coord_rms_deg'], '.2f')} | {_f(r['trans_rms_mm'])} | "
            f"{_f(r['grf_rms_N'])} |"
        )
    moco = [r for r in rows if r["name"].lower().startswith("moco")]
    ours = [r for r in rows if not r["name"].lower().startswith("moco")]
    if moco and ours:
        t.append("")
        t.append(
            "Wall-time ratio Moco / ocpkit: "
            + ", ".join(f"**{moco[0]['wall'] / o['wall']:.1f}×** ({o['name']})" for o in ours)
            + " (ocpkit's model set-up, "
            + _f(ours[0].get("setup"), ".1f")
            + " s, not included)."
        )
    return "\n".join(t)


def render_opty_gallery(e: dict[str, Any]) -> str:
    """The table of benchmarks/opty_gallery.py: one row per ``Problem.solve`` of opty's gallery."""
    sys.path.insert(0, str(HERE))
    try:
        import opty_gallery as og
    finally:
        sys.path.pop(0)
    rows = og.complete(e["figures"]["rows"])
    t = [
        "| row | N, scheme | build CPU s: opty / ocpkit | opty: iterations, CPU s (in callbacks), J | "
        "ocpkit L-BFGS: iterations, CPU s, J | ocpkit exact Hessian: iterations, CPU s, J | "
        "\\|ΔJ\\| / max(\\|J\\|, 1) | CPU ratio opty / ocpkit: exact (L-BFGS) | "
        "CPU ms per iteration: opty / L-BFGS / exact |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    notes = []
    for r in rows:
        name = r.get("row") or r.get("script")
        if "skipped" in r:
            notes.append(f"* `{name}`: not run — {r['skipped']}.")
            continue
        if "script_error" in r:
            notes.append(f"* `{name}`: the script did not finish — {r['script_error']}.")
            continue
        o, k, s = r.get("opty") or {}, r.get("ocpkit") or {}, r.get("summary") or {}
        if "error" in o or "error" in k or not o:
            who, why = ("opty", o.get("error")) if "error" in o else ("ocpkit", k.get("error"))
            if who == "ocpkit" and o.get("cpu") is not None:
                why = (
                    f"{why}; opty: {o.get('iterations')} iterations, {_f(o.get('cpu'), '.2f')} s CPU, "
                    f"J = {_f(o.get('objective'), '.6g')}"
                )
            notes.append(f"* `{name}`: {who}: {why}.")
            continue
        fg = og.figures(r)
        ob, kb = r.get("opty_build") or {}, k.get("build") or {}
        lb, ex = k.get("lbfgs") or {}, k.get("exact") or {}
        share = o["callback_time"] / o["wall"] if o.get("callback_time") and o.get("wall") else None
        dJ = fg.get("exact_dJ", fg.get("lbfgs_dJ"))

        def run(x: dict) -> str:
            if not x:
                return "–"
            st = "" if x.get("status") in (0, 1) else f" (status {x.get('status')})"
            return f"{x['iterations']}, {_f(x['cpu'], '.2f')}, {_f(x['objective'], '.6g')}{st}"

        def per_it(x: dict) -> str:
            return _f(1000 * x["cpu"] / x["iterations"], ".1f") if x and x.get("iterations") else "–"

        meth = "backward Euler" if s.get("method") == "backward euler" else "midpoint"
        dur = ", free T" if s.get("variable_duration") else ""
        t.append(
            f"| `{name}` | {s.get('N')}, {meth}{dur} | {_f(ob.get('cpu'))} / {_f(kb.get('cpu'))} | "
            f"{o['iterations']}, {_f(o['cpu'], '.2f')} ({_f(100 * share if share is not None else None, '.0f')} %), "
            f"{_f(o['objective'], '.6g')}{'' if o.get('status') in (0, 1) else ' (status ' + str(o.get('status')) + ')'} | "
            f"{run(lb)} | {run(ex)} | {_f(abs(dJ) if dJ is not None else None, '.1e')} | "
            f"{_f(fg.get('exact_ratio'), '.1f')}× ({_f(fg.get('lbfgs_ratio'), '.1f')}×) | "
            f"{per_it(o)} / {per_it(lb)} / {per_it(ex)} |"
        )
        cc = k.get("cross_check") or {}
        if cc:
            a_, b_ = cc.get("ocpkit_from_opty") or {}, cc.get("opty_from_ocpkit") or {}
            notes.append(
                f"* `{name}`: ocpkit's exact-Hessian solve ends at J = {_f(ex.get('objective'), '.6g')} (status "
                f"{ex.get('status')}), opty's at {_f(o.get('objective'), '.6g')}. ocpkit (exact Hessian) started at "
                f"opty's solution ends at "
                f"J = {_f(a_.get('objective'), '.6g')} after {a_.get('iterations', '–')} iterations (status "
                f"{a_.get('status', '–')}); opty started at ocpkit's ends at J = {_f(b_.get('objective'), '.6g')} after "
                f"{b_.get('iterations', '–')} iterations (status {b_.get('status', '–')})."
            )
        if k.get("wrapped"):
            w = k["wrapped"]
            notes.append(
                f"* `{name}`: the script's `obj_grad` is not the gradient of its `obj` (largest difference at the "
                f"initial guess {_f(k['check']['gradient_difference'], '.1e')} of the largest entry); opty solves "
                f"with it. ocpkit with the script's own pair (L-BFGS): {run(w)}."
            )
    t += ["", og.summary(rows)]
    if e["figures"].get("note"):
        t += ["", e["figures"]["note"]]
    return "\n".join(t + ([""] + notes if notes else []))


def render_osim_model(e: dict[str, Any]) -> str:
    f = e["figures"]
    tm, dm = f.get("tuned_malloc") or {}, f.get("default_malloc") or {}
    t = [
        f"Model `{f.get('model')}`: {f.get('nx')} states, {f.get('nu')} controls, {f.get('muscles')} muscles "
        f"({f.get('tendon')} tendon), {f.get('nnz_per_node')} Jacobian entries per node; {f.get('nodes')} nodes "
        f"per call, best of {f.get('repeat')} calls.",
        "",
        *_malloc_table(dm, tm, wall="_wall_us"),
    ]
    comps = f.get("components") or []
    if comps:
        t += ["", "| component (tuned malloc, with Jacobians) | wall per node | CPU per node |", "|---|---:|---:|"]
        t += [f"| {c['name']} | {_f(c['wall_us'])} µs | {_f(c['cpu_us'])} µs |" for c in comps]
    return "\n".join(t)


def _moco3d_rows(data: dict[str, Any]) -> list[dict[str, Any]]:
    b = data.get("benchmarks", {})
    return [r for k in ("moco_3d_moco", "moco_3d") if k in b for r in b[k]["figures"]["rows"]]


def render_moco_3d_all(data: dict[str, Any]) -> str:
    """Both entries (Moco's solves, ocpkit's solves) in one table, with the ratios."""
    b = data.get("benchmarks", {})
    if "moco_3d" not in b and "moco_3d_moco" not in b:
        return "*Not measured in this report: run `python benchmarks/moco_3d.py` (or `benchmarks/report.py`).*"
    parts = [_measured(b[k]) for k in ("moco_3d_moco", "moco_3d") if k in b]
    if "moco_3d_moco" not in b:
        parts.append(
            "Moco's own solves were not run for this report (they take hours here): "
            "`python benchmarks/report.py --reuse --only moco_3d_moco`."
        )
    rows = _moco3d_rows(data)
    t = [
        "| solver | threads | wall time | CPU time | iterations | objective | converged | coordinates RMS (°) | GRF RMS (N) |",
        "|---|---:|---:|---:|---:|---:|---|---:|---:|",
    ]
    for r in rows:
        t.append(
            f"| {r['name']} | {r.get('threads', '–')} | {_mins(r['wall'])} | {_mins(r['cpu'])} | {r['iterations']} | "
            f"{_f(r['objective'], '.4f')} | {'yes' if r['success'] else 'no'} | {_f(r['coord_rms_deg'], '.2f')} | "
            f"{_f(r['grf_rms_N'])} |"
        )
    ours = [r for r in rows if r["name"].startswith("ocpkit")]
    if ours:
        t.append(
            f"| **ocpkit, both studies** | 1 | **{_mins(sum(r['wall'] for r in ours))}** | "
            f"{_mins(sum(r['cpu'] for r in ours))} | | | | | |"
        )
    moco = {r["name"].split()[1]: r for r in rows if r["name"].startswith("Moco")}
    ratios = []
    for r in ours:
        m = moco.get(r["name"].split()[1])
        if m:
            bound = "" if m["success"] else " (Moco stopped unconverged: a lower bound)"
            ratios.append(
                f"{r['name'].split()[1]}-driven **{m['wall'] / r['wall']:.1f}×** in wall time, "
                f"{m['cpu'] / r['cpu']:.1f}× in CPU time{bound}"
            )
    if ratios:
        t += ["", "Ratio Moco / ocpkit: " + "; ".join(ratios) + "."]
    for r in rows:
        legs = r.get("legs")
        if legs:
            a, b2 = legs[0], legs[-1]
            t += [
                "",
                f"{r['name'].removesuffix(', 2 legs')} ran in two legs: {a['iterations']} iterations "
                f"({_mins(a['wall'])} wall, {_mins(a['cpu'])} CPU, stopped at its cap), then "
                f"`--moco-resume` from the iterate it wrote, {b2['iterations']} iterations "
                f"({_mins(b2['wall'])} wall, {_mins(b2['cpu'])} CPU, {'converged' if b2['success'] else 'not converged'}); "
                "the row sums them. IPOPT's restart re-estimates the multipliers and the barrier parameter, "
                "so one uninterrupted solve would not take exactly this sum.",
            ]
    return "\n\n".join(parts) + "\n\n" + "\n".join(t)


def render_predsim(e: dict[str, Any]) -> str:
    """The solve, its gait beside PredSim's and the cost terms (benchmarks/predsim.py)."""
    f = e["figures"]
    it = max(int(f.get("iterations") or 0), 1)
    t = [
        f"Task `{f['task']}` ({f['transcription']}{', ' + str(f['transcription_options']) if f.get('transcription_options') else ''}): "
        f"{f['message']}, **{f['iterations']} iterations, {_mins(f['wall_time'])} wall, {_mins(f['cpu_time'])} CPU** "
        f"({_f(f['wall_time'] / it, '.2f')} s wall, {_f(f['cpu_time'] / it, '.2f')} s CPU per iteration). "
        f"PredSim's reference: {f['reference_iterations']} iterations, {_mins(f['reference_seconds'])} in IPOPT on its "
        f"own (other) hardware; ratio PredSim / ocpkit **{_f(f.get('ratio_wall'), '.1f')}×** wall"
        + (" (of the whole pipeline)." if f.get("stages") else "."),
        "",
    ]
    if f.get("stages"):
        t[-1:] = [
            "",
            f"Pipeline `{f['pipeline']}`, from the data-free guess: **{_mins(f['pipeline_wall_time'])} wall, "
            f"{_mins(f['pipeline_cpu_time'])} CPU** in all.",
            "",
            "| stage | transcription | iterations | wall | CPU | IPOPT |",
            "|---|---|---:|---:|---:|---|",
        ]
        t += [
            f"| {st['name']} | {st['transcription']} | {st['iterations']} | {_mins(st['wall_time'])} | "
            f"{_mins(st['cpu_time'])} | {st['message']} |"
            for st in f["stages"]
        ]
        t.append("")
    t += [
        "| cost term (PredSim's label) | ocpkit's optimum | PredSim's optimum | ocpkit's terms at PredSim's optimum |",
        "|---|---:|---:|---:|",
    ]
    labels = list(dict.fromkeys(list(f["costs_reference"]) + list(f["costs"])))
    for lab in labels:
        t.append(
            f"| {lab} | {_f(f['costs'].get(lab), '.4g')} | {_f(f['costs_reference'].get(lab), '.4g')} | "
            f"{_f(f['costs_at_reference'].get(lab), '.4g')} |"
        )
    t += ["", "| gait measure | ocpkit | PredSim |", "|---|---:|---:|"]
    cot = f.get("cost_of_transport")
    t.append(f"| cost of transport (J/kg/m) | {_f(cot, '.3f')} | {_f(f['cost_of_transport_reference'], '.3f')} |")
    for k, v in f["spatiotemporal"].items():
        t.append(f"| {k} | {_f(v, '.4g')} | {_f(f['spatiotemporal_reference'].get(k), '.4g')} |")
    rm = f.get("joint_angle_rmse") or {}
    if rm:
        worst = sorted(rm.items(), key=lambda kv: -kv[1])[:4]
        t += [
            "",
            f"Joint angles against PredSim's gait cycle: RMS difference {_f(f['joint_angle_rmse_mean'], '.2f')}° on "
            f"average over {len(rm)} angles; largest " + ", ".join(f"{k} {v:.1f}°" for k, v in worst) + ".",
        ]
    return "\n".join(t)


def render_symbolic_components(e: dict[str, Any]) -> str:
    f = e["figures"]
    t = [
        "| component | call | nodes | by hand (µs/node, CPU) | symbolic (µs/node, CPU) | symbolic / by hand |",
        "|---|---|---:|---:|---:|---:|",
    ]
    what = {
        "pendulum": ("pendulum", "`Model.evaluate` + Jacobian"),
        "passive": ("runMaD passive joint moments (27)", "`contribute` + Jacobian"),
        "runmad": ("runMaD model with either", "`Model.evaluate` + Jacobian"),
    }
    for key, (name, call) in what.items():
        for r in f.get(key, []):
            t.append(
                f"| {name} | {call} | {r['nodes']} | {_f(r['builtin_us'], '.3f')} | {_f(r['symbolic_us'], '.3f')} | "
                f"{_f(r['ratio'], '.2f')}× |"
            )
    t += [
        "",
        "| symbolic component | cold build | of which generation | compilation | from the cache |",
        "|---|---:|---:|---:|---:|",
    ]
    for name, b in f.get("build", {}).items():
        t.append(
            f"| {name} | {_f(b['cold_s'], '.2f')} s | {_f(b['generate_s'], '.2f')} s | {_f(b['compile_s'], '.2f')} s | "
            f"{_f(b['warm_ms'], '.0f')} ms |"
        )
    return "\n".join(t)


def render_exact_hessian(e: dict[str, Any]) -> str:
    f = e["figures"]
    rows = f["rows"]
    t = [
        "| task | transcription | nodes | `mu_strategy` | exact: iterations | CPU | L-BFGS: iterations | CPU | objective, exact / L-BFGS |",
        "|---|---|---:|---|---:|---:|---:|---:|---|",
    ]
    for k in range(0, len(rows), 2):
        x, q = rows[k], rows[k + 1]
        c = f["cases"][k // 2]
        st = [f"{h} status {r['status']}" for h, r in (("exact", x), ("L-BFGS", q)) if r["status"] != 0]
        note = (
            "" if c["same_optimum"] else (" (another local optimum)" if c["both_converged"] else f" ({', '.join(st)})")
        )
        t.append(
            f"| {x['task']} | {x['transcription']} | {x['nodes']} | {x['mu_strategy']} | {x['iterations']} | "
            f"{_f(x['cpu_s'], '.2f')} s | {q['iterations']} | {_f(q['cpu_s'], '.2f')} s | "
            f"{_f(x['objective'], '.6g')} / {_f(q['objective'], '.6g')}{note} |"
        )
    t += [
        "",
        "| `mu_strategy` | cases (both converged) | exact: fewer iterations | exact: less CPU time | median iterations L-BFGS / exact | median CPU L-BFGS / exact |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for mu, s in f.get("summary", {}).items():
        t.append(
            f"| {mu} | {s['cases']} | {s['fewer_iterations']} | {s['less_cpu']} | {_f(s['median_iterations_ratio'], '.2f')}× | "
            f"{_f(s['median_cpu_ratio'], '.2f')}× |"
        )
    return "\n".join(t)


RENDER: dict[str, Callable[[dict[str, Any]], str]] = {
    "predsim": render_predsim,
    "predsim_euler": render_predsim,
    "symbolic_components": render_symbolic_components,
    "exact_hessian": render_exact_hessian,
    "osim_model": render_osim_model,
    "small_tasks": render_small_tasks,
    "skeleton": render_skeleton,
    "runmad_model": render_runmad_model,
    "tasks": render_tasks,
    "moco_2d": render_moco_2d,
    "opty_gallery": render_opty_gallery,
}


def render_page(data: dict[str, Any], template: str) -> str:
    """The page: the template with ``{{machine}}``, ``{{paper}}`` and ``{{<benchmark>}}`` filled in."""

    def section(name: str) -> str:
        if name == "machine":
            return machine_table(data["machine"])
        if name == "paper":
            p = data.get("paper")
            if not p:
                return (
                    "*Not in this report: run `python benchmarks/report.py --paper DIR` on the folder of an "
                    "`ocpkit paper --out DIR` run.*"
                )
            return (
                f"Read from the result files of `ocpkit paper` ({p['starts_note']}), by "
                f"`python benchmarks/report.py --paper DIR` on {p['date']}.\n\n" + stage_table(p["figures"])
            )
        if name == "moco_3d":
            return render_moco_3d_all(data)
        e = data.get("benchmarks", {}).get(name)
        if not e:
            script = BENCHMARKS[name][0]
            if name in SLOW:
                return f"*Not measured in this report: run `python benchmarks/report.py --reuse --only {name}`.*"
            return f"*Not measured in this report: run `python benchmarks/{script}` (or `benchmarks/report.py`).*"
        return _measured(e) + "\n\n" + RENDER[name](e)

    page = re.sub(r"\{\{(\w+)\}\}", lambda m: section(m.group(1)), template)
    return page


def readme_block(data: dict[str, Any]) -> str:
    """The README's table of current figures, each with the command that measures it."""
    lines = [README_BEGIN, "| figure | value | measured by |", "|---|---|---|"]
    p = data.get("paper")
    b = data.get("benchmarks", {})
    if p:
        res, what = p["figures"], f"the main job, `ocpkit paper` ({p['starts_note']})"
        how = "`ocpkit paper --out DIR`, then `python benchmarks/report.py --paper DIR`"
    elif "tasks" in b:
        res, what = b["tasks"]["figures"], "the main job with one standing start"
        how = "`python benchmarks/tasks.py`"
    else:
        res = None
    if res:
        wall = res.get("pipeline_wall_time") or res.get("command_wall_time")
        if wall is not None:
            lines.append(f"| {what}, whole pipeline | {_mins(wall)} | {how} |")
        for r in res["tasks"]:
            its = (
                f"mean {_f(r['multistart'].get('iterations_mean'), '.0f')} iterations per start"
                if r.get("multistart")
                else f"{r['iterations']} iterations"
            )
            ok = "" if r["success"] else (", interrupted" if r["status"] == -100 else ", not converged")
            cpu = r["multistart"].get("cpu_time_sum") if r.get("multistart") else r.get("cpu_time")
            lines.append(
                f"| &nbsp;&nbsp;{r['task']} | {_mins(r['wall_time'])} wall, {_mins(cpu)} CPU, {its}{ok} | (same) |"
            )
    if "moco_2d" in b:
        rows = b["moco_2d"]["figures"]["rows"]
        moco = [r for r in rows if r["name"].lower().startswith("moco")]
        for r in rows:
            lines.append(
                f"| Moco 2-D tracking: {r['name']} | {_f(r['wall'])} s, {r['iterations']} iterations, "
                f"objective {_f(r['objective'], '.4f')} | `python benchmarks/moco_2d.py` |"
            )
        if moco and len(rows) > 1:
            o = [r for r in rows if r is not moco[0]][0]
            lines.append(
                f"| Moco 2-D tracking, wall-time ratio Moco / ocpkit | {moco[0]['wall'] / o['wall']:.1f}× | "
                "`python benchmarks/moco_2d.py` |"
            )
    rows3 = _moco3d_rows(data)
    ours3 = [r for r in rows3 if r["name"].startswith("ocpkit")]
    if ours3:
        ok = all(r["success"] for r in ours3)
        lines.append(
            f"| Moco 3-D walking example, ocpkit: {' + '.join(r['name'].split()[1] + '-driven' for r in ours3)} | "
            f"{_mins(sum(r['wall'] for r in ours3))} wall, "
            f"{' + '.join(str(r['iterations']) for r in ours3)} iterations{'' if ok else ', not converged'} | "
            "`python benchmarks/moco_3d.py --ocpkit-only` |"
        )
    moco_cmd = b.get("moco_3d_moco", {}).get("command", "python benchmarks/moco_3d.py --moco-only")
    for r in [r for r in rows3 if r["name"].startswith("Moco")]:
        o = next((x for x in ours3 if x["name"].split()[1] == r["name"].split()[1]), None)
        ge = "≥ " if not r["success"] else ""
        ratio = (
            f"; ratio Moco / ocpkit {ge}{r['wall'] / o['wall']:.0f}× (wall), {ge}{r['cpu'] / o['cpu']:.0f}× (CPU)"
            if o
            else ""
        )
        lines.append(
            f"| Moco 3-D walking example, Moco's own {r['name'].split()[1]}-driven solve | {_mins(r['wall'])} wall, "
            f"{r['iterations']} iterations{'' if r['success'] else ', stopped unconverged'}{ratio} | "
            f"`{moco_cmd}` |"
        )
    for key in ("predsim", "predsim_euler"):
        if key in b:
            f = b[key]["figures"]
            lines.append(
                f"| PredSim's reference walking, ocpkit's `{f['task']}` ({f['transcription']}, 50 intervals) | "
                f"{_mins(f['wall_time'])} wall, {_mins(f['cpu_time'])} CPU, {f['iterations']} iterations"
                f"{'' if f['status'] in (0, 1) else ', not converged'}; PredSim's 5 630 s (other hardware) / ocpkit "
                f"{_f(f.get('ratio_wall'), '.1f')}× | `{b[key]['command']}` |"
            )
    if "osim_model" in b:
        tm = b["osim_model"]["figures"].get("tuned_malloc") or {}
        lines.append(
            f"| Moco's 3-D model as an `osim` model (80 muscles), residual + all Jacobians | "
            f"{_f(tm.get('jacobian_cpu_us'))} µs per node (CPU) | `python benchmarks/osim_model.py` |"
        )
    if "runmad_model" in b:
        tm = b["runmad_model"]["figures"].get("tuned_malloc") or {}
        lines.append(
            f"| runMaD model (346 states), residual + all Jacobians | {_f(tm.get('jacobian_cpu_us'))} µs per node (CPU) | "
            "`python benchmarks/runmad_model.py` |"
        )
    if "skeleton" in b:
        f = b["skeleton"]["figures"]
        lines.append(
            f"| runMaD skeleton: generation + compilation | {_f(f.get('generate_s'), '.1f')} + {_f(f.get('compile_s'), '.1f')} s | "
            "`python benchmarks/skeleton.py` |"
        )
    if "symbolic_components" in b:
        f = b["symbolic_components"]["figures"]
        lines.append(
            f"| symbolic rewrites (pendulum; runMaD passive moments), time per node symbolic / by hand | at most "
            f"{_f(f.get('max_ratio'), '.2f')}× | `python benchmarks/symbolic_components.py` |"
        )
    if "exact_hessian" in b:
        s = b["exact_hessian"]["figures"].get("summary", {}).get("monotone")
        if s:
            lines.append(
                f"| exact Hessian against L-BFGS, cart-pole and double pendulum on a cart (`mu_strategy` monotone) | "
                f"fewer iterations in {s['fewer_iterations']} of {s['cases']} cases; medians L-BFGS / exact: "
                f"iterations {_f(s['median_iterations_ratio'], '.2f')}×, CPU time {_f(s['median_cpu_ratio'], '.2f')}× | "
                "`python benchmarks/exact_hessian.py` |"
            )
    m = data.get("machine", {})
    lines.append("")
    lines.append(
        f"On {m.get('cores')} cores of {m.get('cpu')}, {m.get('memory_gb')} GB, {m.get('mumps')} "
        f"({m.get('date')}); details and what each figure means: [docs/benchmarks.md](docs/benchmarks.md)."
    )
    lines.append(README_END)
    return "\n".join(lines)


#: the system's temporary folder: a path into it is replaced whole (it means nothing elsewhere)
TMPDIR = tempfile.gettempdir().rstrip("/")


def _local_paths() -> list[tuple[str, str]]:
    """(this machine's path, what the page says instead), longest first."""
    pairs = [(str(ROOT), "."), (str(Path.home()), "~")]
    try:
        from ocpkit.data import data_dir

        pairs.append((str(data_dir()), "$OCPKIT_DATA"))
    except Exception:  # noqa: BLE001 - no data folder: nothing to replace
        pass
    return sorted(((p, r) for p, r in pairs if len(p) > 1), key=lambda pr: -len(pr[0]))


_LOCAL: list[tuple[str, str]] = []
#: (pattern of every rule, the prefix of each alternative ``r<k>``), built on first use
_RULES: dict[str, Any] = {}


def _local() -> list[tuple[str, str]]:
    if not _LOCAL:
        _LOCAL.extend(_local_paths())
    return _LOCAL


def _rules() -> re.Pattern:
    """One pattern of every rule, the longest (most specific) prefix first, so that a
    repository, data or home folder inside the temporary folder (a clone under ``/tmp``) is
    named as such, and only other paths into the temporary folder are replaced whole."""
    if not _RULES:
        alts = [(p, re.escape(p)) for p, _ in _local()] + [(TMPDIR, re.escape(TMPDIR) + r"/[^\s'\",)]*")]
        alts.sort(key=lambda a: -len(a[0]))
        _RULES["pattern"] = re.compile("|".join(f"(?P<r{k}>{rx})" for k, (_, rx) in enumerate(alts)))
        _RULES["prefixes"] = [p for p, _ in alts]
    return _RULES["pattern"]


def _replace(m: re.Match) -> str:
    prefix = _RULES["prefixes"][int(str(m.lastgroup)[1:])]
    return "<temporary folder>" if prefix == TMPDIR else dict(_local())[prefix]


def scrub(obj: Any) -> Any:
    """The data with paths of this machine replaced: the repository (``.``), the data folder
    (``$OCPKIT_DATA``), the home folder (``~``), and a path into the temporary folder (they mean
    nothing elsewhere, and the repository keeps none) — the most specific rule wins."""
    if isinstance(obj, str):
        return _rules().sub(_replace, obj)
    if isinstance(obj, dict):
        return {k: scrub(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [scrub(v) for v in obj]
    return obj


def scrub_folder(obj: Any, folder: str) -> Any:
    """``obj`` with the results folder's path written as ``DIR`` (as the page's commands name it)."""
    d = str(Path(folder).resolve())
    if isinstance(obj, str):
        return obj.replace(d, "DIR").replace(str(folder).rstrip("/"), "DIR")
    if isinstance(obj, dict):
        return {k: scrub_folder(v, folder) for k, v in obj.items()}
    if isinstance(obj, list):
        return [scrub_folder(v, folder) for v in obj]
    return obj


def copy_figure(fig: Path) -> None:
    """Copy a result's figure to :data:`FIGURE_TARGET` (the README's picture), if small enough."""
    if fig.is_file() and fig.stat().st_size <= FIGURE_MAX_BYTES:
        (ROOT / FIGURE_TARGET).parent.mkdir(parents=True, exist_ok=True)
        (ROOT / FIGURE_TARGET).write_bytes(fig.read_bytes())
        print(f"[report] {FIGURE_TARGET} from {fig}", file=sys.stderr)
    else:
        print(f"[report] {fig}: missing or larger than {FIGURE_MAX_BYTES} bytes; {FIGURE_TARGET} kept", file=sys.stderr)


def viewer_screenshot(result: Path) -> None:
    """Take the viewer's screenshot of ``result`` into :data:`VIEWER_TARGET` (the README's
    picture) with benchmarks/viewer_screenshot.py; without Chromium it says so and keeps the old one."""
    cmd = [sys.executable, str(ROOT / "benchmarks" / "viewer_screenshot.py"), str(result), str(ROOT / VIEWER_TARGET)]
    p = subprocess.run(cmd, capture_output=True, text=True)
    if p.returncode == 0:
        print(f"[report] {VIEWER_TARGET} from the viewer's page of {result}", file=sys.stderr)
    else:
        last = (p.stderr.strip().splitlines() or ["?"])[-1]
        print(f"[report] no viewer screenshot of {result} ({last}); {VIEWER_TARGET} kept", file=sys.stderr)


def picture_block(source: str | None) -> str:
    """The README's picture of the main job's result: the viewer's page of curved running
    (:data:`VIEWER_TARGET`), else the stick figure (:data:`FIGURE_TARGET`), when one exists."""
    if (ROOT / VIEWER_TARGET).is_file():
        body = (
            f"![The viewer (`ocpkit view`) on curved running: runMaD on a circle of radius 3.7 m]({VIEWER_TARGET})\n\n"
            f"(`ocpkit view OUT/{VIEWER_SOURCE}` of an `ocpkit paper --out OUT` run; `python benchmarks/report.py "
            f"--reuse --only --paper OUT` takes this screenshot with `benchmarks/viewer_screenshot.py`.)"
        )
    elif (ROOT / FIGURE_TARGET).is_file():
        body = (
            f"![Curved running: the runMaD model on a circle of radius 3.7 m]({FIGURE_TARGET})\n\n"
            f"(`{FIGURE_SOURCE}` of an `ocpkit paper --out OUT` run; `python benchmarks/report.py "
            f"--reuse --only --paper OUT` copies it here.)"
        )
    else:
        body = (
            f"(`python benchmarks/report.py --reuse --only --paper OUT` shows `OUT/{FIGURE_SOURCE}` of an "
            "`ocpkit paper --out OUT` run here.)"
        )
    return f"{PICTURE_BEGIN}\n{body}\n{PICTURE_END}"


def update_readme(path: Path, data: dict[str, Any]) -> None:
    text = path.read_text()
    pat = re.compile(re.escape(README_BEGIN) + ".*?" + re.escape(README_END), re.S)
    if not pat.search(text):
        raise SystemExit(f"report: {path} has no {README_BEGIN} … {README_END} block")
    text = pat.sub(lambda _: readme_block(data), text)
    pic = re.compile(re.escape(PICTURE_BEGIN) + ".*?" + re.escape(PICTURE_END), re.S)
    text = pic.sub(lambda _: picture_block(None), text)
    path.write_text(text)


# ---------------------------------------------------------------------------------------------


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="only the small-task benchmark (seconds)")
    ap.add_argument(
        "--only",
        nargs="*",
        metavar="NAME",
        choices=list(BENCHMARKS),
        help=f"run only these benchmarks (of {', '.join(BENCHMARKS)}); none with an empty list",
    )
    ap.add_argument("--paper", metavar="DIR", help="a results folder of `ocpkit paper` for the stage table")
    ap.add_argument("--paper-note", default=None, help="how that run was made (default: read from the folder)")
    ap.add_argument("--reuse", action="store_true", help="keep the figures of benchmarks not run now from --data")
    ap.add_argument("--out", help="page to write (default docs/benchmarks.md; '-' for stdout)")
    ap.add_argument("--data", help="data file (default docs/benchmarks.json)")
    ap.add_argument("--readme", help="README to update (default README.md; not with --quick unless given)")
    ap.add_argument("--nice", type=int, default=0, help="run the benchmarks with nice -n N")
    ap.add_argument("--verbose", action="store_true", help="show each benchmark's output while it runs")
    ap.add_argument(
        "--bench-args",
        action="append",
        default=[],
        metavar="NAME=ARGS",
        help="more arguments for benchmark NAME, e.g. moco_3d_moco='--studies torque --moco-max-iter 200'",
    )
    ap.add_argument(
        "--figures",
        action="append",
        default=[],
        metavar="NAME=FILE",
        help="take benchmark NAME's figures from FILE, written by its --json in an earlier run (with its "
        "--bench-args, if any, for the command shown), instead of running it",
    )
    ap.add_argument(
        "--figure",
        default=FIGURE_SOURCE,
        metavar="TASK/figures/NAME.png",
        help=f"with --paper: the figure copied to {FIGURE_TARGET} for the README (default %(default)s)",
    )
    a = ap.parse_args(argv)
    names = a.only if a.only is not None else (QUICK if a.quick else [b for b in BENCHMARKS if b not in SLOW])
    out = a.out or ("-" if a.quick else str(ROOT / "docs" / "benchmarks.md"))
    data_path = a.data or (None if a.quick else str(ROOT / "docs" / "benchmarks.json"))
    readme = a.readme or (None if a.quick else str(ROOT / "README.md"))

    extra: dict[str, list[str]] = {}
    for item in a.bench_args:
        key, sep, val = item.partition("=")
        if not sep or key not in BENCHMARKS:
            ap.error(f"--bench-args {item!r}: expected NAME=ARGS with NAME one of {', '.join(BENCHMARKS)}")
        extra[key] = shlex.split(val)
    data: dict[str, Any] = {"benchmarks": {}}
    if a.reuse and data_path and Path(data_path).is_file():
        data = json.loads(Path(data_path).read_text())
        data.setdefault("benchmarks", {})
    if names or a.paper or "machine" not in data:
        data["machine"] = machine()
    given: dict[str, Path] = {}
    for item in a.figures:
        key, sep, val = item.partition("=")
        if not sep or key not in BENCHMARKS or not Path(val).is_file():
            ap.error(
                f"--figures {item!r}: expected NAME=FILE with NAME one of {', '.join(BENCHMARKS)} and an existing FILE"
            )
        given[key] = Path(val)
    for name, path in given.items():
        script, args, _ = BENCHMARKS[name]
        figs = json.loads(path.read_text())
        data["benchmarks"][name] = {
            "command": " ".join(["python", f"benchmarks/{script}", *map(shlex.quote, [*args, *extra.get(name, [])])]),
            "exit_code": 0,
            "printed": "",
            "figures": figs,
            "machine": figs.get("machine") or machine(),  # the run's own, where it recorded them
        }
    for name in names:
        if name in given:
            continue
        data["benchmarks"][name] = run_benchmark(name, a.nice, extra.get(name), a.verbose)
        if data_path:  # after each benchmark: a later failure keeps what was measured
            Path(data_path).write_text(json.dumps(scrub(data), indent=1) + "\n")
    if a.paper:
        res = read_results(a.paper)
        ms = next((r["multistart"] for r in res["tasks"] if r.get("multistart")), None)
        note = a.paper_note or (
            f"{ms['starts']} standing start{'s' if ms['starts'] != 1 else ''}" if ms else "one result folder"
        )
        data["paper"] = {"figures": scrub_folder(res, a.paper), "date": data["machine"]["date"], "starts_note": note}
    # the README's picture: from the main job's folder, else from the pipeline benchmark just run
    source = a.paper or (
        data["benchmarks"]["tasks"]["figures"].get("folder") if "tasks" in data["benchmarks"] else None
    )
    if source and not a.quick:
        copy_figure(Path(source) / a.figure)
        if a.paper and (Path(a.paper) / VIEWER_SOURCE / "result.json").is_file():
            viewer_screenshot(Path(a.paper) / VIEWER_SOURCE)
    page = scrub(render_page(data, TEMPLATE.read_text()))
    if out == "-":
        sys.stdout.write(page)
    else:
        Path(out).write_text(page)
    if data_path:
        Path(data_path).write_text(json.dumps(scrub(data), indent=1) + "\n")
    if readme:
        update_readme(Path(readme), data)
    return 0


if __name__ == "__main__":
    sys.exit(main())
