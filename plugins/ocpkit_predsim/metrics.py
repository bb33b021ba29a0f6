"""The full gait cycle of a half-cycle result, PredSim's spatio-temporal measures, and its files.

A result of a task with the ``gait-symmetry`` constraint is half a gait cycle; the second half
is its mirror (the constraint's own map, :func:`ocpkit_predsim.constraints.mirror_map`) moved
forward by the distance travelled.  As PredSim does (``OCP/OCP_formulation.m``,
``getStancePhaseSimulation.m``, ``PostProcess_ground_reaction.m``,
``PostProcess_spatio_temporal.m``), on the 2N mesh points of the full cycle:

* stance: the vertical ground reaction of a foot above the threshold body mass/3 (PredSim's
  ``model_info.mass/3``, 20.7 for 62 kg), raised by 1 until some point is below it;
* the cycle starts at the right foot's initial contact (the forward coordinate kept continuous);
* stance and swing of each foot, double support and flight in % of the cycle; the stride frequency
  1/(2T); the step width |mean COP_z,r − mean COP_z,l| over each foot's stance, the centre of
  pressure from each foot's force and moment about the ground origin (COP_x = M_z/F_y,
  COP_z = −M_x/F_y).

Metrics (``ocpkit_result_metrics``): ``stride_frequency`` (Hz), ``stance_r``, ``swing_r``,
``stance_l``, ``swing_l``, ``double_support`` and ``flight`` (neither foot in stance; % of the
cycle: walking has double support and no flight, running the reverse), ``step_width`` (m),
``distance_per_cycle`` (m), ``speed`` (m/s).  Files (``ocpkit_result_files``):
``opensim/states.sto``, ``controls.sto`` and ``grf.mot`` of the full cycle (replacing the osim
plugin's half-cycle files; the half cycle stays in ``trajectories.npz``) and, with the energy
plugin, ``opensim/metabolic_rates.sto``: the per-muscle metabolic rates of the full cycle (the
energy plugin's ``metabolic_rates.sto`` beside ``result.json`` is the half cycle's).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ocpkit.plugin import Result

__all__ = ["GaitCycle", "gait_cycle", "is_half_cycle", "spatiotemporal", "foot_loads"]


def _symmetry_spec(spec: dict) -> dict | None:
    for c in (spec or {}).get("constraints", []) or []:
        if c.get("type") == "gait-symmetry":
            return dict(c.get("options") or {})
    return None


def is_half_cycle(result: Result) -> bool:
    """Whether ``result`` is a half gait cycle (its task has a ``gait-symmetry`` constraint)."""
    return _symmetry_spec(result.task_spec) is not None and result.n_nodes >= 3


@dataclass
class GaitCycle:
    """A full gait cycle on mesh points: ``t`` (2N,), ``x`` (2N, nx), ``u`` (2N, nu), starting at the
    right foot's initial contact; ``grf_r``/``grf_l`` (2N, 3) N and ``cop_r``/``cop_l`` (2N, 3)
    m (zero out of stance), ``stance_r``/``stance_l`` (2N,) bool, the ``threshold`` (N),
    ``shift`` (mesh points the cycle was rotated by), ``distance`` per cycle (m), the
    half-cycle ``duration`` T (s) and ``xdot`` (2N, nx), the state derivatives (mirrored as the
    states)."""

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray
    state_names: list
    control_names: list
    grf_r: np.ndarray
    grf_l: np.ndarray
    cop_r: np.ndarray
    cop_l: np.ndarray
    stance_r: np.ndarray
    stance_l: np.ndarray
    threshold: float
    shift: int
    distance: float
    duration: float
    xdot: np.ndarray | None = None

    def state(self, name: str) -> np.ndarray:
        return self.x[:, self.state_names.index(name)]


def foot_loads(model, x, u):
    """Per foot of the model's contact spheres (``meta["feet"]``, ``r`` and ``l``): force F (n, 3),
    moment about the ground origin M (n, 3), from the spheres' forces and contact points."""
    from ocpkit_osim.contact import SmoothSphereContact

    c = model.component("contact")
    data = model.node_data(x, np.zeros_like(x), u)
    data.reader = None
    r = SmoothSphereContact.forces(c, data, False)
    F, pc = r["F"], r["pc"]
    M = np.cross(pc, F)
    names = [s.name for s in c.spheres]
    out = {}
    for foot, spheres in (model.meta.get("feet") or {}).items():
        idx = [names.index(s) for s in spheres]
        out[foot] = (F[:, idx].sum(axis=1), M[:, idx].sum(axis=1))
    return out


def _mirror(model, spec):
    from .constraints import GaitSymmetry

    g = GaitSymmetry(**{k: v for k, v in spec.items() if k in ("opposite", "forward", "sides", "exclude")})
    partner, sign, free = g.resolved(model)
    return partner, sign, free, g.forward


def _control_mirror(model):
    from .constraints import mirror_name

    cn = list(model.control_names)
    pos = {n: i for i, n in enumerate(cn)}
    partner = np.array([pos.get(mirror_name(n) or n, i) for i, n in enumerate(cn)], int)
    return partner, np.ones(len(cn))


