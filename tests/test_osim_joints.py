"""Joints, couplers and functions of the .osim reader beyond a plain tree of CustomJoints:
UniversalJoint, GimbalJoint, a walker-knee CustomJoint (one coordinate driving three rotations
and three translations), a CoordinateCouplerConstraint (the dependent coordinate eliminated),
every supported function type; the generated skeleton versus OpenSim and versus independent
references (an analytic Lagrangian; Christoffel symbols of OpenSim's own mass matrix)."""

import numpy as np
import pytest
import sympy as sp

from ocpkit_osim.multibody import Skeleton
from ocpkit_osim.opensim_oracle import christoffel_velocity_terms
from ocpkit_osim.osim import OsimError, read_osim

V = lambda a: " ".join(repr(float(x)) for x in a)


def _doc(bodies, joints, constraints="", markers="", gravity=(0.3, -9.81, 0.2)):
    return (
        "<?xml version='1.0' encoding='UTF-8'?><OpenSimDocument Version='40000'><Model name='t'>"
        f"<gravity>{V(gravity)}</gravity><BodySet name='bodyset'><objects>{''.join(bodies)}"
        f"</objects></BodySet><JointSet name='jointset'><objects>{''.join(joints)}</objects>"
        f"</JointSet><ConstraintSet name='constraintset'><objects>{constraints}</objects>"
        f"</ConstraintSet><MarkerSet name='markerset'><objects>{markers}</objects></MarkerSet>"
        "</Model></OpenSimDocument>"
    )


def _body(rng, name):
    d = rng.uniform(0.05, 0.2, 3)
    inertia = [d[0] + d[1], d[1] + d[2], d[0] + d[2]] + list(rng.uniform(-0.01, 0.01, 3))
    return (
        f"<Body name='{name}'><mass>{rng.uniform(1, 5)}</mass><mass_center>"
        f"{V(rng.normal(0, 0.1, 3))}</mass_center><inertia>{V(inertia)}</inertia></Body>"
    )


def _frames(rng, jn, parent, child):
    out = []
    for nm, owner in ((f"{jn}_p", parent), (f"{jn}_c", child)):
        sp_ = "/ground" if owner == "ground" else f"/bodyset/{owner}"
        out.append(
            f"<PhysicalOffsetFrame name='{nm}'><socket_parent>{sp_}</socket_parent>"
            f"<translation>{V(rng.normal(0, 0.2, 3))}</translation>"
            f"<orientation>{V(rng.uniform(-1, 1, 3))}</orientation></PhysicalOffsetFrame>"
        )
    return "<frames>" + "".join(out) + "</frames>"


def _coord(nm, lo, hi, default=0.0, locked=False):
    return (
        f"<Coordinate name='{nm}'><range>{lo} {hi}</range><default_value>{default}</default_value>"
        f"<locked>{'true' if locked else 'false'}</locked></Coordinate>"
    )


def _axis(nm, ax, coords, func):
    return (
        f"<TransformAxis name='{nm}'><coordinates>{coords}</coordinates><axis>{V(ax)}</axis>"
        f"<function>{func}</function></TransformAxis>"
    )


def _joint(jtype, name, parent, child, coords, rng, transform=""):
    return (
        f"<{jtype} name='{name}'><socket_parent_frame>{name}_p</socket_parent_frame>"
        f"<socket_child_frame>{name}_c</socket_child_frame><coordinates>{''.join(coords)}"
        f"</coordinates>{_frames(rng, name, parent, child)}{transform}</{jtype}>"
    )


LIN = lambda a, b: f"<LinearFunction><coefficients>{a} {b}</coefficients></LinearFunction>"
CONST = lambda c: f"<Constant><value>{c}</value></Constant>"
POLY = lambda *c: f"<PolynomialFunction><coefficients>{V(c)}</coefficients></PolynomialFunction>"
MULT = lambda f, s: f"<MultiplierFunction><function>{f}</function><scale>{s}</scale></MultiplierFunction>"


