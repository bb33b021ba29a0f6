"""Tests for the tracking data: the container and preprocessing (ocpkit.tracking), the runMaD CSV
reader (ocpkit_runmad.trackingcsv) and OpenSim storage I/O (ocpkit_osim.storage)."""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from ocpkit.tracking import DataError, Scalar, TrackingData, Variable, read_tracking
from ocpkit_osim.storage import DEFAULT_MIN_VAR, read_storage, to_tracking, write_mot, write_storage
from ocpkit_runmad.trackingcsv import read_tracking_csv

DATA = Path(os.environ.get("OCPKIT_DATA", Path(__file__).resolve().parents[2] / "shared" / "data"))
STRAIGHT = DATA / "runmad" / "straight_running.csv"
CURVED = DATA / "runmad" / "curved_running.csv"
COORDS = DATA / "moco2d" / "referenceCoordinates.sto"
GRF = DATA / "moco2d" / "referenceGRF.sto"

needs_runmad = pytest.mark.skipif(not STRAIGHT.exists() or not CURVED.exists(), reason="runMaD data not available")
needs_moco = pytest.mark.skipif(not COORDS.exists() or not GRF.exists(), reason="moco2d data not available")

GRF_NAMES = ["GRF_x_r", "GRF_y_r", "GRF_z_r", "GRF_x_l", "GRF_y_l", "GRF_z_l"]


@pytest.fixture(scope="module")
def straight() -> TrackingData:
    return read_tracking_csv(STRAIGHT)


@pytest.fixture(scope="module")
def curved() -> TrackingData:
    return read_tracking_csv(CURVED)


# ---------------------------------------------------------------------------------------
# reader values
# ---------------------------------------------------------------------------------------


@needs_runmad
def test_straight_values(straight):
    assert straight.n_samples == 150
    assert straight.get("speed", "x").mean == pytest.approx(4.001098, abs=1e-6)
    assert straight.get("duration", "").mean == pytest.approx(0.77125, abs=1e-6)
    assert straight.get("duration").mean == pytest.approx(0.77125, abs=1e-6)
    assert isinstance(straight.get("speed", "x"), Scalar)
    assert straight.get("speed", "x").unit == "m/s"
    assert len(straight.names("angle")) == 30
    assert straight.names("translation") == ["pelvis_tx", "pelvis_ty", "pelvis_tz"]
    assert straight.names("GRF") == GRF_NAMES
    assert len(straight.names("moment")) == 33
    assert len(straight.names("CoP")) == 6 and len(straight.names("GRM")) == 6
    assert set(k[0] for k in straight.scalars) == {"speed", "traveledSpeed", "duration"}
    for v in straight.variables.values():
        assert v.mean.shape == (150,) and v.var.shape == (150,)
        assert np.all(v.var >= 0)
    # the data file's own figures: mean pelvis_ty 1.050 m, peak GRF_y r/l 2.680 / 2.707 BW
    assert straight.get("translation", "pelvis_ty").mean.mean() == pytest.approx(1.050, abs=5e-4)
    assert straight.get("GRF", "GRF_y_r").mean.max() == pytest.approx(2.680, abs=5e-4)
    assert straight.get("GRF", "GRF_y_l").mean.max() == pytest.approx(2.707, abs=5e-4)
    # units canonicalised
    assert straight.get("moment", "knee_angle_r").unit == "N m"
    assert straight.get("GRM", straight.names("GRM")[0]).unit == "BW m"


@needs_runmad
def test_curved_values(curved):
    assert curved.n_samples == 139
    assert curved.get("speed", "x").mean == pytest.approx(2.705028, abs=1e-6)
    assert curved.get("speed", "z").mean == pytest.approx(0.387950, abs=1e-6)
    assert curved.get("duration").mean == pytest.approx(0.732917, abs=1e-6)
    assert curved.get("circularSegment", "radius").mean == pytest.approx(3.734309, abs=1e-6)
    assert curved.get("circularSegment", "theta").mean == pytest.approx(0.561920, abs=1e-6)
    assert curved.get("circularSegment", "theta").unit == "rad"
    assert len(curved.names("angle")) == 30 and len(curved.names("translation")) == 3
    assert curved.names("GRF") == GRF_NAMES


