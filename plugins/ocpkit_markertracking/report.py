"""Metrics, OpenSim files, figures and ``report.md`` of a marker-tracking results folder."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ocpkit.results import RESULT_JSON, Result, atomic_write_bytes

from .metrics import evaluation_terms, ik_marker_error, report_table, simulation_errors
from .pipeline import MOTIONS, SIMULATIONS, motion_task

TITLES = {"straight-running": "straight running", "curved-running": "curved running", "vcut": "v-cut"}
PAPER = (
    "Nitschke et al. 2023 (v-cut, 10 participants): marker RMSD of inverse kinematics 7.6 ± 5.1 mm, "
    "marker tracking 9.5 ± 6.2 mm, coordinate tracking 16.8 ± 10.5 mm."
)


def result_task(out: Path, name: str, result: Result):
    """The built task of a simulation result (motions with their standing offset)."""
    from ocpkit.task import load_task

    if name.startswith("standing"):
        return load_task(name)
    std = Result.load(out / f"standing-{name.rsplit('-', 1)[1]}")
    return motion_task(name, std)


def result_metrics(out: Path, name: str) -> dict | None:
    """Metrics of ``out/name`` (also written to ``out/name/metrics.json``); None without a result."""
    folder = out / name
    if not (folder / RESULT_JSON).exists():
        return None
    res = Result.load(folder)
    task = result_task(out, name, res)
    m = simulation_errors(task, res)
    m.update(
        {
            "name": name,
            "status": res.status,
            "iterations": res.iterations,
            "wall_time": res.wall_time,
            "cpu_time": res.cpu_time,
            "objective": res.objective,
            "constraint_violation": res.constraint_violation,
        }
    )
    ms = folder / "multistart.json"
    if ms.exists():
        s = json.loads(ms.read_text())
        m["multistart"] = {
            "starts": s["starts"],
            "converged": s["converged"],
            "wall_time": s["wall_time"],
            "objectives": sorted(r["objective"] for r in s["runs"] if r.get("success")),
        }
    atomic_write_bytes(folder / "metrics.json", (json.dumps(m, indent=1) + "\n").encode())
    return m


def result_files(out: Path, name: str) -> dict:
    """OpenSim files (states.sto, controls.sto, grf.mot) of ``out/name`` in ``out/name/opensim``."""
    export_opensim = _exporter()
    res = Result.load(out / name)
    task = result_task(out, name, res)
    return export_opensim(res, task.problem.model, out / name / "opensim")


def _exporter():
    from ocpkit_osim.export import export_opensim

    return export_opensim


def figures(out: Path, motion: str) -> list[Path]:
    """Angles, GRF and marker overlay of one motion's two simulations (PNG files in ``out``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sims = {}
    for k in ("marker", "angle"):
        f = out / f"{motion}-{k}"
        if (f / RESULT_JSON).exists():
            res = Result.load(f)
            task = result_task(out, f"{motion}-{k}", res)
            b = evaluation_terms(task)
            sims[k] = {b_: b[b_].term.tracked(b[b_], res.z) for b_ in b}
    if not sims:
        return []
    any_ = next(iter(sims.values()))
    n = any_["angle"].model.shape[0]
    pct = np.linspace(0, 100, n)
    paths = []
    style = {"marker": ("C0", "marker tracking"), "angle": ("C3", "angle tracking")}
    # angles
    A = any_["angle"]
    fig, axs = plt.subplots(5, 6, figsize=(18, 13), sharex=True)
    for j, (ax, nm) in enumerate(zip(axs.ravel(), A.names)):
        ax.plot(pct, A.scale * A.data[:, j], "k--", lw=1.2, label="inverse kinematics")
        for k, t in sims.items():
            ax.plot(pct, t["angle"].scale * t["angle"].model[:, j], color=style[k][0], lw=1.2, label=style[k][1])
        ax.set_title(nm, fontsize=9)
    axs[0, 0].legend(fontsize=7)
    for ax in axs[-1]:
        ax.set_xlabel("motion (%)")
    fig.suptitle(f"{TITLES[motion]}: joint angles (deg)")
    fig.tight_layout()
    p = out / f"{motion}-angles.png"
    fig.savefig(p, dpi=80)
    plt.close(fig)
    paths.append(p)
    # GRF
    G = any_["grf"]
    fig, axs = plt.subplots(2, 3, figsize=(13, 6), sharex=True)
    for j, (ax, nm) in enumerate(zip(axs.ravel(), G.names)):
        ax.plot(pct, G.scale * G.data[:, j], "k--", lw=1.2, label="measured")
        for k, t in sims.items():
            ax.plot(pct, t["grf"].scale * t["grf"].model[:, j], color=style[k][0], lw=1.2, label=style[k][1])
        ax.set_title(f"{nm} (BW%)", fontsize=9)
    axs[0, 0].legend(fontsize=7)
    fig.tight_layout()
    p = out / f"{motion}-grf.png"
    fig.savefig(p, dpi=80)
    plt.close(fig)
    paths.append(p)
    # marker overlay: top view of the paths, side view at three instants
    M = any_["marker"]
    fig, axs = plt.subplots(1, 2, figsize=(14, 6))
    meas = M.scale * M.data.reshape(n, -1, 3)
    for k, t in sims.items():
        sim = t["marker"].scale * t["marker"].model.reshape(n, -1, 3)
        axs[0].plot(sim[:, :, 0], sim[:, :, 2], color=style[k][0], lw=0.6)
        for i in (0, n // 2, n - 1):
            axs[1].plot(sim[i, :, 0], sim[i, :, 1], "o", color=style[k][0], ms=3, label=style[k][1] if i == 0 else None)
    axs[0].plot(meas[:, :, 0], meas[:, :, 2], "k--", lw=0.6)
    for i in (0, n // 2, n - 1):
        axs[1].plot(meas[i, :, 0], meas[i, :, 1], "kx", ms=4, label="measured" if i == 0 else None)
    axs[0].set_title("marker paths, top view (x forward, z right; mm)")
    axs[0].axis("equal")
    axs[1].set_title("markers at 0, 50, 100 % (side view, x-y; mm)")
    axs[1].axis("equal")
    axs[1].legend()
    fig.tight_layout()
    p = out / f"{motion}-markers.png"
    fig.savefig(p, dpi=80)
    plt.close(fig)
    paths.append(p)
    return paths


def write_report(out: str | Path, with_figures: bool = True, with_files: bool = True) -> Path:
    """Write ``out/report.md`` (and every simulation's metrics.json, OpenSim files, figures)."""
    out = Path(out)
    rows = []
    for name in SIMULATIONS:
        m = result_metrics(out, name)
        if m is None:
            continue
        rows.append(m)
        if with_files:
            result_files(out, name)
    lines = [
        "# Marker and GRF tracking: Participant_02",
        "",
        "RMSE of every simulation against all data of its trial window (markers: measured; angles and "
        "pelvis translations: inverse kinematics; GRF: measured, all components of the motions, the "
        "vertical ones of standing), whatever it tracked. Marker distance: mean ± SD over the markers of "
        "each marker's RMS 3-D distance.",
        "",
    ]
    ik = []
    for name in ("standing",) + MOTIONS:
        trial = {
            "standing": ("npose", 9),
            "straight-running": ("straight_running", "cycle"),
            "curved-running": ("curved_running", "cycle"),
            "vcut": ("vcut", "cycle"),
        }[name]
        from .terms import DATA

        e = ik_marker_error(DATA, *trial)
        e["name"] = f"{name}: inverse kinematics"
        ik.append(e)
    lines.append(report_table(rows + ik))
    lines += ["", PAPER, ""]
    if with_figures:
        for mo in MOTIONS:
            for p in figures(out, mo):
                lines.append(f"![{p.stem}]({p.name})")
        lines.append("")
    p = out / "report.md"
    atomic_write_bytes(p, "\n".join(lines).encode())
    return p