def _knots(tag, rng, x, scale):
    return f"<{tag}><x>{V(x)}</x><y>{V(scale * rng.normal(size=len(x)))}</y></{tag}>"


def walker_osim(path, seed=0):
    """GimbalJoint from ground, UniversalJoint, a walker knee (coordinate k drives three
    rotations about oblique axes and three translations through Linear, Polynomial, SimmSpline,
    Multiplier, PiecewiseLinear and NaturalCubicSpline functions), a patella joint whose
    coordinate ``beta`` is coupled to k by a nonlinear CoordinateCouplerConstraint with a scale
    factor, and a PinJoint below the knee; markers on the knee and patella bodies."""
    rng = np.random.default_rng(seed)
    bodies = [_body(rng, b) for b in ("b0", "b1", "b2", "b3", "b4")]
    xs = np.linspace(-1.5, 1.5, 7)
    knee = (
        "<SpatialTransform>"
        + _axis("rotation1", rng.normal(size=3), "k", LIN(1, 0))
        + _axis("rotation2", rng.normal(size=3), "k", POLY(0.05, -0.1, 0.4, 0.02))
        + _axis("rotation3", rng.normal(size=3), "k", _knots("SimmSpline", rng, xs, 0.3))
        + _axis("translation1", [1, 0, 0], "k", MULT(POLY(0.01, -0.02, 0.03, 0.0), 1.05))
        + _axis("translation2", [0, 1, 0], "k", _knots("PiecewiseLinearFunction", rng, xs, 0.02))
        + _axis("translation3", [0, 0, 1], "k", _knots("NaturalCubicSpline", rng, xs, 0.02))
        + "</SpatialTransform>"
    )
    patella = (
        "<SpatialTransform>"
        + _axis("rotation1", [0, 0, 1], "beta", LIN(1, 0))
        + _axis("rotation2", [1, 0, 0], "", CONST(0))
        + _axis("rotation3", [0, 1, 0], "", CONST(0))
        + _axis("translation1", [1, 0, 0], "beta", _knots("SimmSpline", rng, xs, 0.03))
        + _axis("translation2", [0, 1, 0], "beta", MULT(_knots("SimmSpline", rng, xs, 0.03), -0.9))
        + _axis("translation3", [0, 0, 1], "", CONST(0.01))
        + "</SpatialTransform>"
    )
    joints = [
        _joint(
            "GimbalJoint",
            "j0",
            "ground",
            "b0",
            [_coord("g1", -1.5, 1.5), _coord("g2", -1.5, 1.5), _coord("g3", -1.5, 1.5)],
            rng,
        ),
        _joint("UniversalJoint", "j1", "b0", "b1", [_coord("u1", -1.2, 1.2), _coord("u2", -1.2, 1.2)], rng),
        _joint("CustomJoint", "knee", "b1", "b2", [_coord("k", -1.4, 1.4)], rng, knee),
        _joint("CustomJoint", "patellofemoral", "b1", "b3", [_coord("beta", -10, 10)], rng, patella),
        _joint("PinJoint", "j4", "b2", "b4", [_coord("p", -2, 2)], rng),
    ]
    coupler = (
        "<CoordinateCouplerConstraint name='pf_con'><isEnforced>true</isEnforced>"
        f"<coupled_coordinates_function>{_knots('SimmSpline', rng, xs, 0.6)}"
        "</coupled_coordinates_function><independent_coordinate_names>k"
        "</independent_coordinate_names><dependent_coordinate_name>beta"
        "</dependent_coordinate_name><scale_factor>0.8</scale_factor>"
        "</CoordinateCouplerConstraint>"
    )
    markers = "".join(
        f"<Marker name='m{b}'><socket_parent_frame>/bodyset/{b}</socket_parent_frame>"
        f"<location>{V(rng.normal(0, 0.1, 3))}</location></Marker>"
        for b in ("b2", "b3", "b4")
    )
    path.write_text(_doc(bodies, joints, coupler, markers))
    return path