@needs_runmad
def test_series(straight):
    m, v = straight.series(["knee_angle_r", "hip_flexion_l"], type="angle")
    assert m.shape == (150, 2) and v.shape == (150, 2)
    np.testing.assert_array_equal(m[:, 0], straight.get("angle", "knee_angle_r").mean)
    m, _ = straight.series("GRF_y_r")  # unique name, type inferred
    assert m.shape == (150, 1)
    with pytest.raises(DataError, match="ambiguous"):
        straight.series(["knee_angle_r"])  # angle and moment
    with pytest.raises(DataError, match=r"straight_running\.csv.*angle/nope"):
        straight.series(["nope"], type="angle")


# ---------------------------------------------------------------------------------------
# preprocessing
# ---------------------------------------------------------------------------------------


@needs_runmad
def test_resample_every_third(straight):
    r = straight.resample(50)
    assert r.n_samples == 50
    assert straight.n_samples == 150  # input untouched
    for key, v in straight.variables.items():
        np.testing.assert_allclose(r.variables[key].mean, v.mean[::3], rtol=0, atol=1e-12)
        np.testing.assert_allclose(r.variables[key].var, v.var[::3], rtol=0, atol=1e-12)
    assert r.scalars == straight.scalars


@needs_runmad
def test_variance_floor_spec_values(straight):
    r = straight.resample(50)
    f = r.apply_variance_floor()
    expected = [3.25e-5, 6.54e-4, 1.78e-5, 5.82e-5, 8.26e-4, 1.50e-5]
    for name, exp in zip(GRF_NAMES, expected):
        var = f.get("GRF", name).var
        floor = var.min()
        assert float(f"{floor:.3g}") == pytest.approx(exp, rel=1e-12), name
        raised = int(np.sum(var != r.get("GRF", name).var))
        assert 35 <= raised <= 36, (name, raised)
    for name, count in [("ankle_angle_r", 2), ("knee_angle_l", 1), ("mtp_angle_l", 4)]:
        before = r.get("angle", name).var
        after = f.get("angle", name).var
        assert int(np.sum(after != before)) == count, name
        np.testing.assert_allclose(after.min(), 0.1 * before.mean(), rtol=1e-12)
    # moment/CoP/GRM have no floor by default
    for key, v in r.variables.items():
        if key[0] in ("moment", "CoP", "GRM"):
            np.testing.assert_array_equal(f.variables[key].var, v.var)
    # the m < 0.1*minVar branch is not triggered for the tracked types (angle, GRF) ...
    for key, v in r.variables.items():
        if key[0] in ("angle", "GRF"):
            assert v.var.mean() >= 0.1 * DEFAULT_MIN_VAR[key[0]], key
    # ... but it is for the (untracked) pelvis_ty / pelvis_tz: all samples -> 0.1*minVar
    for name in ("pelvis_ty", "pelvis_tz"):
        assert r.get("translation", name).var.mean() < 0.1 * 1e-3
        np.testing.assert_allclose(f.get("translation", name).var, 1e-4, rtol=1e-12)
    tx = r.get("translation", "pelvis_tx").var
    assert tx.mean() >= 1e-4
    assert DEFAULT_MIN_VAR["angle"] == pytest.approx(1.2185e-3, rel=1e-4)


def _td(var, type="angle", scalars=None):
    var = np.asarray(var, dtype=float)
    v = Variable(type, "q", "rad", np.zeros(len(var)), var)
    return TrackingData("mem.csv", {(type, "q"): v}, scalars or {}, len(var), DEFAULT_MIN_VAR)


