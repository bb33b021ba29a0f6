"""Tests of the generated multibody dynamics (ocpkit_osim.Skeleton)."""

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from ocpkit_osim.build import BuildError
from ocpkit_osim.multibody import Skeleton
from ocpkit_osim.osim import read_osim

RUNMAD = "/work/shared/data/runmad/runMaD.osim"
GAIT2D = "/work/shared/data/moco2d/2D_gait.osim"
pytestmark = pytest.mark.skipif(not os.path.exists(RUNMAD), reason="shared data not available")

RUNMAD_LOADED = ("calcn_r", "toes_r", "calcn_l", "toes_l")
GAIT2D_LOADED = ("calcn_r", "calcn_l")
NSTATES = 50


def _make(path, loaded, **kw):
    m = read_osim(path, **kw)
    return Skeleton.from_osim(m, loaded_bodies=loaded)


@pytest.fixture(scope="module", params=["runmad", "gait2d"])
def sk(request):
    if request.param == "runmad":
        return _make(
            RUNMAD,
            RUNMAD_LOADED,
            massless_bodies=("talus_r", "talus_l"),
            inertia_overrides={"toes_r": {"zz": 0.001}, "toes_l": {"zz": 0.001}},
        )
    return _make(GAIT2D, GAIT2D_LOADED)


@pytest.fixture(scope="module")
def oracle(sk, tmp_path_factory):
    pytest.importorskip("opensim")
    from ocpkit_osim.opensim_oracle import OpenSimOracle

    p = tmp_path_factory.mktemp("osim") / "skeleton.osim"
    sk.to_osim(p)
    return OpenSimOracle(p, sk.coordinate_names), p


def _states(sk, n, seed=0):
    rng = np.random.default_rng(seed)
    q = rng.uniform(sk.q_lower, sk.q_upper, (n, sk.ndof))
    qd = rng.uniform(-5, 5, (n, sk.ndof))
    qdd = rng.uniform(-30, 30, (n, sk.ndof))
    return q, qd, qdd


# ----------------------------------------------------------------------------- basic API
def test_basic_attributes(sk):
    assert sk.ndof == len(sk.coordinate_names) == len(sk.q_lower) == len(sk.q_default)
    assert np.all(sk.q_lower < sk.q_upper)
    if sk.ndof == 33:
        assert sk.total_mass == pytest.approx(74.9646, abs=1e-9)
        assert sk.body_names[:3] == ["pelvis", "femur_r", "tibia_r"]
        assert sk.coordinate_names[0] == "pelvis_rotation" and sk.coordinate_names[-1] == "pro_sup_l"
    assert np.allclose(sk.gravity, [0, -9.80665, 0])


def test_shapes_and_batching(sk):
    q, qd, qdd = _states(sk, 5, seed=1)
    w = np.random.default_rng(2).normal(size=(5, sk.nwrench))
    tau = sk.inverse_dynamics(q, qd, qdd, w)
    assert tau.shape == (5, sk.ndof)
    t1 = sk.inverse_dynamics(q[3], qd[3], qdd[3], w[3])
    assert t1.shape == (sk.ndof,) and np.allclose(t1, tau[3], rtol=0, atol=1e-12)
    tau2, J = sk.inverse_dynamics_jacobian(q, qd, qdd, w)
    assert np.allclose(tau2, tau, rtol=0, atol=1e-10)
    for k in ("q", "qdot", "qddot", "wrench"):
        rows, cols = sk.id_pattern[k]
        assert J[k].shape == (5, len(rows))
    for i in range(5):  # batched (two nodes per SIMD pass) equals node-by-node
        _, Ji = sk.inverse_dynamics_jacobian(q[i], qd[i], qdd[i], w[i])
        for k in J:
            assert np.array_equal(Ji[k], J[k][i])
    M = sk.mass_matrix(q)
    assert M.shape == (5, sk.ndof, sk.ndof)
    assert np.allclose(M, np.transpose(M, (0, 2, 1)), atol=1e-10)
    assert np.all(np.linalg.eigvalsh(M) > 0)
    # linearity: tau = M qdd + tau(qdd=0)
    t0 = sk.inverse_dynamics(q, qd, np.zeros_like(qdd), w)
    assert np.allclose(tau, t0 + np.einsum("nij,nj->ni", M, qdd), atol=1e-9 * np.abs(tau).max())
    fk = sk.forward_kinematics(q[0])
    assert set(fk) == set(sk.body_names)
    O, R = sk.body_poses(q)
    assert O.shape == (5, len(sk.body_names), 3) and R.shape == (5, len(sk.body_names), 3, 3)
    assert np.allclose(np.einsum("nbij,nbkj->nbik", R, R), np.eye(3), atol=1e-12)
    assert np.allclose(fk[sk.body_names[-1]][0], O[0, -1])