def _oracle(sk, tmp_path):
    pytest.importorskip("opensim")
    from ocpkit_osim.opensim_oracle import OpenSimOracle

    p = tmp_path / "skeleton.osim"
    sk.to_osim(p)
    return OpenSimOracle(p, sk.coordinate_names, dependent=sk.model.dependent_coordinates)


@pytest.fixture(scope="module")
def walker(tmp_path_factory):
    d = tmp_path_factory.mktemp("walker")
    m = read_osim(walker_osim(d / "walker.osim"))
    sk = Skeleton.from_osim(m, loaded_bodies=("b2", "b3"))
    return sk, d


def _states(sk, n, seed):
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(sk.q_lower, sk.q_upper, (n, sk.ndof)),
        rng.uniform(-3, 3, (n, sk.ndof)),
        rng.uniform(-30, 30, (n, sk.ndof)),
    )


def test_walker_reader(walker):
    sk, _ = walker
    m = sk.model
    assert m.coordinate_names == ["g1", "g2", "g3", "u1", "u2", "k", "p"]  # beta eliminated
    assert [(d.name, d.independent, d.constraint) for d in m.dependent_coordinates] == [("beta", "k", "pf_con")]
    f = m.dependent_coordinates[0].function
    assert f.scale == 0.8 and f.key()[0] == "Multiplier"
    assert sk.dependent_coordinate_names == ["beta"]
    q = np.random.default_rng(0).uniform(sk.q_lower, sk.q_upper, (4, sk.ndof))
    qd = np.ones_like(q)
    v, vd = sk.dependent_coordinate_values(q, qd)["beta"]
    assert np.allclose(v, 0.8 * f.inner.eval(q[:, 5])) and np.allclose(vd, 0.8 * f.inner.eval(q[:, 5], 1))
    assert sk.dependent_coordinate_values(q[1])["beta"] == pytest.approx(v[1])
    # the patella moves with k (its joint's only free dof), so does the knee body
    assert sk.ancestor_dofs("b3") == [0, 1, 2, 3, 4, 5]
    assert sk.ancestor_dofs("b4") == [0, 1, 2, 3, 4, 5, 6]


def test_walker_kinematics_vs_opensim(walker):
    sk, d = walker
    orc = _oracle(sk, d)
    q, _, _ = _states(sk, 15, 1)
    q[:3, 5] = [-1.7, 1.52, 1.6]  # knee outside the knots of its splines (linear extrapolation)
    O, R = sk.body_poses(q)
    mk = sk.marker_positions(q)
    for i in range(len(q)):
        ref = orc.body_poses(q[i], sk.body_names)
        for k, b in enumerate(sk.body_names):
            assert np.abs(ref[b][0] - O[i, k]).max() <= 1e-12
            assert np.abs(ref[b][1] - R[i, k]).max() <= 1e-12
        refm = orc.marker_positions(q[i])
        assert set(refm) == {"mb2", "mb3", "mb4"}
        for nm in refm:
            assert np.abs(refm[nm] - mk[nm][i]).max() <= 1e-12


def test_walker_dynamics_vs_opensim_and_christoffel(walker):
    """At zero speed OpenSim's inverse dynamics (with the coupler projected) and mass matrix are
    exact and ours match them; the velocity terms are compared with the Christoffel symbols of
    OpenSim's own mass matrix (OpenSim's inverse dynamics is not exact there)."""
    sk, d = walker
    orc = _oracle(sk, d)
    q, qd, qdd = _states(sk, 4, 2)
    z = np.zeros(sk.ndof)
    for i in range(len(q)):
        tau0 = sk.inverse_dynamics(q[i], z, qdd[i])
        ref0 = orc.inverse_dynamics(q[i], z, qdd[i])
        assert np.abs(tau0 - ref0).max() <= 1e-10 * np.abs(ref0).max()
        M, Mr = sk.mass_matrix(q[i]), orc.mass_matrix(q[i])
        assert np.abs(M - Mr).max() <= 1e-12 * np.abs(Mr).max()
        c = sk.inverse_dynamics(q[i], qd[i], z) - sk.inverse_dynamics(q[i], z, z)
        c_ref = christoffel_velocity_terms(orc.mass_matrix, q[i], qd[i])
        assert np.abs(c_ref).max() > 1.0  # not vacuous
        assert np.abs(c - c_ref).max() <= 1e-7 * np.abs(c_ref).max()