def test_variance_floor_minvar_branch():
    # mean variance 1e-6 < 0.1 * 1.2185e-3 -> minVar used, everything raised to 0.1*minVar
    f = _td([1e-6, 2e-6, 0.0]).apply_variance_floor()
    np.testing.assert_allclose(f.get("angle", "q").var, 0.1 * DEFAULT_MIN_VAR["angle"])
    # explicit number and dict overrides
    f = _td([0.0, 1.0]).apply_variance_floor(min_var=10.0)
    np.testing.assert_allclose(f.get("angle", "q").var, [1.0, 1.0])
    f = _td([0.0, 0.0], type="moment").apply_variance_floor({"moment": 2.0})
    np.testing.assert_allclose(f.get("moment", "q").var, [0.2, 0.2])
    # scalars: speed var below 0.1*minVar -> m := minVar, var raised to 0.1*minVar
    f = _td(
        [1.0], scalars={("speed", "x"): Scalar("m/s", 4.0, 1e-7), ("duration", ""): Scalar("s", 0.7, 3e-4)}
    ).apply_variance_floor()
    assert f.get("speed", "x").var == pytest.approx(1e-5)
    assert f.get("duration").var == pytest.approx(3e-4)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(min_value=0, max_value=10, allow_nan=False), min_size=1, max_size=40),
    st.sampled_from(["angle", "translation", "GRF", "CoP", "moment"]),
)
def test_floor_property(var, typ):
    var = np.array(var)
    out = _td(var, type=typ).apply_variance_floor().get(typ, "q").var
    assert np.all(out >= var)  # never lowers
    mv = DEFAULT_MIN_VAR.get(typ, 0.0)
    if mv > 0:
        assert np.all(out >= 0.1 * var.mean() * (1 - 1e-12))
        assert np.all(out >= min(0.1 * var.mean(), 0.01 * mv) * (1 - 1e-12))
        changed = out != var
        assert np.all(var[changed] < out[changed])
    else:
        np.testing.assert_array_equal(out, var)


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 200), st.integers(1, 300), st.floats(-5, 5), st.floats(-5, 5), st.floats(0, 3), st.floats(-1, 1))
def test_resample_linear_exact(n, n_nodes, a, b, c, d):
    # a series linear in time is reproduced exactly (including extrapolation beyond the
    # last sample when upsampling); var kept >= 0 by construction (c + |d| t, t in [0,1))
    t = np.arange(n) / n
    v = Variable("angle", "q", "rad", a + b * t, c + abs(d) * t)
    td = TrackingData("mem.csv", {("angle", "q"): v}, {}, n)
    r = td.resample(n_nodes)
    to = np.arange(n_nodes) / n_nodes
    np.testing.assert_allclose(r.get("angle", "q").mean, a + b * to, atol=1e-9)
    np.testing.assert_allclose(r.get("angle", "q").var, c + abs(d) * to, atol=1e-9)


# ---------------------------------------------------------------------------------------
# bad inputs
# ---------------------------------------------------------------------------------------

HEADER = "type,name,unit,sample,mean,var\n"


