"""Tests of the moco2d plugin: DeGrooteFregly2016 muscles and smooth sphere contact against
OpenSim 4.6's own force computations, derivative checks, the symmetry constraint and a coarse
tracking solve (OpenSim Moco's example2DWalking data, read from the shared data folder)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
try:
    import ocpkit_moco2d  # noqa: F401
except ImportError:  # not yet in the editable install: import from the source tree
    sys.path.insert(0, str(ROOT / "plugins"))

import ocpkit  # noqa: E402
from ocpkit.plugins import registry  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "moco2d"
if not DATA.exists():  # pragma: no cover - alternative layout
    DATA = Path("/work/shared/data/moco2d")
OSIM = DATA / "2D_gait.osim"

pytestmark = pytest.mark.skipif(not OSIM.exists(), reason="Moco 2-D walking data not available")


@pytest.fixture(scope="module")
def plugin():
    if "moco2d" not in registry().names("models"):
        import ocpkit_moco2d.plugin as P

        ocpkit.register(P, name="moco2d-test")
    return True


@pytest.fixture(scope="module")
def model(plugin):
    return ocpkit.load_model("moco2d")


@pytest.fixture(scope="module")
def osim_model():
    osim = pytest.importorskip("opensim")
    osim.Logger.setLevelString("error")
    om = osim.Model(str(OSIM))
    st = om.initSystem()
    return osim, om, st


def _random_nodes(model, n, seed, contact=True):
    """Random states inside the model bounds; pelvis low enough that feet touch the floor."""
    rng = np.random.default_rng(seed)
    sk = model.skeleton
    coords = sk.coordinate_names
    lo, hi = model.state_bounds()
    x = model.neutral_state() + np.zeros((n, model.nx))
    iq = model.ctx.x(coords)
    iu = model.ctx.x([c + "_speed" for c in coords])
    x[:, iq] = lo[iq] + (hi[iq] - lo[iq]) * rng.random((n, len(coords)))
    x[:, iu] = rng.normal(0.0, 1.0, (n, len(coords)))
    if contact:
        x[:, iq[coords.index("pelvis_ty")]] = rng.uniform(0.80, 0.92, n)
    ia = model.component("muscles").i_a
    x[:, ia] = rng.uniform(0.01, 1.0, (n, ia.size))
    return x, iq, iu, ia


def _set_state(om, st, coords, q, qd, names=(), a=()):
    cs = om.getCoordinateSet()
    for j, c in enumerate(coords):
        cs.get(c).setValue(st, float(q[j]), False)
        cs.get(c).setSpeedValue(st, float(qd[j]))
    for nm, ai in zip(names, a):
        om.getComponent("/" + nm).setActivation(st, float(ai))
    om.realizeDynamics(st)


def test_contact_matches_opensim(model, osim_model):
    osim, om, st = osim_model
    con = model.component("contact")
    coords = model.skeleton.coordinate_names
    x, iq, iu, _ = _random_nodes(model, 12, 1)
    data = model.node_data(x, np.zeros_like(x), np.zeros((12, model.nu)))
    r = con.forces(data, False)
    M = np.cross(r["pc"], r["F"])
    n_loaded = 0
    for i in range(x.shape[0]):
        _set_state(om, st, coords, x[i, iq], x[i, iu])
        for k, s in enumerate(con.spheres):
            f = osim.SmoothSphereHalfSpaceForce.safeDownCast(om.getComponent("/" + s.name))
            rec = f.getRecordValues(st)
            rv = np.array([rec.get(j) for j in range(12)])
            scale = max(np.abs(rv[:3]).max(), 1.0)  # N; tolerance 1e-8 relative, 1e-8 N floor
            n_loaded += scale > 10.0
            # force on the sphere's body (record 0:3) and, from the half-space record (force and
            # torque on ground about its origin), the moment about the ground origin
            np.testing.assert_allclose(r["F"][i, k], rv[0:3], rtol=1e-8, atol=1e-8 * scale)
            np.testing.assert_allclose(-r["F"][i, k], rv[6:9], rtol=1e-8, atol=1e-8 * scale)
            np.testing.assert_allclose(-M[i, k], rv[9:12], rtol=1e-8, atol=1e-8 * scale)
    assert n_loaded >= 5, "too few loaded spheres to be a meaningful comparison"


def test_muscle_curves_match_opensim(model, osim_model):
    """Same L and V as OpenSim → tendon force to round-off; the model's own (polynomial) L, V →
    within the path-fit error."""
    from ocpkit_moco2d.dgf import tendon_force

    osim, om, st = osim_model
    mus = model.component("muscles")
    coords = model.skeleton.coordinate_names
    x, iq, iu, ia = _random_nodes(model, 8, 2, contact=False)
    own = mus.evaluate_forces(x[:, iq], x[:, iu], x[:, ia], False)
    worst = 0.0
    for i in range(x.shape[0]):
        _set_state(om, st, coords, x[i, iq], x[i, iu], mus.names, x[i, ia])
        ms = [om.getComponent("/" + nm) for nm in mus.names]
        ms = [osim.DeGrooteFregly2016Muscle.safeDownCast(m) for m in ms]
        L = np.array([m.getLength(st) for m in ms])
        V = np.array([m.getLengtheningSpeed(st) for m in ms])
        FT = np.array([m.getTendonForce(st) for m in ms])
        mine = tendon_force(x[i, ia], L, V, mus.p, False)[0]
        np.testing.assert_allclose(mine, FT, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(own["L"][i], L, atol=5e-4)  # path polynomial: < 0.5 mm
        worst = max(worst, float(np.max(np.abs(own["FT"][i] - FT) / mus.p.Fiso)))
    assert worst < 0.005, f"tendon force differs from OpenSim by {worst:.3%} of Fiso"


def test_muscle_moment_arms_match_opensim(model, osim_model):
    osim, om, st = osim_model
    mus = model.component("muscles")
    sk = model.skeleton
    x, iq, iu, ia = _random_nodes(model, 4, 3, contact=False)
    mine = mus.paths.moment_arms(x[:, iq])
    cs = om.getCoordinateSet()
    for i in range(x.shape[0]):
        _set_state(om, st, sk.coordinate_names, x[i, iq], x[i, iu])
        for m, nm in enumerate(mus.names):
            mu = osim.Muscle.safeDownCast(om.getComponent("/" + nm))
            for j in set(mus.paths.muscle_dofs[m]):
                r = mu.computeMomentArm(st, cs.get(sk.coordinate_names[j]))
                assert abs(mine[i, m, j] - r) < 1.5e-3, (nm, sk.coordinate_names[j], mine[i, m, j], r)


def test_activation_dynamics_matches_opensim(model, osim_model):
    from ocpkit_moco2d.dgf import activation_rate

    osim, om, st = osim_model
    mus = model.component("muscles")
    rng = np.random.default_rng(4)
    a = rng.uniform(0.01, 1.0, mus.nm)
    e = rng.uniform(0.01, 1.0, mus.nm)
    mine = activation_rate(a, e, mus.p, False)[0]
    ms = [osim.DeGrooteFregly2016Muscle.safeDownCast(om.getComponent("/" + nm)) for nm in mus.names]
    for m, mu, ai in zip(range(mus.nm), ms, a):
        mu.setActivation(st, float(ai))
        assert mu.get_activation_dynamics_smoothing() == pytest.approx(mus.p.smoothing[m])
    om.realizeVelocity(st)
    controls = om.updControls(st)
    for m, mu in enumerate(ms):
        mu.setControls(osim.Vector(1, float(e[m])), controls)
    om.setControls(st, controls)
    om.realizeAcceleration(st)
    ref = np.array([mu.getStateVariableDerivativeValue(st, "activation") for mu in ms])
    np.testing.assert_allclose(mine, ref, rtol=1e-10, atol=1e-10)


def test_equations_of_motion_match_opensim(model, osim_model):
    """OpenSim's accelerations (muscles, lumbar actuator, contact, gravity) make ocpkit's EOM
    residual vanish up to the path-polynomial error (pelvis and lumbar rows: round-off)."""
    osim, om, st = osim_model
    sk, mus = model.skeleton, model.component("muscles")
    coords = sk.coordinate_names
    cs = om.getCoordinateSet()
    ms = [osim.DeGrooteFregly2016Muscle.safeDownCast(om.getComponent("/" + n)) for n in mus.names]
    lumbar = osim.CoordinateActuator.safeDownCast(om.getComponent("/lumbarAct"))
    rng = np.random.default_rng(5)
    x, iq, iu, ia = _random_nodes(model, 4, 5)
    x[:, iu] *= 0.5
    rows = [model.residual_names.index("eom_" + c) for c in coords]
    free = [coords.index(c) for c in ("pelvis_tilt", "pelvis_tx", "pelvis_ty", "lumbar")]
    for i in range(x.shape[0]):
        u = np.zeros(model.nu)
        u[: mus.nm] = rng.uniform(0.01, 1.0, mus.nm)
        u[-1] = rng.uniform(-20.0, 20.0)
        _set_state(om, st, coords, x[i, iq], x[i, iu], mus.names, x[i, ia])
        ctrl = om.updControls(st)
        for k, mu in enumerate(ms):
            mu.setControls(osim.Vector(1, float(u[k])), ctrl)
        lumbar.setControls(osim.Vector(1, float(u[-1])), ctrl)
        om.setControls(st, ctrl)
        om.realizeAcceleration(st)
        xd = np.zeros(model.nx)
        xd[iq] = x[i, iu]
        xd[iu] = [cs.get(c).getAccelerationValue(st) for c in coords]
        eom = model.residual(x[i], xd, u)[rows] * model.meta["body_weight"]  # N, N m
        assert np.abs(eom[free]).max() < 1e-6 * max(1.0, np.abs(xd[iu]).max())
        assert np.abs(eom).max() < 1.5, eom


def test_nlp_derivatives_at_a_gait_point(plugin):
    from ocpkit.solver import initial_guess
    from ocpkit.task import load_task
    from ocpkit.testing import check_nlp
    from ocpkit_moco2d.guess import reference_guess

    rng = np.random.default_rng(0)
    for name in ("moco2d-tracking", "moco2d-prediction"):
        task = load_task(name, overrides={"nodes": 6})
        guess = reference_guess(task) if name == "moco2d-tracking" else None
        nlp = task.transcription.assemble(task.problem)
        z = initial_guess(nlp, guess) + 0.01 * rng.standard_normal(nlp.n)
        if name == "moco2d-prediction":
            j = task.problem.model.state_names.index("pelvis_tx")
            z[nlp.layout.x[:, j]] = np.linspace(0.0, 0.56, nlp.layout.n_nodes)
        rep = check_nlp(nlp, z)
        assert rep.ok, str(rep)


def test_check_model(model):
    from ocpkit.testing import check_model, check_output, sample_nodes

    x, xd, u = sample_nodes(model, 25, 7)
    rep = check_model(model, x, xd, u)
    assert rep.ok, str(rep)
    assert check_output(model, "grf", x, xd, u).ok


def test_ocpkit_check_command(plugin):
    import io
    from ocpkit.testing import run_checks

    buf = io.StringIO()
    assert run_checks(["moco2d", "symmetry", "integral-effort"], samples=10, stream=buf) == 0, buf.getvalue()


def test_model_sizes_and_neutral(model):
    assert (model.nx, model.nu, model.nf) == (38, 19, 38)
    assert model.control_names[-1] == "tau_lumbar"
    # neutral pose: the lowest sphere touches the floor
    con = model.component("contact")
    x = model.neutral_state()[None]
    r = con.forces(model.node_data(x, np.zeros_like(x), np.zeros((1, model.nu))), False)
    assert np.abs(r["F"]).max() < 50.0  # f_H(0) > 0 through c_f = 1e-5


def test_swap_and_symmetry(model, plugin):
    from ocpkit_moco2d.terms import swap_sides

    assert swap_sides("knee_angle_r_speed") == "knee_angle_l_speed"
    assert swap_sides("a_soleus_l") == "a_soleus_r"
    assert swap_sides("pelvis_tx") == "pelvis_tx"
    from ocpkit.task import load_task

    task = load_task("moco2d-prediction")
    nlp = task.transcription.assemble(task.problem)
    con = next(b for b in nlp.constraints if b.term.name == "symmetry")
    term = con.term
    assert "pelvis_tx" in con.names and "tau_lumbar" in con.names
    # a mirrored state pair satisfies the constraint
    z = np.zeros(nlp.n)
    lay = nlp.layout
    sn = model.state_names
    z[lay.param("duration")] = 0.5
    z[lay.param("speed_x")] = 1.2
    z[lay.x[0, sn.index("hip_flexion_r")]] = 0.3
    z[lay.x[-1, sn.index("hip_flexion_l")]] = 0.3
    z[lay.x[-1, sn.index("pelvis_tx")]] = 0.6
    g, _ = term.evaluate(con, z[con.index], False)
    assert np.abs(g).max() < 1e-14


def test_tracking_converges(plugin):
    """A coarse (20-interval) version of moco2d-tracking converges from Moco's guess."""
    from ocpkit.solver import solve
    from ocpkit.task import load_task
    from ocpkit_moco2d.guess import reference_guess

    task = load_task("moco2d-tracking", overrides={"nodes": 21})
    res = solve(task.problem, task.transcription, task.solver_options, guess=reference_guess(task))
    assert res.success, res.status
    assert 1.0 < res.objective < 4.0
    nlp = task.transcription.assemble(task.problem)
    terms = nlp.term_values(res.z)
    assert terms["state_tracking"] < 1.5 and terms["contact"] < 1.0