def test_walker_jacobians_vs_fd(walker):
    sk, _ = walker
    q, qd, qdd = _states(sk, 3, 3)
    w = np.random.default_rng(3).normal(0, 50, (3, sk.nwrench))
    nd = sk.ndof
    for i in range(3):
        _, J = sk.inverse_dynamics_jacobian(q[i], qd[i], qdd[i], w[i])
        args = [q[i], qd[i], qdd[i], w[i]]
        for pos, key, h in ((0, "q", 1e-5), (1, "qdot", 1e-4), (2, "qddot", 1e-2)):
            D = np.zeros((nd, nd))
            for k in range(nd):
                a = [x.copy() for x in args]
                b = [x.copy() for x in args]
                a[pos][k] += h
                b[pos][k] -= h
                D[:, k] = (sk.inverse_dynamics(*a) - sk.inverse_dynamics(*b)) / (2 * h)
            Jd = sk.dense_jacobian(key, J[key])
            assert np.abs(Jd - D).max() <= 1e-6 * max(1.0, np.abs(D).max())
            rows, cols = sk.id_pattern[key]
            P = np.zeros((nd, nd), bool)
            P[rows, cols] = True
            assert not np.any((np.abs(D) > 1e-7) & ~P)
    # body kinematics of the coupled patella (b3) and the body below the knee (b4)
    bodies = ["b3", "b4"]

    def kin(Q, QD):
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

    K = sk.body_kinematics(q[:1], qd[:1], bodies)
    got_q = np.concatenate(
        [
            K["dO_dq"][0].reshape(6, nd),
            K["dR_dq"][0].reshape(18, nd),
            K["dvO_dq"][0].reshape(6, nd),
            K["domega_dq"][0].reshape(6, nd),
        ]
    )
    got_qd = np.concatenate([K["dvO_dqdot"][0].reshape(6, nd), K["domega_dqdot"][0].reshape(6, nd)])
    h = 1e-6
    E = np.eye(nd) * h
    fd_q = ((kin(q[0] + E, np.tile(qd[0], (nd, 1))) - kin(q[0] - E, np.tile(qd[0], (nd, 1)))) / (2 * h)).T
    fd_qd = ((kin(np.tile(q[0], (nd, 1)), qd[0] + E) - kin(np.tile(q[0], (nd, 1)), qd[0] - E)) / (2 * h)).T
    assert np.abs(got_q - fd_q).max() <= 1e-6
    assert np.abs(got_qd - fd_qd[24:]).max() <= 1e-6
    assert np.abs(fd_q[:, 6]).max() > 0 and not np.any(fd_q[[0, 1, 2], 6])  # b3 not moved by p


