"""Marker and GRF tracking (Nitschke et al. 2023): readers, marker kinematics, term derivatives."""

from __future__ import annotations

import gzip

import numpy as np
import pytest

from ocpkit.data import data_dir

try:
    DATA = data_dir()
except Exception:  # pragma: no cover - no data folder
    DATA = None
P02 = None if DATA is None else DATA / "markertracking" / "Participant_02"
needs_data = pytest.mark.skipif(P02 is None or not P02.is_dir(), reason="marker-tracking data not available")
TRC = None if DATA is None else DATA / "moco3d" / "markers_walk.trc"
D = "markertracking/Participant_02"
MODEL_OPTIONS = {"osim": f"{D}/Participant_02.osim", "paths": f"{D}/muscle_paths.json", "toes_izz": 8.96998934e-04}


@pytest.fixture(scope="module")
def model():
    from ocpkit_runmad.model import runmad_model

    return runmad_model(**MODEL_OPTIONS)


# --------------------------------------------------------------------------- readers
@needs_data
def test_trial_csv_known_values():
    from ocpkit_markertracking.data import motion_window, read_trial_csv

    m = read_trial_csv(P02 / "npose_measured.csv.gz")
    assert m.n_samples == 955
    assert len(m.names("marker")) == 41 and "LCalM" not in m.names("marker")
    grf = m.mean[9, m.select("GRF", ["GRF_y_r", "GRF_y_l"])]
    np.testing.assert_allclose(grf, [48.55, 51.33], atol=5e-3)
    i = read_trial_csv(P02 / "npose_inverse.csv.gz")
    assert abs(i.mean[9, i.select("translation", ["pelvis_ty"])[0]] - 960.0) < 0.05
    assert len(i.names("angle")) == 34
    c7 = i.select("marker", ["C7"])
    assert [i.signals[k].direction for k in c7] == ["x", "y", "z"]
    assert i.signals[c7[0]].segment == "torso"
    np.testing.assert_allclose(i.signals[c7[0]].position, [-0.081284, 0.421818, -0.001068], atol=1e-6)
    ev = P02 / "events.csv"
    for trial, n, first, stance in (
        ("straight_running", 149, 97, 10),
        ("curved_running", 157, 132, 8),
        ("vcut", 175, 99, 12),
    ):
        a, b = motion_window(ev, trial)
        assert (a, b - a) == (first, n)
        # the first node of right stance (GRF_y_r > 0), 0-based: 11, 9 and 13 in MATLAB's counting
        v = read_trial_csv(P02 / f"{trial}_measured.csv.gz")
        grf = v.window(a, b, v.select("GRF", ["GRF_y_r"]))[:, 0]
        assert np.argmax(grf > 0) == stance


def _write(tmp_path, name, text, gz=False):
    p = tmp_path / name
    if gz:
        with gzip.open(p, "wt") as fh:
            fh.write(text)
    else:
        p.write_text(text)
    return p


HEADER = "type,name,unit,segment,px,py,pz,direction,sample,mean,var\n"


@pytest.mark.parametrize(
    "body, match",
    [
        ("", "empty file"),
        ("type,name,unit,sample,mean,var\nGRF,GRF_y_r,BW%,0,1,0\n", "missing column 'segment'"),
        (HEADER + "GRF,GRF_y_r,BW%,,,,,,0,abc,0\n", "line 2, column mean: 'abc' is not a number"),
        (HEADER + "GRF,GRF_y_r,BW%,,,,,,x,1,0\n", "line 2, column sample: 'x' is not an integer"),
        (HEADER + "marker,C7,mm,torso,0,0,0,w,0,1,0\n", "marker 'C7' has direction 'w'"),
        (HEADER + "GRF,GRF_y_r,BW%,,,,,0,1,0\n", "line 2 has 10 fields"),
    ],
)
def test_trial_csv_bad_input(tmp_path, body, match):
    from ocpkit_markertracking.data import MarkerDataError, read_trial_csv
    from ocpkit.errors import OcpkitError

    p = _write(tmp_path, "bad.csv.gz", HEADER[:0] + body, gz=True)
    with pytest.raises(MarkerDataError, match=match) as e:
        read_trial_csv(p)
    assert isinstance(e.value, OcpkitError) and "\n" not in str(e.value) and str(p) in str(e.value)