def _write(tmp_path, text, name="bad.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def _good_rows(n=3, unit="rad", name="knee_angle_r"):
    return "".join(f"angle,{name},{unit},{k},{0.1 * k},{0.01}\n" for k in range(n))


def _one_line(exc):
    msg = str(exc.value)
    assert "\n" not in msg
    return msg


def test_small_file_ok_and_deg_conversion(tmp_path):
    p = _write(
        tmp_path,
        HEADER
        + _good_rows(3, "deg")
        + "speed,x,m/s,0,4.0,0.01\n"
        + "translation,pelvis_tx,mm,0,1000,1e6\ntranslation,pelvis_tx,mm,1,2000,4e6\n"
        + "translation,pelvis_tx,mm,2,3000,9e6\n",
        "ok.csv",
    )
    d = read_tracking_csv(p)
    assert d.n_samples == 3
    v = d.get("angle", "knee_angle_r")
    assert v.unit == "rad"
    np.testing.assert_allclose(v.mean, np.radians([0.0, 0.1, 0.2]))
    np.testing.assert_allclose(v.var, 0.01 * (math.pi / 180) ** 2)
    tx = d.get("translation", "pelvis_tx")
    np.testing.assert_allclose(tx.mean, [1, 2, 3])
    np.testing.assert_allclose(tx.var, [1, 4, 9])
    assert d.get("speed", "x") == Scalar("m/s", 4.0, 0.01)


def test_error_hierarchy():
    from ocpkit.errors import OcpkitError

    assert issubclass(DataError, ValueError) and issubclass(DataError, OcpkitError)
    assert str(DataError("a\nb   c")) == "a b c"


def test_missing_variable_on_get(tmp_path):
    d = read_tracking_csv(_write(tmp_path, HEADER + _good_rows(), "ok.csv"))
    with pytest.raises(DataError) as e:
        d.get("angle", "hip_flexion_r")
    msg = _one_line(e)
    assert "ok.csv" in msg and "angle/hip_flexion_r" in msg


@pytest.mark.parametrize(
    "field,value,expect",
    [
        ("mean", "nan", "mean is NaN"),
        ("var", "NaN", "var is NaN"),
        ("var", "inf", "var is infinite"),
        ("mean", "abc", "not a number"),
        ("var", "-0.5", "negative variance"),
    ],
)
def test_bad_value(tmp_path, field, value, expect):
    rows = _good_rows(3).splitlines()
    parts = rows[1].split(",")
    parts[{"mean": 4, "var": 5}[field]] = value
    rows[1] = ",".join(parts)
    p = _write(tmp_path, HEADER + "\n".join(rows) + "\n")
    with pytest.raises(DataError) as e:
        read_tracking_csv(p)
    msg = _one_line(e)
    assert "bad.csv" in msg and "angle/knee_angle_r" in msg and expect in msg
    assert "row 3" in msg
    assert "angle/knee_angle_r sample 1" in msg
    if field == "var" and value.startswith("-"):
        assert "-0.5" in msg


def test_unknown_unit(tmp_path):
    p = _write(tmp_path, HEADER + _good_rows(3, "furlong"))
    with pytest.raises(DataError) as e:
        read_tracking_csv(p)
    msg = _one_line(e)
    assert "bad.csv" in msg and "angle/knee_angle_r" in msg and "furlong" in msg


def test_missing_column(tmp_path):
    p = _write(tmp_path, "type,name,unit,sample,mean\nangle,q,rad,0,0.1\n")
    with pytest.raises(DataError) as e:
        read_tracking_csv(p)
    msg = _one_line(e)
    assert "bad.csv" in msg and "var" in msg and "missing column" in msg


def test_gap_and_inconsistent_counts(tmp_path):
    rows = _good_rows(4).splitlines()
    del rows[2]
    with pytest.raises(DataError, match=r"bad\.csv: variable angle/knee_angle_r: gap.*sample 2"):
        read_tracking_csv(_write(tmp_path, HEADER + "\n".join(rows) + "\n"))
    text = HEADER + _good_rows(3) + _good_rows(4, name="hip_flexion_r")
    with pytest.raises(DataError, match=r"angle/hip_flexion_r: 4 samples.*has 3"):
        read_tracking_csv(_write(tmp_path, text, "cnt.csv"))
    text = HEADER + _good_rows(3) + "speed,x,m/s,0,1,0\nspeed,x,m/s,1,1,0\n"
    with pytest.raises(DataError, match=r"speed/x.*only sample 0"):
        read_tracking_csv(_write(tmp_path, text, "sc.csv"))
    text = HEADER + _good_rows(3) + _good_rows(1)
    with pytest.raises(DataError, match=r"duplicate sample 0"):
        read_tracking_csv(_write(tmp_path, text, "dup.csv"))
    text = HEADER + "angle,q,rad,1.5,0,0\n"
    with pytest.raises(DataError, match=r"angle/q: sample"):
        read_tracking_csv(_write(tmp_path, text, "frac.csv"))


# ---------------------------------------------------------------------------------------
# OpenSim storage
# ---------------------------------------------------------------------------------------


@needs_moco
def test_read_moco_storage():
    c = read_storage(COORDS)
    assert c.n_rows == 50 and len(c.columns) == 10
    assert c.in_degrees is False
    assert c.metadata["nColumns"] == "11" and c.metadata["version"] == "1"
    assert c.time[0] == 0.0 and c.time[-1] == pytest.approx(0.470089, abs=1e-6)
    assert np.all(np.diff(c.time) > 0)
    assert c.column("hip_flexion_r")[0] == pytest.approx(0.664226832)
    td = to_tracking(c)
    assert td.n_samples == 50
    assert td.get("translation", "pelvis_tx").unit == "m"
    assert td.get("angle", "knee_angle_r").mean[0] == pytest.approx(-0.184426289)
    np.testing.assert_array_equal(td.get("angle", "lumbar").var, np.ones(50))
    assert len(td.names("angle")) == 8 and len(td.names("translation")) == 2

    g = read_storage(GRF)
    assert g.n_rows == 50 and len(g.columns) == 18
    np.testing.assert_array_equal(g.time, c.time)
    assert g.columns["ground_force_r_vy"][0] == pytest.approx(29.04783005)
    tg = to_tracking(g, ["ground_force_r_vy", "ground_force_l_vy"], var=4.0)
    assert tg.names("GRF") == ["ground_force_r_vy", "ground_force_l_vy"]
    np.testing.assert_array_equal(tg.get("GRF", "ground_force_l_vy").var, 4.0)


def test_to_tracking_degrees(tmp_path):
    p = tmp_path / "deg.mot"
    t = np.linspace(0, 1, 5)
    write_storage(p, t, {"/jointset/knee_r/knee_angle_r/value": 90 * t, "pelvis_ty": 1 + t}, in_degrees=True)
    tab = read_storage(p)
    assert tab.in_degrees
    td = to_tracking(tab, var={"knee_angle_r": 0.5})
    np.testing.assert_allclose(td.get("angle", "knee_angle_r").mean, np.pi / 2 * t)
    np.testing.assert_allclose(td.get("translation", "pelvis_ty").mean, 1 + t)  # not converted
    np.testing.assert_array_equal(td.get("angle", "knee_angle_r").var, 0.5)
    np.testing.assert_array_equal(td.get("translation", "pelvis_ty").var, 1.0)
    # speeds: rotational ones converted deg/s -> rad/s, translational ones not
    write_storage(
        p, t, {"/jointset/knee_r/knee_angle_r/speed": 90 * t, "/jointset/gp/pelvis_tx/speed": 1 + t}, in_degrees=True
    )
    sp = to_tracking(read_storage(p))
    assert sp.get("coordinate_speed", "knee_angle_r_speed").unit == "rad/s"
    np.testing.assert_allclose(sp.get("coordinate_speed", "knee_angle_r_speed").mean, np.pi / 2 * t)
    np.testing.assert_allclose(sp.get("coordinate_speed", "pelvis_tx_speed").mean, 1 + t)
    # explicit types / rotational override the guesses
    ov = to_tracking(tab, types={"pelvis_ty": "angle"}, rotational=[])
    np.testing.assert_allclose(ov.get("angle", "pelvis_ty").mean, 1 + t)
    np.testing.assert_allclose(ov.get("angle", "knee_angle_r").mean, 90 * t)
    with pytest.raises(DataError, match=r"deg\.mot: column hip_flexion_r: not found"):
        to_tracking(tab, ["hip_flexion_r"])


def test_storage_roundtrip(tmp_path):
    rng = np.random.default_rng(0)
    t = np.sort(rng.uniform(0, 1, 17))
    cols = {
        "/jointset/hip_r/hip_flexion_r/value": rng.normal(size=17) * 1e3,
        "a b": rng.normal(size=17) * 1e-9,
        "c": np.zeros(17),
    }
    p = write_storage(tmp_path / "rt.sto", t, cols, name="myname", metadata={"DataType": "double"})
    assert sorted(os.listdir(tmp_path)) == ["rt.sto"]  # no temp file left behind
    tab = read_storage(p)
    np.testing.assert_array_equal(tab.time, t)
    assert list(tab.columns) == list(cols)
    for k in cols:
        np.testing.assert_array_equal(tab.columns[k], cols[k])  # repr -> bit exact
    assert tab.metadata["name"] == "myname" and tab.metadata["DataType"] == "double"
    assert tab.metadata["nRows"] == "17" and tab.metadata["nColumns"] == "4"
    # overwrite atomically
    write_mot(p, t[:3], {"c": [1, 2, 3]})
    tab = read_storage(p)
    assert tab.n_rows == 3 and list(tab.columns) == ["c"]
    with pytest.raises(DataError, match=r"rt\.sto: column c: 2 values"):
        write_storage(p, t[:3], {"c": [1, 2]})


def test_storage_errors(tmp_path):
    head = "version=1\nnRows=2\nnColumns=2\ninDegrees=no\n"
    cases = {
        "noend.sto": (head + "time\tq\n0\t1\n", "endheader"),
        "notime.sto": (head + "endheader\nt\tq\n0\t1\n1\t2\n", "no 'time' column"),
        "nan.sto": (head + "endheader\ntime\tq\n0\t1\n1\tnan\n", "column q: non-finite"),
        "txt.sto": (head + "endheader\ntime\tq\n0\t1\n1\tx\n", "column q: not a number"),
        "short.sto": (head + "endheader\ntime\tq\n0\t1\n1\n", "1 values, expected 2"),
        "nrows.sto": (head + "endheader\ntime\tq\n0\t1\n", "nRows=2 but 1"),
        "dup.sto": ("nColumns=3\nendheader\ntime\tq\tq\n0\t1\t1\n", "column q: duplicate"),
        "deg.sto": ("inDegrees=maybe\nendheader\ntime\tq\n0\t1\n", "inDegrees"),
    }
    for fname, (text, expect) in cases.items():
        p = tmp_path / fname
        p.write_text(text)
        with pytest.raises(DataError) as e:
            read_storage(p)
        msg = _one_line(e)
        assert msg.startswith(fname + ":"), msg
        assert expect in msg, msg


@needs_moco
def test_opensim_loads_written_file(tmp_path):
    osim = pytest.importorskip("opensim")
    src = read_storage(COORDS)
    for fname, writer in [("coords.sto", write_storage), ("coords.mot", write_mot)]:
        p = writer(tmp_path / fname, src.time, src.columns)
        ts = osim.TimeSeriesTable(str(p))
        assert ts.getNumRows() == 50 and ts.getNumColumns() == 10
        assert list(ts.getColumnLabels()) == list(src.columns)
        np.testing.assert_array_equal(np.array(list(ts.getIndependentColumn())), src.time)
        mat = ts.getMatrix().to_numpy()
        np.testing.assert_array_equal(mat, np.column_stack(list(src.columns.values())))
        assert ts.getTableMetaDataAsString("inDegrees") == "no"
    # and an OpenSim-written file is read back by us
    out = tmp_path / "by_opensim.sto"
    osim.STOFileAdapter.write(ts, str(out))
    back = read_storage(out)
    np.testing.assert_allclose(back.time, src.time, rtol=0, atol=1e-12)
    for k in src.columns:
        np.testing.assert_allclose(back.columns[k], src.columns[k], rtol=1e-12, atol=1e-15)


def test_read_tracking_picks_the_reader_by_suffix(tmp_path):
    """``read_tracking`` dispatches on the registered data readers: .csv → the runMaD reader,
    .sto/.mot → the OpenSim reader; an unknown suffix is a one-line DataError naming them."""
    p = _write(tmp_path, HEADER + _good_rows(), "ok.csv")
    a, b = read_tracking(p), read_tracking_csv(p)
    assert a.variables.keys() == b.variables.keys() and a.min_var == DEFAULT_MIN_VAR
    sto = tmp_path / "q.sto"
    write_storage(sto, [0.0, 0.5], {"hip_flexion_r": [0.1, 0.2]})
    td = read_tracking(sto)
    np.testing.assert_allclose(td.get("angle", "hip_flexion_r").mean, [0.1, 0.2])
    bad = tmp_path / "x.xyz"
    bad.write_text("1")
    with pytest.raises(DataError, match=r"x.xyz: no reader for .xyz files \(readers for: .*\.csv.*\.sto"):
        read_tracking(bad)


def test_a_container_without_floors_is_left_alone():
    v = Variable("angle", "q", "rad", np.zeros(3), np.zeros(3))
    td = TrackingData("mem", {("angle", "q"): v}, {}, 3)  # no reader, no minimum variances
    np.testing.assert_array_equal(td.apply_variance_floor().get("angle", "q").var, np.zeros(3))