# ----------------------------------------------------------------------------- OpenSim
def test_inverse_dynamics_vs_opensim(sk, oracle):
    orc, _ = oracle
    q, qd, qdd = _states(sk, NSTATES, seed=3)
    tau = sk.inverse_dynamics(q, qd, qdd)
    ref = np.array([orc.inverse_dynamics(q[i], qd[i], qdd[i]) for i in range(NSTATES)])
    assert np.abs(tau - ref).max() <= 1e-8 * np.abs(ref).max()


def test_kinematics_vs_opensim(sk, oracle):
    orc, _ = oracle
    q, _, _ = _states(sk, NSTATES, seed=4)
    O, R = sk.body_poses(q)
    mk = sk.marker_positions(q)
    for i in range(NSTATES):
        ref = orc.body_poses(q[i], sk.body_names)
        for k, b in enumerate(sk.body_names):
            assert np.abs(ref[b][0] - O[i, k]).max() <= 1e-9
            assert np.abs(ref[b][1] - R[i, k]).max() <= 1e-9
        refm = orc.marker_positions(q[i])
        for nm in refm:
            assert np.abs(refm[nm] - mk[nm][i]).max() <= 1e-9
    if sk.ndof == 33:
        assert sum(nm.startswith("CP") for nm in mk) >= 16


def test_mass_matrix_vs_opensim(sk, oracle):
    orc, _ = oracle
    q, _, _ = _states(sk, 10, seed=5)
    M = sk.mass_matrix(q)
    for i in range(10):
        Mr = orc.mass_matrix(q[i])
        assert np.abs(M[i] - Mr).max() <= 1e-10 * np.abs(Mr).max()


def test_wrench_vs_opensim_prescribed_force(sk, oracle):
    """External loads: OpenSim PrescribedForce (force + torque in ground at a body point)
    versus our wrench (F, r x F + T) about the ground origin."""
    from ocpkit_osim.opensim_oracle import OpenSimOracle

    _, path = oracle
    rng = np.random.default_rng(6)
    loads = []
    for b in sk.loaded_bodies:
        loads.append((b, rng.normal(0, 300, 3), rng.normal(0, 0.1, 3), rng.normal(0, 20, 3)))
    orc = OpenSimOracle(path, sk.coordinate_names, prescribed=loads)
    q, qd, qdd = _states(sk, 20, seed=7)
    O, R = sk.body_poses(q)
    w = np.zeros((20, sk.nwrench))
    for k, (b, F, P, T) in enumerate(loads):
        i = sk.body_names.index(b)
        r = O[:, i] + R[:, i] @ P
        w[:, 6 * k : 6 * k + 3] = F
        w[:, 6 * k + 3 : 6 * k + 6] = np.cross(r, F) + T
    tau = sk.inverse_dynamics(q, qd, qdd, w)
    ref = np.array([orc.inverse_dynamics(q[i], qd[i], qdd[i]) for i in range(20)])
    assert np.abs(tau - ref).max() <= 1e-8 * np.abs(ref).max()
    # and the wrench changes the answer substantially (the test is not vacuous)
    assert np.abs(tau - sk.inverse_dynamics(q, qd, qdd)).max() > 1.0


# ----------------------------------------------------------------------------- Jacobians
def _fd(f, x, h):
    """5-point central differences of f (batched: f(X (m, d)) -> (m, r)) at x (d,);
    returns (r, d)."""
    d = x.size
    E = np.eye(d) * h
    X = np.concatenate([x + 2 * E, x + E, x - E, x - 2 * E])
    Y = f(X)
    a, b, c, e = Y[:d], Y[d : 2 * d], Y[2 * d : 3 * d], Y[3 * d :]
    return ((-a + 8 * b - 8 * c + e) / (12 * h)).T