def test_trial_window_and_events_errors(tmp_path):
    from ocpkit_markertracking.data import MarkerDataError, motion_window, read_trial_csv

    p = _write(tmp_path, "t.csv", HEADER + "GRF,GRF_y_r,BW%,,,,,,0,1,0\nGRF,GRF_y_r,BW%,,,,,,2,3,0\n")
    td = read_trial_csv(p)
    np.testing.assert_equal(td.window(0, 1, [0]), [[1.0]])
    with pytest.raises(MarkerDataError, match="GRF_y_r has no value at sample 1"):
        td.window(0, 3, [0])
    with pytest.raises(MarkerDataError, match="outside"):
        td.window(0, 4, [0])
    ev = _write(tmp_path, "events.csv", "trial,kind,name,index\nrun,measured,R_IC,50\n")
    with pytest.raises(MarkerDataError, match="has 1 R_IC events"):
        motion_window(ev, "run")
    with pytest.raises(MarkerDataError, match="no events of trial 'walk'"):
        motion_window(ev, "walk")
    ev2 = _write(tmp_path, "events2.csv", "trial,kind,name,index\nrun,measured,R_IC,five\n")
    with pytest.raises(MarkerDataError, match="line 2, column index"):
        motion_window(ev2, "run")


@pytest.mark.skipif(TRC is None or not TRC.is_file(), reason="moco3d data not available")
def test_trc_known_values():
    from ocpkit_markertracking.data import read_trc

    t = read_trc(TRC)
    assert (t.units, t.rate, len(t.names), t.positions.shape) == ("mm", 100.0, 41, (238, 41, 3))
    assert t.names[:3] == ["R.Shoulder", "L.Shoulder", "R.Clavicle"]
    np.testing.assert_allclose(t.time[:3], [0.0, 0.01, 0.02])
    np.testing.assert_array_equal(t.frames[:3], [1, 2, 3])
    np.testing.assert_allclose(t.marker("R.Shoulder")[0], [-652.630, 1529.542, -94.520])
    np.testing.assert_allclose(t.marker("L.Shoulder")[1], [-616.611, 1537.394, -436.863])
    np.testing.assert_allclose(t.metres()[0, 0], [-0.652630, 1.529542, -0.094520])


TRC_HEAD = (
    "PathFileType\t4\t(X/Y/Z)\tx.trc\n"
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
    "100\t100\t2\t2\tmm\t100\t1\t2\n"
    "Frame#\tTime\tA\t\t\tB\t\t\n"
    "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\n\n"
)


def test_trc_missing_cells_are_nan(tmp_path):
    from ocpkit_markertracking.data import read_trc

    p = _write(tmp_path, "ok.trc", TRC_HEAD + "1\t0.00\t1\t2\t3\t\t\t\n2\t0.01\t4\t5\t6\t7\t8\t9\n")
    t = read_trc(p)
    assert np.isnan(t.marker("B")[0]).all()
    np.testing.assert_allclose(t.marker("B")[1], [7, 8, 9])


@pytest.mark.parametrize(
    "text, match",
    [
        ("hello\n", "not a .trc file"),
        (
            TRC_HEAD.replace("\t2\t2\tmm", "\t2\t3\tmm") + "1\t0\t1\t2\t3\t4\t5\t6\n2\t0.01\t1\t2\t3\t4\t5\t6\n",
            "names 2 markers, NumMarkers is 3",
        ),
        (TRC_HEAD + "1\t0\t1\t2\t3\t4\t5\t6\n", "1 data rows, NumFrames is 2"),
        (TRC_HEAD + "1\t0\t1\tfoo\t3\t4\t5\t6\n2\t0.01\t1\t2\t3\t4\t5\t6\n", r"line 7, A Y: 'foo' is not a number"),
        (TRC_HEAD.replace("\tmm\t", "\tinch\t") + "1\t0\t1\t2\t3\t4\t5\t6\n", "Units 'inch'"),
        (
            TRC_HEAD.replace("\tB\t", "\tA\t") + "1\t0\t1\t2\t3\t4\t5\t6\n2\t0.01\t1\t2\t3\t4\t5\t6\n",
            "marker 'A' appears twice",
        ),
    ],
)
def test_trc_bad_input(tmp_path, text, match):
    from ocpkit_osim.trc import TrcError as MarkerDataError
    from ocpkit_osim.trc import read_trc

    p = _write(tmp_path, "bad.trc", text)
    with pytest.raises(MarkerDataError, match=match) as e:
        read_trc(p)
    assert "\n" not in str(e.value)


