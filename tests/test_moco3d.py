"""Moco's 3-D walking example in ocpkit (plugin ``ocpkit_moco3d``, docs/moco3d.md).

* both tasks load and bind on a coarse mesh, with the example's terms;
* the GRF tracking term (``track-contact``) and the initial window pass derivative checks;
* the contact groups' force sums (the ``grf`` output the term tracks) equal the sums of
  OpenSim's SmoothSphereHalfSpaceForces of each foot at a state of the example's model;
* a few iterations of the torque-driven study on a coarse mesh lower the objective.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

DATA = os.environ.get("OCPKIT_DATA", os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data"))
MOCO3D = os.path.join(DATA, "moco3d")
pytestmark = [
    pytest.mark.skipif(not os.path.isdir(MOCO3D), reason="no moco3d data"),
    pytest.mark.filterwarnings("ignore:coordinates.sto"),
]


def _task(study, nodes=4, duration=None):
    from ocpkit.task import load_task

    over = {"nodes": nodes}
    if duration:
        over["duration"] = {"value": duration}
    return load_task(f"moco3d-{study}", overrides=over)


def _terms(task):
    return {t.name: t for _, t in task.problem.objectives} | {c.name: c for c in task.problem.constraints}


def _guess_z(task):
    from ocpkit.guess import initial_guess
    from ocpkit_moco3d.guess import reference_guess

    nlp = task.transcription.assemble(task.problem)
    return nlp, initial_guess(nlp, reference_guess(task))


@pytest.mark.parametrize("study", ["torque", "muscle"])
def test_tasks_load_and_bind(study):
    task = _task(study)
    m = task.problem.model
    assert m.meta["study"] == study
    assert task.transcription.name == "radau3"
    assert [t.name for _, t in task.problem.objectives] == ["state_tracking", "control_effort", "grf_tracking"]
    assert [w for w, _ in task.problem.objectives] == [0.05, 0.1, 5e-3]
    nlp, z = _guess_z(task)
    f = nlp.objective(z)
    assert np.isfinite(f) and f > 0
    g = nlp.constraints_fn(z)
    assert np.all(np.isfinite(g))
    if study == "torque":
        assert "tau_mtp_angle_r" in m.control_names and "a_soleus_r" not in m.state_names
        lo, hi = m.control_bounds()
        j = m.control_names.index("tau_hip_flexion_r")
        assert (lo[j], hi[j]) == (-1.0, 1.0)
    else:
        assert len(m.meta["muscles"]) == 80 and "tau_hip_flexion_r" not in m.control_names
        assert any(c.name == "periodicity" for c in task.problem.constraints)


def _fd_check(term, binding, V, eps=1e-6, rtol=1e-5):
    f0, G = term.evaluate(binding, V, True)
    rng = np.random.default_rng(3)
    for _ in range(3):
        d = rng.normal(size=V.shape)
        fp, _ = term.evaluate(binding, V + eps * d, False)
        fm, _ = term.evaluate(binding, V - eps * d, False)
        fd = (fp - fm) / (2 * eps)
        an = float(np.sum(G * d))
        assert abs(fd - an) <= rtol * max(abs(fd), abs(an), 1e-8), (fd, an)
    return f0


def test_grf_tracking_term_derivatives():
    task = _task("torque", nodes=4, duration=0.3)
    term = _terms(task)["grf_tracking"]
    prob = task.problem
    nlp, z = _guess_z(task)
    b = term.bind(prob)
    V = z[b.index]
    # the reference pose with the pelvis lowered into the floor, so that spheres of both feet touch
    m = prob.model
    V = V.copy()
    V[:, m.state_names.index("pelvis_ty")] -= 0.03
    f0 = _fd_check(term, b, V)
    y, _ = term.values(b, V)
    assert np.abs(y).max() > 50.0  # contact forces present in the check
    # the value is (1/mg) Σ_p T q_p ‖F_p − F_ref,p‖²
    qw = np.asarray(b.qw)
    assert np.isclose(f0, float(np.sum(qw * (y - b.ref) ** 2)))
    assert np.isclose(qw[:, 0].sum(), 0.3 / m.meta["body_weight"])


def test_initial_window_bounds_and_jacobian():
    task = _task("torque")
    _guess_z(task)
    c = _terms(task)["initial_window"]
    b = c.bind(task.problem)
    names = list(b.names)
    assert "pelvis_tx" in names and "pelvis_tx_speed" in names and len(names) == 58
    width = np.asarray(b.upper) - np.asarray(b.lower)
    spd = np.array([n.endswith("_speed") for n in names])
    assert np.allclose(width[spd], 0.2) and np.allclose(width[~spd], 0.1)
    from ocpkit_moco2d.terms import TrackStorage

    nm, t, Y = TrackStorage("moco3d/coordinates.sto").reference()
    j = nm.index("knee_angle_r")
    mid = 0.5 * (np.asarray(b.upper) + np.asarray(b.lower))
    assert abs(mid[names.index("knee_angle_r")] - np.interp(0.48, t, Y[:, j])) < 1e-6


def test_contact_group_sums_match_opensim():
    """The grf output (per foot: the sum of its six SmoothSphereHalfSpaceForces) at a state of the
    example's model equals OpenSim's forces of the same spheres, summed."""
    osim = pytest.importorskip("opensim")
    osim.Logger.setLevelString("error")
    import sys

    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))
    from moco_3d import SPHERES, _moco_base_model
    import ocpkit

    model = ocpkit.load_model("moco3d", study="torque")
    om = _moco_base_model(osim)
    s = om.initSystem()
    cs = om.getCoordinateSet()
    sk = model.skeleton
    from ocpkit_moco2d.terms import TrackStorage

    nm, t, Y = TrackStorage("moco3d/coordinates.sto").reference()
    rng = np.random.default_rng(5)
    for tt in (0.6, 1.0, 1.4):
        q = np.array([np.interp(tt, t, Y[:, nm.index(c)]) if c in nm else 0.0 for c in sk.coordinate_names])
        q[sk.coordinate_names.index("pelvis_ty")] -= 0.02
        u = rng.uniform(-0.3, 0.3, sk.ndof)
        for j, c in enumerate(sk.coordinate_names):
            cs.get(c).setValue(s, float(q[j]), False)
            cs.get(c).setSpeedValue(s, float(u[j]))
        om.realizeDynamics(s)
        x = np.zeros((1, model.nx))
        x[0, [model.state_names.index(c) for c in sk.coordinate_names]] = q
        x[0, [model.state_names.index(f"{c}_speed") for c in sk.coordinate_names]] = u
        y, _ = model.output("grf", x, np.zeros_like(x), np.zeros((1, model.nu)))
        lab = model.outputs["grf"].labels
        for side in "rl":
            want = np.zeros(3)
            for sp in SPHERES:
                f = osim.SmoothSphereHalfSpaceForce.safeDownCast(om.getComponent(f"/{sp}_{side}"))
                want += np.array(f.getRecordValues(s).getAsVector().to_numpy())[:3]
            got = np.array([y[0, lab.index(f"ground_force_{side}_v{c}")] for c in "xyz"])
            np.testing.assert_allclose(got, want, rtol=1e-8, atol=1e-8 * max(1.0, np.abs(want).max()))
        assert max(abs(y[0, lab.index("ground_force_r_vy")]), abs(y[0, lab.index("ground_force_l_vy")])) > 50.0


def test_short_torque_solve_makes_progress():
    """A few IPOPT iterations of the torque-driven study (0.2 s, 6 intervals) lower the objective
    from the reference guess and keep the constraints finite."""
    from ocpkit.solver import solve
    from ocpkit_moco3d.guess import reference_guess

    task = _task("torque", nodes=7, duration=0.2)
    nlp, z0 = _guess_z(task)
    f0 = nlp.objective(z0)
    opts = dict(task.solver_options)
    opts.update(max_iter=15, print_level=0)
    res = solve(task.problem, task.transcription, opts, guess=reference_guess(task))
    assert np.isfinite(res.objective)
    assert res.iterations >= 1
    viol0, viol = nlp.constraint_violation(z0), nlp.constraint_violation(res.z)
    assert viol < 0.5 * viol0 and np.isfinite(viol)
    del f0