@st.composite
def state_strategy(draw, sk):
    u = lambda lo, hi: st.floats(lo, hi, allow_nan=False, allow_infinity=False)
    q = np.array([draw(u(a, b)) for a, b in zip(sk.q_lower, sk.q_upper)])
    qd = np.array(draw(st.lists(u(-5, 5), min_size=sk.ndof, max_size=sk.ndof)))
    qdd = np.array(draw(st.lists(u(-30, 30), min_size=sk.ndof, max_size=sk.ndof)))
    w = np.array(draw(st.lists(u(-500, 500), min_size=sk.nwrench, max_size=sk.nwrench)))
    return q, qd, qdd, w


def _check_block(J, Jfd, pattern_dense, tol=1e-6):
    scale = np.maximum(np.abs(J), 1.0)
    err = np.abs(J - Jfd) / scale
    assert err.max() <= tol, f"max rel error {err.max():.3g}"
    # every finite-difference non-zero is in the declared pattern
    assert not np.any((np.abs(Jfd) > 1e-7) & ~pattern_dense)


def _dense_pattern(sk, key, ncol):
    P = np.zeros((sk.ndof, ncol), bool)
    r, c = sk.id_pattern[key]
    P[r, c] = True
    return P


def test_jacobians_vs_fd(sk):
    @settings(max_examples=20, deadline=None, suppress_health_check=list(HealthCheck))
    @given(state_strategy(sk))
    def check(state):
        q, qd, qdd, w = state
        nd, nw = sk.ndof, sk.nwrench
        _, J = sk.inverse_dynamics_jacobian(q, qd, qdd, w)
        ones = lambda a, m: np.broadcast_to(a, (m, a.size))
        blocks = {
            # h = 1e-5 for q: a cubic spline of the model (its knee couplers) has a jump in its
            # third derivative at a knot, where the stencil's error is O(h), not O(h⁴): at
            # knee_angle_l = −0.5236, a point Hypothesis drew, 3.8e-5, 3.8e-6 and 3.6e-7 at
            # h = 1e-3, 1e-4 and 1e-5, and 6.6e-10 at 1e-4 a hundredth of a radian away
            "q": (q, lambda X: sk.inverse_dynamics(X, ones(qd, len(X)), ones(qdd, len(X)), ones(w, len(X))), 1e-5, nd),
            "qdot": (
                qd,
                lambda X: sk.inverse_dynamics(ones(q, len(X)), X, ones(qdd, len(X)), ones(w, len(X))),
                1e-3,
                nd,
            ),
            "qddot": (
                qdd,
                lambda X: sk.inverse_dynamics(ones(q, len(X)), ones(qd, len(X)), X, ones(w, len(X))),
                1e-2,
                nd,
            ),
            "wrench": (
                w,
                lambda X: sk.inverse_dynamics(ones(q, len(X)), ones(qd, len(X)), ones(qdd, len(X)), X),
                1e-2,
                nw,
            ),
        }
        for key, (x0, f, h, ncol) in blocks.items():
            Jd = sk.dense_jacobian(key, J[key])
            _check_block(Jd, _fd(f, x0, h), _dense_pattern(sk, key, ncol))

    check()