# --------------------------------------------------------------------------- kinematics
@needs_data
def test_marker_positions_match_opensim(model):
    """The term's marker positions equal OpenSim's at random poses (to 1e-9 m)."""
    osim = pytest.importorskip("opensim")
    from ocpkit.problem import Problem
    from ocpkit.transcription import Transcription  # noqa: F401
    from ocpkit.plugins import registry
    from ocpkit_markertracking.terms import TrackMarkers

    term = TrackMarkers(trial="npose", window=9)
    prob = Problem(model=model, n_nodes=1, objectives=[(1.0, term)])
    registry().get("transcriptions", "static")().assemble(prob)
    b = term.bind(prob)
    names = b.names
    om = osim.Model(str(P02 / "Participant_02.osim"))
    s = om.initSystem()
    cs = om.getCoordinateSet()
    sk = model.skeleton
    rng = np.random.default_rng(3)
    Q = sk.q_lower + (sk.q_upper - sk.q_lower) * rng.random((4, sk.ndof))
    Q[:, 3:6] = rng.uniform(-1, 1, (4, 3))
    P = term.positions(b, Q)
    ms = om.getMarkerSet()
    for k, q in enumerate(Q):
        for j, c in enumerate(sk.coordinate_names):
            cs.get(c).setValue(s, float(q[j]), False)
        om.realizePosition(s)
        ref = np.array([[ms.get(n).getLocationInGround(s).get(i) for i in range(3)] for n in names])
        np.testing.assert_allclose(P[k], ref, rtol=0, atol=1e-9)


# --------------------------------------------------------------------------- derivatives
@needs_data
@pytest.mark.parametrize("name", ["track-markers", "track-coordinates", "track-grf"])
def test_term_gradients(name):
    from ocpkit.plugins import registry
    from ocpkit.testing.checks import check_objective
    from ocpkit.testing.runner import example_problem
    from ocpkit.testing.sampling import sample_point

    term, prob, nlp = example_problem("objectives", registry().get("objectives", name))
    rng = np.random.default_rng(1)
    for _ in range(2):
        rep = check_objective(term, prob, sample_point(nlp, rng))
        assert rep.ok, rep
    assert rep.n_checked > 0


@needs_data
def test_motion_terms_on_a_trial_window(model):
    """Terms bound to the v-cut cycle: data of the right samples; the GRF term sums the right
    foot's contact forces as the model's grf output does."""
    from ocpkit.model import NodeData
    from ocpkit.problem import Problem
    from ocpkit.plugins import registry
    from ocpkit.testing.sampling import sample_point
    from ocpkit_markertracking.data import read_trial_csv
    from ocpkit_markertracking.terms import TrackGRF, TrackMarkers

    g, mk = TrackGRF(trial="vcut"), TrackMarkers(trial="vcut")
    prob = Problem(model=model, n_nodes=175, objectives=[(1.0, g), (1.0, mk)])
    nlp = registry().get("transcriptions", "backward-euler")().assemble(prob)
    z = sample_point(nlp, np.random.default_rng(0))
    td = read_trial_csv(P02 / "vcut_measured.csv.gz")
    gb, mb = g.bind(prob), mk.bind(prob)
    np.testing.assert_array_equal(gb.y[:, 1], td.mean[99:274, td.select("GRF", ["GRF_y_r"])[0]])
    assert mb.y.shape == (175, 126) and len(mb.names) == 42
    X = z[prob.layout.x]
    y, _ = model.outputs["grf"].fn(NodeData(X, np.zeros_like(X), z[prob.layout.u]), False)
    labels = model.outputs["grf"].labels
    np.testing.assert_allclose(g.grf(gb, z[gb.index]), y[:, [labels.index(n) for n in gb.names]], atol=1e-12)
    t = g.tracked(gb, z)
    np.testing.assert_allclose(t.scale * t.data, gb.y)
    # gradient on the whole window: directional derivative against a central difference
    V = z[mb.index]
    v, G = mk.evaluate(mb, V, True)
    d = np.random.default_rng(5).standard_normal(V.shape)
    eps = 1e-6
    fd = (mk.evaluate(mb, V + eps * d, False)[0] - mk.evaluate(mb, V - eps * d, False)[0]) / (2 * eps)
    assert abs(fd - np.sum(G * d)) <= 1e-6 * abs(fd)
    with pytest.raises(Exception, match="window has 175 samples, the problem 10 nodes"):
        p2 = Problem(model=model, n_nodes=10, objectives=[(1.0, TrackMarkers(trial="vcut"))])
        registry().get("transcriptions", "backward-euler")().assemble(p2)
    # a coarser mesh (continuation stage): 30 nodes on every 6th sample, first and last included
    g3, mk3 = TrackGRF(trial="vcut"), TrackMarkers(trial="vcut")
    p3 = Problem(model=model, n_nodes=30, objectives=[(1.0, g3), (1.0, mk3)])
    registry().get("transcriptions", "backward-euler")().assemble(p3)
    np.testing.assert_array_equal(g3.bind(p3).y, gb.y[::6])
    np.testing.assert_array_equal(mk3.bind(p3).y, mb.y[::6])