# ----------------------------------------------------------------------------- one body, analytic
def test_one_body_three_rotations_of_one_coordinate_analytic(tmp_path):
    """One body on a CustomJoint whose three rotations (x, then z, then y, body-fixed) and one
    translation are functions of a single coordinate.  Reference: the Lagrangian of the body
    derived symbolically here (R = Rx(θ1) Rz(θ2) Ry(θ3), ω from RᵀṘ), τ = d/dt ∂L/∂q̇ − ∂L/∂q.
    OpenSim agrees at zero speed; its value at speed is not asserted (see docs/osim-reader.md)."""
    m_, c_, I_ = (
        3.0,
        np.array([0.05, -0.2, 0.03]),
        np.array([[0.12, 0.01, -0.02], [0.01, 0.05, 0.015], [-0.02, 0.015, 0.1]]),
    )
    g_ = np.array([0.0, -9.80665, 0.0])
    p1, p2, p3, tr = (1.0, 0.0), (0.3, -0.6, 0.0), (0.7, 0.1), (0.05, 0.0)
    body = (
        f"<Body name='b'><mass>{m_}</mass><mass_center>{V(c_)}</mass_center><inertia>"
        f"{V([I_[0, 0], I_[1, 1], I_[2, 2], I_[0, 1], I_[0, 2], I_[1, 2]])}</inertia></Body>"
    )
    st = (
        "<SpatialTransform>"
        + _axis("rotation1", [1, 0, 0], "q", LIN(*p1))
        + _axis("rotation2", [0, 0, 1], "q", POLY(*p2))
        + _axis("rotation3", [0, 1, 0], "q", LIN(*p3))
        + _axis("translation1", [1, 0, 0], "q", LIN(*tr))
        + _axis("translation2", [0, 1, 0], "", CONST(0))
        + _axis("translation3", [0, 0, 1], "", CONST(0))
        + "</SpatialTransform>"
    )
    joint = (
        "<CustomJoint name='j'><socket_parent_frame>/ground</socket_parent_frame>"
        "<socket_child_frame>/bodyset/b</socket_child_frame><coordinates>"
        + _coord("q", -2, 2)
        + "</coordinates>"
        + st
        + "</CustomJoint>"
    )
    path = tmp_path / "one.osim"
    path.write_text(_doc([body], [joint], gravity=g_))
    sk = Skeleton.from_osim(read_osim(path))
    assert sk.coordinate_names == ["q"]

    q_, qd_, qdd_ = sp.symbols("q qd qdd")
    th1, th2, th3 = p1[0] * q_ + p1[1], p2[0] * q_**2 + p2[1] * q_ + p2[2], p3[0] * q_ + p3[1]
    R = sp.rot_axis1(-th1) * sp.rot_axis3(-th2) * sp.rot_axis2(-th3)  # sympy's rot_axis is passive
    W = R.T * R.diff(q_) * qd_
    w = sp.Matrix([W[2, 1], W[0, 2], W[1, 0]])
    pc = sp.Matrix([tr[0] * q_ + tr[1], 0, 0]) + R * sp.Matrix(c_)
    vc = pc.diff(q_) * qd_
    L = (
        sp.Rational(1, 2) * m_ * (vc.T * vc)[0]
        + sp.Rational(1, 2) * (w.T * sp.Matrix(I_) * w)[0]
        + m_ * (sp.Matrix(g_).T * pc)[0]
    )
    dL = sp.diff(L, qd_)  # tau = d/dt dL/dqd - dL/dq
    tau = sp.diff(dL, q_) * qd_ + sp.diff(dL, qd_) * qdd_ - sp.diff(L, q_)
    f = sp.lambdify((q_, qd_, qdd_), tau, "numpy", cse=True)
    rng = np.random.default_rng(0)
    Q = rng.uniform(-2, 2, 20)
    QD = rng.uniform(-3, 3, 20)
    QDD = rng.uniform(-20, 20, 20)
    ref = np.array([f(a, b, c) for a, b, c in zip(Q, QD, QDD)], float)
    ours = sk.inverse_dynamics(Q[:, None], QD[:, None], QDD[:, None])[:, 0]
    assert np.abs(ours - ref).max() <= 1e-11 * np.abs(ref).max()
    # the velocity terms are a real part of the answer (the test is not vacuous)
    ref0 = np.array([f(a, 0.0, c) for a, c in zip(Q, QDD)], float)
    assert np.abs(ref - ref0).max() > 0.1
    pytest.importorskip("opensim")
    from ocpkit_osim.opensim_oracle import OpenSimOracle

    orc = OpenSimOracle(path, ["q"])
    os0 = np.array([orc.inverse_dynamics([a], [0.0], [c])[0] for a, c in zip(Q, QDD)])
    assert np.abs(os0 - ref0).max() <= 1e-10 * np.abs(ref0).max()