def test_body_kinematics_vs_fd(sk):
    bodies = list(sk.loaded_bodies) + [sk.body_names[0], sk.body_names[-1]]

    @settings(max_examples=10, deadline=None, suppress_health_check=list(HealthCheck))
    @given(state_strategy(sk))
    def check(state):
        q, qd, _, _ = state
        nd = sk.ndof
        K = sk.body_kinematics(q[None], qd[None], bodies)
        O, R = sk.body_poses(q[None])
        idx = [sk.body_names.index(b) for b in bodies]
        assert np.allclose(K["O"][0], O[0, idx], atol=1e-14)
        assert np.allclose(K["R"][0], R[0, idx], atol=1e-14)
        k = len(bodies)

        def kin_of(Q, QD):
            r = sk.body_kinematics(Q, QD, bodies)
            return np.concatenate(
                [
                    r["O"].reshape(len(Q), -1),
                    r["R"].reshape(len(Q), -1),
                    r["v_O"].reshape(len(Q), -1),
                    r["omega"].reshape(len(Q), -1),
                ],
                1,
            )

        ones = lambda a, m: np.broadcast_to(a, (m, a.size))
        Jq = _fd(lambda X: kin_of(X, ones(qd, len(X))), q, 1e-4)  # (rows, nd)
        Jqd = _fd(lambda X: kin_of(ones(q, len(X)), X), qd, 1e-3)
        nO, nR = 3 * k, 9 * k
        got_q = np.concatenate(
            [
                K["dO_dq"][0].reshape(nO, nd),
                K["dR_dq"][0].reshape(nR, nd),
                K["dvO_dq"][0].reshape(nO, nd),
                K["domega_dq"][0].reshape(nO, nd),
            ]
        )
        got_qd = np.concatenate(
            [np.zeros((nO + nR, nd)), K["dvO_dqdot"][0].reshape(nO, nd), K["domega_dqdot"][0].reshape(nO, nd)]
        )
        for got, fd in ((got_q, Jq), (got_qd, Jqd)):
            err = np.abs(got - fd) / np.maximum(np.abs(got), 1.0)
            assert err.max() <= 1e-6
        # velocities are consistent with the position Jacobians and the ancestor supports
        assert np.allclose(K["v_O"][0], K["dO_dq"][0] @ qd, atol=1e-10)
        assert np.allclose(K["dvO_dqdot"][0], K["dO_dq"][0], atol=1e-12)
        Rdot = K["dR_dq"][0] @ qd
        W = np.einsum("kij,klj->kil", Rdot, K["R"][0])
        assert np.allclose(W[:, 2, 1], K["omega"][0][:, 0], atol=1e-9)
        assert np.allclose(W[:, 0, 2], K["omega"][0][:, 1], atol=1e-9)
        assert np.allclose(W[:, 1, 0], K["omega"][0][:, 2], atol=1e-9)
        for j, b in enumerate(bodies):
            anc = sk.ancestor_dofs(b)
            other = [i for i in range(nd) if i not in anc]
            rows = [j * 3 + c for c in range(3)]
            assert np.abs(Jq[rows][:, other]).max(initial=0.0) <= 1e-9
            assert not np.any(got_q[rows][:, other])

    check()


# ----------------------------------------------------------------------------- cache / build
def test_cache_reload_builds_nothing(sk):
    """A second skeleton of the same model loads the cached library: no file of its cache
    folder is written again (no generation, no compilation)."""
    from pathlib import Path

    def files():
        return {p.name: (p.stat().st_mtime_ns, p.stat().st_size) for p in Path(sk.libdir).iterdir()}

    before = files()
    m = sk.model
    sk2 = Skeleton.from_osim(m, loaded_bodies=sk.loaded_bodies)
    assert sk2.libdir == sk.libdir
    assert files() == before
    q, qd, qdd = _states(sk, 3, seed=9)
    assert np.array_equal(sk2.inverse_dynamics(q, qd, qdd), sk.inverse_dynamics(q, qd, qdd))