def test_first_node_dynamics_jacobian():
    from ocpkit.testing.checks import check_constraint
    from ocpkit.testing.runner import example_problem
    from ocpkit.testing.sampling import sample_point
    from ocpkit_markertracking.constraints import FirstNodeDynamics

    term, prob, nlp = example_problem("constraints", FirstNodeDynamics)
    rep = check_constraint(term, prob, sample_point(nlp, np.random.default_rng(2)))
    assert rep.ok, rep
    # the residual is f(x0, (x1 - x0)/h, u0) of the model
    z = sample_point(nlp, np.random.default_rng(3))
    lay, m = prob.layout, prob.model
    h = z[lay.params["duration"]] / (lay.n_nodes - 1)
    f, _ = m.evaluate(z[lay.x[:1]], (z[lay.x[1:2]] - z[lay.x[:1]]) / h, z[lay.u[:1]], jac=False)
    b = term.bind(prob)
    r, _ = term.evaluate(b, z[b.index], False)
    np.testing.assert_allclose(r, f, rtol=1e-12)


@needs_data
def test_first_node_frees_pelvis_rows_and_offset_transcription(model):
    from ocpkit.problem import Problem
    from ocpkit.plugins import registry
    from ocpkit.testing.checks import check_nlp
    from ocpkit.testing.sampling import sample_point
    from ocpkit.variables import Variable
    from ocpkit_markertracking.constraints import FirstNodeDynamics

    c = FirstNodeDynamics()
    prob = Problem(model=model, n_nodes=3, constraints=[c], duration=Variable("duration", 0.02, 0.02, 0.02))
    registry().get("transcriptions", "backward-euler")().assemble(prob)  # sets the layout the binding reads
    kept = c.row_names(c.bind(prob))
    assert len(kept) == 340 and not any(k.startswith("kin_pelvis") for k in kept)
    # static-cp-offset: the CP y-rows shifted by the parameter, Jacobian checked by finite differences
    sp = Problem(model=model, n_nodes=1, parameters=[Variable("cp_offset", -0.1, 0.1, 0.0, "m")])
    tr = registry().get("transcriptions", "static-cp-offset")()
    snlp = tr.assemble(sp)
    z = sample_point(snlp, np.random.default_rng(4))
    rep = check_nlp(snlp, z)
    assert rep.ok, rep
    base = (
        registry()
        .get("transcriptions", "static")()
        .assemble(Problem(model=model, n_nodes=1, parameters=[Variable("cp_offset", -0.1, 0.1, 0.0, "m")]))
    )
    d = snlp.constraints_fn(z) - base.constraints_fn(z)
    rows = [i for i, n in enumerate(model.residual_names) if n.startswith("CP_") and n.endswith("_py")]
    assert len(rows) == 16
    np.testing.assert_allclose(d[rows], -z[sp.layout.params["cp_offset"]])
    assert np.count_nonzero(np.delete(d, rows)) == 0