def gait_cycle(result: Result, model=None) -> GaitCycle:
    """The full gait cycle of a half-cycle result (module docstring)."""
    from ocpkit.plugin import model_for

    from .constraints import full_cycle

    model = model or model_for(result)
    spec = _symmetry_spec(result.task_spec) or {}
    partner, sign, free, fwd = _mirror(model, spec)
    sn = list(result.state_names)
    if sn != list(model.state_names):
        raise ValueError(f"result {result.task}: its states are not its model's")
    j = sn.index(fwd)
    x, u = np.asarray(result.x, float), np.asarray(result.u, float)
    d = float(x[-1, j] - x[0, j])
    xf, uf = full_cycle(sn, x, u, partner, sign, free, j, d, _control_mirror(model))
    xdf, _ = full_cycle(sn, np.asarray(result.xdot, float), u, partner, sign, free, j, 0.0, _control_mirror(model))
    xf, uf, xdf = xf[:-1], uf[:-1], xdf[:-1]  # 2N mesh points; the last is the first one cycle later
    T = float(result.params["duration"])
    n2 = xf.shape[0]
    t = np.arange(n2) * (2 * T / n2)
    loads = foot_loads(model, xf, uf)
    (Fr, Mr), (Fl, Ml) = loads["r"], loads["l"]
    thr = float(model.meta.get("body_mass", 0.0)) / 3.0
    start = thr
    while not np.any(np.concatenate([Fr[:, 1], Fl[:, 1]]) < thr) and thr - start <= 200:
        thr += 1.0
    st_r, st_l = Fr[:, 1] >= thr, Fl[:, 1] >= thr
    # rotate to the right foot's first initial contact (PredSim: stance rising edge, cyclic)
    prev = np.roll(st_r, 1)
    rise = np.nonzero(st_r & ~prev)[0]
    k = int(rise[0]) if rise.size else 0
    order = np.r_[k:n2, 0:k]
    xf, uf, xdf = xf[order], uf[order], xdf[order]
    xf[n2 - k :, j] += 2 * d  # the points taken from the start continue forward
    xf[:, j] -= xf[0, j]
    Fr, Mr, Fl, Ml = Fr[order], Mr[order], Fl[order], Ml[order]
    st_r, st_l = Fr[:, 1] > thr, Fl[:, 1] > thr

    def cop(F, M, st):
        p = np.zeros_like(F)
        p[st, 0] = M[st, 2] / F[st, 1]
        p[st, 2] = -M[st, 0] / F[st, 1]
        return p

    return GaitCycle(
        t,
        xf,
        uf,
        sn,
        list(result.control_names),
        Fr,
        Fl,
        cop(Fr, Mr, st_r),
        cop(Fl, Ml, st_l),
        st_r,
        st_l,
        thr,
        k,
        2 * d,
        T,
        xdf,
    )


def spatiotemporal(gc: GaitCycle) -> dict:
    """PredSim's spatio-temporal measures of a full cycle (module docstring)."""
    n = gc.t.size
    sr, sl = gc.stance_r, gc.stance_l
    stance_r, stance_l = 100.0 * sr.sum() / n, 100.0 * sl.sum() / n
    width = abs(float(np.mean(gc.cop_r[sr, 2])) - float(np.mean(gc.cop_l[sl, 2]))) if sr.any() and sl.any() else None
    return {
        "stride_frequency": 1.0 / (2.0 * gc.duration),
        "stance_r": stance_r,
        "swing_r": 100.0 - stance_r,
        "stance_l": stance_l,
        "swing_l": 100.0 - stance_l,
        "double_support": 100.0 * float(np.sum(sr & sl)) / n,
        "flight": 100.0 * float(np.sum(~sr & ~sl)) / n,
        "step_width": width,
        "distance_per_cycle": gc.distance,
        "speed": gc.distance / (2.0 * gc.duration),
    }


def write_cycle_files(result: Result, folder, model=None) -> list:
    """``states.sto``, ``controls.sto`` and ``grf.mot`` of the full cycle into ``folder``, and
    with the energy plugin ``metabolic_rates.sto`` (W per muscle and ``total``, PredSim's
    Bhargava model, as ``R.metabolics.Bhargava2004``) of the full cycle."""
    from ocpkit.plugin import model_for
    from ocpkit_osim.export import export_opensim

    model = model or model_for(result)
    gc = gait_cycle(result, model)
    full = Result(
        status=result.status,
        message=result.message,
        iterations=result.iterations,
        objective=result.objective,
        terms=dict(result.terms),
        constraint_violation=result.constraint_violation,
        wall_time=result.wall_time,
        cpu_time=result.cpu_time,
        callback_time=result.callback_time,
        x=gc.x,
        u=gc.u,
        xdot=gc.xdot,
        params={**result.params, "duration": float(gc.t[-1])},
        state_names=gc.state_names,
        control_names=gc.control_names,
        z=np.zeros(0),
        task=f"{result.task}_gait_cycle" if result.task else "gait_cycle",
        model=result.model,
        task_spec=result.task_spec,
    )
    files = list(export_opensim(full, model, folder).values())
    try:
        from ocpkit_energy.metrics import write_rates
    except ImportError:  # the energy plugin is optional
        return files
    return files + list(write_rates(full, folder) or [])