# ----------------------------------------------------------------------------- errors
def _bad(tmp_path, joints, constraints="", bodies=None):
    rng = np.random.default_rng(0)
    p = tmp_path / "bad.osim"
    p.write_text(_doc(bodies or [_body(rng, "b0"), _body(rng, "b1")], joints, constraints))
    with pytest.raises(OsimError) as ei:
        read_osim(p)
    msg = str(ei.value)
    assert "\n" not in msg and msg.endswith("in bad.osim")
    return msg


def test_unrepresentable_elements_are_one_line_errors(tmp_path):
    rng = np.random.default_rng(0)
    pin = _joint("PinJoint", "j0", "ground", "b0", [_coord("a", -1, 1)], rng)
    pin1 = _joint("PinJoint", "j1", "b0", "b1", [_coord("b", -1, 1)], rng)
    ball = _joint("BallJoint", "ball", "b0", "b1", [], rng)
    assert "<BallJoint> name 'ball'" in _bad(tmp_path, [pin, ball])
    two = (
        "<SpatialTransform>"
        + _axis("rotation1", [1, 0, 0], "b c", LIN(1, 0))
        + "".join(_axis(f"r{i}", [0, 0, 1], "", CONST(0)) for i in range(5))
        + "</SpatialTransform>"
    )
    cj = _joint("CustomJoint", "cj", "b0", "b1", [_coord("b", -1, 1), _coord("c", -1, 1)], rng, two)
    msg = _bad(tmp_path, [pin, cj])
    assert "<TransformAxis> name 'rotation1'" in msg and "'cj'" in msg and "2 coordinates" in msg
    sine = (
        "<SpatialTransform>"
        + _axis("rotation1", [1, 0, 0], "b", "<Sine name='s'><amplitude>1</amplitude></Sine>")
        + "".join(_axis(f"r{i}", [0, 0, 1], "", CONST(0)) for i in range(5))
        + "</SpatialTransform>"
    )
    cj2 = _joint("CustomJoint", "cj2", "b0", "b1", [_coord("b", -1, 1)], rng, sine)
    assert "unsupported function <Sine> name 's'" in _bad(tmp_path, [pin, cj2])
    weld = "<WeldConstraint name='wc'><isEnforced>true</isEnforced></WeldConstraint>"
    assert "<WeldConstraint> name 'wc'" in _bad(tmp_path, [pin, pin1], weld)
    cc2 = (
        "<CoordinateCouplerConstraint name='cc'><isEnforced>true</isEnforced>"
        "<coupled_coordinates_function>" + LIN(1, 0) + "</coupled_coordinates_function>"
        "<independent_coordinate_names>a b</independent_coordinate_names>"
        "<dependent_coordinate_name>b</dependent_coordinate_name></CoordinateCouplerConstraint>"
    )
    assert "<CoordinateCouplerConstraint> name 'cc' with 2 independent" in _bad(tmp_path, [pin, pin1], cc2)
    cc3 = cc2.replace("a b</independent", "a</independent").replace(">b</dependent", ">zz</dependent")
    assert "unknown coordinate 'zz'" in _bad(tmp_path, [pin, pin1], cc3)
    # a disabled constraint is ignored (as in OpenSim): both coordinates stay free
    p = tmp_path / "ok.osim"
    p.write_text(_doc([_body(rng, "b0"), _body(rng, "b1")], [pin, pin1], weld.replace("true", "false")))
    assert read_osim(p).coordinate_names == ["a", "b"]


def test_osim_error_is_an_ocpkit_error(tmp_path):
    from ocpkit.errors import OcpkitError

    p = tmp_path / "x.osim"
    p.write_text("<OpenSimDocument><Nothing/></OpenSimDocument>")
    with pytest.raises(OcpkitError, match="no <Model> element in x.osim"):
        read_osim(p)