@needs_data
def test_motion_jacobian_has_no_empty_rows_and_sparse_columns(model):
    """A small motion NLP (backward Euler + first-node dynamics, fixed duration): every
    constraint row has a structural and a numerical non-zero (the reference's six zeroed
    first-node rows would be empty and make the Jacobian rank-deficient), and no free variable
    enters more than two nodes' residuals (a dense free column would fill MUMPS's factor)."""
    import scipy.sparse as sps

    from ocpkit.plugins import registry
    from ocpkit.problem import Problem
    from ocpkit.testing.sampling import sample_point
    from ocpkit.variables import Variable
    from ocpkit_markertracking.constraints import FirstNodeDynamics

    prob = Problem(
        model=model, n_nodes=4, constraints=[FirstNodeDynamics()], duration=Variable("duration", 0.03, 0.03, 0.03)
    )
    nlp = registry().get("transcriptions", "backward-euler")().assemble(prob)
    assert nlp.m == 4 * model.nf - 6
    r, c = nlp.jacobian_structure()
    assert np.bincount(r, minlength=nlp.m).min() > 0
    z = sample_point(nlp, np.random.default_rng(5))
    J = sps.coo_matrix((nlp.jacobian(z), (r, c)), shape=(nlp.m, nlp.n)).tocsr()
    assert np.abs(J).max(axis=1).toarray().min() > 0
    free = nlp.lb < nlp.ub
    per_col = np.bincount(c, minlength=nlp.n)
    assert per_col[free].max() <= 2 * model.nf
    assert not free[nlp.layout.params["duration"]]  # the one dense column is fixed (IPOPT drops it)


# --------------------------------------------------------------------------- guess and pipeline
@needs_data
def test_data_guess_follows_the_trial():
    """The motion guess: IK coordinates at every node, speeds that satisfy the transcription's
    kinematic rows, contact points where the kinematics put them horizontally and as deep as
    their share of the measured GRF needs (normal-contact rows satisfied), fibre lengths in
    equilibrium with their tendons."""
    from ocpkit.results import Result
    from ocpkit.task import load_task
    from ocpkit_markertracking.data import read_trial_csv
    from ocpkit_markertracking.guess import data_guess

    task = load_task("vcut-angle", overrides={"model_options": {"cp_offset": 0.01}})
    nlp = task.transcription.assemble(task.problem)
    m, lay = task.problem.model, nlp.layout
    from ocpkit.guess import initial_guess

    z0 = initial_guess(nlp)
    standing = Result(
        0,
        "",
        0,
        0.0,
        {},
        0.0,
        0.0,
        0.0,
        0.0,
        z0[lay.x][:1],
        z0[lay.u][:1],
        np.zeros((1, m.nx)),
        {"cp_offset": 0.01},
        m.state_names,
        m.control_names,
        z0,
    )
    z = data_guess(task, standing, nlp)
    inv = read_trial_csv(P02 / "vcut_inverse.csv.gz")
    knee = inv.window(99, 274, inv.select("angle", ["knee_angle_r"]))[:, 0]
    np.testing.assert_allclose(z[lay.x[:, m.state_names.index("knee_angle_r")]], np.radians(knee), atol=1e-12)
    # the NLP's own rows: kinematic rows of every node (backward Euler and the first node's
    # forward difference; central differences violated them by up to 11 rad/s) and every
    # contact point's normal-force row hold
    g = nlp.constraints_fn(z)
    names = [nlp.locate_row(k) for k in range(nlp.m)]
    names = np.array([b.term.row_names(b)[loc] for b, _, loc in names])
    kin = np.char.startswith(names, "kin_")
    normal = np.char.endswith(names, "_normal")
    assert kin.sum() == 175 * 33 - 6 and normal.sum() == 175 * 16
    assert np.abs(g[kin]).max() < 1e-9  # central differences: up to 11 rad/s
    # normal rows: exact but where a point lifts off between two nodes (no height gives the
    # measured force at the damping of that jump); before, up to 2.8 BW where the kinematics
    # put a loaded point above the floor
    assert np.mean(np.abs(g[normal]) < 1e-9) > 0.95 and np.abs(g[normal]).max() < 0.05
    X = z[lay.x]
    f, _ = m.evaluate(X, np.zeros_like(X), z[lay.u], jac=False)
    meas = read_trial_csv(P02 / "vcut_measured.csv.gz")
    fy = meas.window(99, 274, meas.select("GRF", ["GRF_y_r"]))[:, 0] / 100
    right = m.meta["feet"]["right"]
    grf = sum(X[:, m.state_names.index(f"{p}_Fy")] for p in right)
    stance = fy > 0.1
    np.testing.assert_allclose(grf[stance], fy[stance], rtol=1e-12)
    assert np.abs(grf[~stance] - fy[~stance]).max() < 0.05  # the model's small force above the floor
    # fibres in equilibrium (at zero fibre speed) wherever the bounds allow it
    con = [i for i, n in enumerate(m.residual_names) if n.startswith("con_")]
    assert len(con) == 92 and np.mean(np.abs(f[:, con]) < 1e-6) > 0.95