def test_missing_compiler_raises_build_error(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/cc")
    m = read_osim(GAIT2D)
    with pytest.raises(BuildError) as ei:
        Skeleton.from_osim(m, loaded_bodies=(), cache_dir=tmp_path / "cache")
    msg = str(ei.value)
    assert "/nonexistent/cc" in msg and "\n" not in msg
    # nothing half-built left behind as a cache entry
    root = tmp_path / "cache"
    assert not [p for p in root.iterdir() if not p.name.startswith(".")] if root.exists() else True


def test_compiler_error_reports_first_error_line(tmp_path, monkeypatch):
    monkeypatch.setenv("CC", "gcc -DOCP_BOGUS=1 -include /nonexistent_header.h")
    m = read_osim(GAIT2D)
    with pytest.raises(BuildError, match="command failed: gcc.*nonexistent_header"):
        Skeleton.from_osim(m, loaded_bodies=(), cache_dir=tmp_path / "cache")


# ----------------------------------------------------------------------------- synthetic model
def _synthetic_osim(path, seed=0):
    """A v4 model exercising what runMaD/2D_gait do not: oblique axes, offset frames with
    non-zero orientations in parent and child, Polynomial/Multiplier/NaturalCubicSpline/SimmSpline
    functions, a coordinate driving rotation and translation, a locked coordinate with a
    non-zero default, Pin/Slider/Weld joints, products of inertia."""
    rng = np.random.default_rng(seed)
    v = lambda a: " ".join(repr(float(x)) for x in a)
    bodies, joints = [], []

    def body(name):
        d = rng.uniform(0.05, 0.2, 3)
        I = [d[0] + d[1], d[1] + d[2], d[0] + d[2]] + list(rng.uniform(-0.01, 0.01, 3))
        bodies.append(
            f"<Body name='{name}'><mass>{rng.uniform(1, 5)}</mass>"
            f"<mass_center>{v(rng.normal(0, 0.1, 3))}</mass_center><inertia>{v(I)}</inertia></Body>"
        )

    def frames(jn, parent, child):
        out = []
        for nm, owner in ((f"{jn}_p", parent), (f"{jn}_c", child)):
            sp = "/ground" if owner == "ground" else f"/bodyset/{owner}"
            out.append(
                f"<PhysicalOffsetFrame name='{nm}'><socket_parent>{sp}</socket_parent>"
                f"<translation>{v(rng.normal(0, 0.2, 3))}</translation>"
                f"<orientation>{v(rng.uniform(-1, 1, 3))}</orientation></PhysicalOffsetFrame>"
            )
        return "<frames>" + "".join(out) + "</frames>"

    def coord(nm, lo, hi, default=0.0, locked=False):
        return (
            f"<Coordinate name='{nm}'><range>{lo} {hi}</range><default_value>{default}</default_value>"
            f"<locked>{'true' if locked else 'false'}</locked></Coordinate>"
        )

    def axis(nm, ax, coords, func):
        return (
            f"<TransformAxis name='{nm}'><coordinates>{coords}</coordinates><axis>{v(ax)}</axis>"
            f"<function>{func}</function></TransformAxis>"
        )

    lin = lambda a, b: f"<LinearFunction><coefficients>{a} {b}</coefficients></LinearFunction>"
    const = lambda c: f"<Constant><value>{c}</value></Constant>"
    xs = np.linspace(-1, 1, 6)
    simm = f"<SimmSpline><x>{v(xs)}</x><y>{v(0.05 * rng.normal(size=6))}</y></SimmSpline>"
    nat = f"<NaturalCubicSpline><x>{v(xs)}</x><y>{v(0.05 * rng.normal(size=6))}</y></NaturalCubicSpline>"
    poly = "<PolynomialFunction><coefficients>0.02 -0.1 0.7 0.05</coefficients></PolynomialFunction>"
    mult = f"<MultiplierFunction><function>{simm}</function><scale>-1.7</scale></MultiplierFunction>"

    for b in ("b1", "b2", "b3", "b4", "b5", "b6"):
        body(b)
    ax = lambda: rng.normal(size=3)
    # b1: 6-dof custom joint from ground
    joints.append(
        "<CustomJoint name='j1'><socket_parent_frame>j1_p</socket_parent_frame><socket_child_frame>j1_c"
        "</socket_child_frame><coordinates>"
        + coord("r1", -1.5, 1.5)
        + coord("r2", -1.5, 1.5)
        + coord("r3", -1.5, 1.5)
        + coord("t1", -1, 1)
        + coord("t2", -1, 1)
        + coord("t3", -1, 1)
        + "</coordinates>"
        + frames("j1", "ground", "b1")
        + "<SpatialTransform>"
        + axis("rotation1", ax(), "r1", lin(1, 0))
        + axis("rotation2", ax(), "r2", lin(-1, 0.1))
        + axis("rotation3", ax(), "r3", poly)
        + axis("translation1", ax(), "t1", lin(1, 0))
        + axis("translation2", ax(), "t2", lin(1, 0))
        + axis("translation3", ax(), "t3", lin(1, 0))
        + "</SpatialTransform></CustomJoint>"
    )
    # b2: knee-like coupled joint, rotation + spline translations of the same coordinate
    joints.append(
        "<CustomJoint name='j2'><socket_parent_frame>j2_p</socket_parent_frame><socket_child_frame>j2_c"
        "</socket_child_frame><coordinates>"
        + coord("k", -1.6, 1.6)
        + coord("lk", -1, 1, 0.4, True)
        + "</coordinates>"
        + frames("j2", "b1", "b2")
        + "<SpatialTransform>"
        + axis("rotation1", ax(), "k", lin(1, 0))
        + axis("rotation2", ax(), "lk", lin(1, 0))
        + axis("rotation3", ax(), "", const(0.3))
        + axis("translation1", [1, 0, 0], "k", simm)
        + axis("translation2", [0, 1, 0], "k", nat)
        + axis("translation3", [0, 0, 1], "k", mult)
        + "</SpatialTransform></CustomJoint>"
    )
    joints.append(
        "<PinJoint name='j3'><socket_parent_frame>j3_p</socket_parent_frame><socket_child_frame>"
        "j3_c</socket_child_frame><coordinates>"
        + coord("p", -2, 2)
        + "</coordinates>"
        + frames("j3", "b2", "b3")
        + "</PinJoint>"
    )
    joints.append(
        "<SliderJoint name='j4'><socket_parent_frame>j4_p</socket_parent_frame><socket_child_frame>"
        "j4_c</socket_child_frame><coordinates>"
        + coord("s", -0.5, 0.5)
        + "</coordinates>"
        + frames("j4", "b3", "b4")
        + "</SliderJoint>"
    )
    joints.append(
        "<WeldJoint name='j5'><socket_parent_frame>j5_p</socket_parent_frame><socket_child_frame>"
        "j5_c</socket_child_frame>" + frames("j5", "b4", "b5") + "</WeldJoint>"
    )
    joints.append(
        "<PlanarJoint name='j6'><socket_parent_frame>j6_p</socket_parent_frame><socket_child_frame>"
        "j6_c</socket_child_frame><coordinates>"
        + coord("pz", -2, 2)
        + coord("px", -1, 1)
        + coord("py", -1, 1)
        + "</coordinates>"
        + frames("j6", "b1", "b6")
        + "</PlanarJoint>"
    )
    xml = (
        "<?xml version='1.0' encoding='UTF-8'?><OpenSimDocument Version='40000'><Model name='synth'>"
        "<gravity>0.3 -9.81 0.2</gravity><BodySet name='bodyset'><objects>"
        + "".join(bodies)
        + "</objects></BodySet><JointSet name='jointset'><objects>"
        + "".join(joints)
        + "</objects></JointSet></Model></OpenSimDocument>"
    )
    path.write_text(xml)
    return path


@pytest.mark.parametrize("seed", [0])
def test_synthetic_model_vs_opensim(tmp_path, seed):
    pytest.importorskip("opensim")
    from ocpkit_osim.opensim_oracle import OpenSimOracle

    src = _synthetic_osim(tmp_path / "synth.osim", seed)
    m = read_osim(src)
    assert m.coordinate_names == ["r1", "r2", "r3", "t1", "t2", "t3", "k", "p", "s", "pz", "px", "py"]
    sk = Skeleton.from_osim(m, loaded_bodies=("b5", "b2"))
    out = tmp_path / "skel.osim"
    sk.to_osim(out)
    orc = OpenSimOracle(out, sk.coordinate_names)
    q, qd, qdd = _states(sk, 30, seed=seed + 10)
    q[:5, 6] = np.array([-1.6, -1.2, 1.05, 1.3, 1.6])  # knee outside the spline knots
    tau = sk.inverse_dynamics(q, qd, qdd)
    ref = np.array([orc.inverse_dynamics(q[i], qd[i], qdd[i]) for i in range(len(q))])
    assert np.abs(tau - ref).max() <= 1e-8 * np.abs(ref).max()
    O, R = sk.body_poses(q)
    for i in range(len(q)):
        bp = orc.body_poses(q[i], sk.body_names)
        for k, b in enumerate(sk.body_names):
            assert np.abs(bp[b][0] - O[i, k]).max() <= 1e-9
            assert np.abs(bp[b][1] - R[i, k]).max() <= 1e-9
    # Jacobians on this model too (numpy-random states)
    w = np.random.default_rng(seed).normal(0, 50, (3, sk.nwrench))
    for i in range(3):
        _, J = sk.inverse_dynamics_jacobian(q[i], qd[i], qdd[i], w[i])
        f = lambda X: sk.inverse_dynamics(
            X,
            np.broadcast_to(qd[i], X.shape),
            np.broadcast_to(qdd[i], X.shape),
            np.broadcast_to(w[i], (len(X), sk.nwrench)),
        )
        _check_block(sk.dense_jacobian("q", J["q"]), _fd(f, q[i], 1e-4), _dense_pattern(sk, "q", sk.ndof))
