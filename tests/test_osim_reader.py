"""Tests of the .osim reader (ocpkit_osim.osim)."""

import os
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from ocpkit_osim.osim import CubicSpline, LinearFunction, MultiplierFunction, OsimError, PolynomialFunction, read_osim

RUNMAD = "/work/shared/data/runmad/runMaD.osim"
GAIT2D = "/work/shared/data/moco2d/2D_gait.osim"

pytestmark = pytest.mark.skipif(not os.path.exists(RUNMAD), reason="shared data not available")

SPEC_COORDS = [
    "pelvis_rotation",
    "pelvis_obliquity",
    "pelvis_tilt",
    "pelvis_tx",
    "pelvis_ty",
    "pelvis_tz",
    "hip_flexion_r",
    "hip_adduction_r",
    "hip_rotation_r",
    "knee_angle_r",
    "ankle_angle_r",
    "subtalar_angle_r",
    "mtp_angle_r",
    "hip_flexion_l",
    "hip_adduction_l",
    "hip_rotation_l",
    "knee_angle_l",
    "ankle_angle_l",
    "subtalar_angle_l",
    "mtp_angle_l",
    "lumbar_extension",
    "lumbar_bending",
    "lumbar_rotation",
    "arm_flex_r",
    "arm_add_r",
    "arm_rot_r",
    "elbow_flex_r",
    "pro_sup_r",
    "arm_flex_l",
    "arm_add_l",
    "arm_rot_l",
    "elbow_flex_l",
    "pro_sup_l",
]


def test_runmad_structure():
    m = read_osim(RUNMAD)
    assert m.coordinate_names == SPEC_COORDS
    assert [c.name for c in m.locked_coordinates] == ["wrist_flex_r", "wrist_dev_r", "wrist_flex_l", "wrist_dev_l"]
    assert len(m.bodies) == 20 and m.bodies[0].name == "pelvis"
    assert np.allclose(m.gravity, [0, -9.80665, 0])
    assert m.total_mass == pytest.approx(75.1646, abs=1e-9)
    assert all(j.type == "CustomJoint" for j in m.joints)
    knee = [j for j in m.joints if j.name == "knee_r"][0]
    assert isinstance(knee.spatial_transform[3].function, CubicSpline)
    assert len(knee.spatial_transform[3].function.x) == 12
    assert len(knee.spatial_transform[4].function.x) == 7
    tor = m.body("torso")
    assert np.allclose(np.diag(tor.inertia), [1.4745, 0.7555, 1.4314])
    assert np.allclose(m.body("toes_r").com, [0.0346, 0.006, -0.0175])
    cps = [mk for mk in m.markers if mk.name.startswith("CP")]
    assert len(cps) >= 16 and all(mk.body in ("calcn_r", "toes_r", "calcn_l", "toes_l") for mk in cps)
    knee_c = [c for c in m.coordinates if c.name == "knee_angle_r"][0]
    assert knee_c.range == pytest.approx((-2.7925268, 0.17453293), abs=1e-6)
    assert [c for c in m.coordinates if c.name == "pelvis_ty"][0].default_value == 1.0


def test_runmad_overrides():
    m = read_osim(
        RUNMAD,
        massless_bodies=("talus_r", "talus_l"),
        inertia_overrides={"toes_r": {"zz": 0.001}, "toes_l": {"Izz": 0.001}},
    )
    assert m.total_mass == pytest.approx(74.9646, abs=1e-9)
    assert m.body("talus_r").mass == 0 and not np.any(m.body("talus_l").inertia)
    assert m.body("toes_r").inertia[2, 2] == 0.001 and m.body("toes_l").inertia[2, 2] == 0.001
    m0 = read_osim(RUNMAD)
    assert m0.body("toes_r").inertia[2, 2] == 0.0001  # file default untouched


def test_gait2d_structure():
    m = read_osim(GAIT2D)
    assert m.coordinate_names == [
        "pelvis_tilt",
        "pelvis_tx",
        "pelvis_ty",
        "hip_flexion_l",
        "hip_flexion_r",
        "knee_angle_l",
        "knee_angle_r",
        "ankle_angle_l",
        "ankle_angle_r",
        "lumbar",
    ]
    types = {j.name: j.type for j in m.joints}
    assert types["groundPelvis"] == "PlanarJoint" and types["hip_r"] == "PinJoint"
    assert types["mtp_r"] == "WeldJoint"
    hip = [j for j in m.joints if j.name == "hip_r"][0]
    assert hip.parent == "pelvis" and hip.child == "femur_r"
    assert np.allclose(hip.parent_location, [-0.0682778, -0.0638354, 0.0823307], atol=1e-7)
    assert np.allclose(m.gravity, [0, -9.80665, 0])


def test_functions():
    f = PolynomialFunction((2.0, -1.0, 3.0))
    assert f.eval(2.0) == pytest.approx(9.0) and f.eval(2.0, 1) == pytest.approx(7.0)
    assert f.eval(2.0, 2) == pytest.approx(4.0)
    g = MultiplierFunction(-2.0, LinearFunction(3.0, 1.0))
    assert g.eval(1.0) == pytest.approx(-8.0) and g.eval(1.0, 1) == pytest.approx(-6.0)
    s = CubicSpline([0, 1, 2, 3.5], [0, 1, 0, 2], kind="natural")
    assert s.eval(0.0, 2) == pytest.approx(0.0, abs=1e-12)
    assert s.eval(3.5, 2) == pytest.approx(0.0, abs=1e-12)
    assert np.allclose(s.eval(np.array([0, 1, 2, 3.5])), [0, 1, 0, 2])
    x = np.linspace(-0.5, 4, 37)
    h = 1e-6
    fd = (s.eval(x + h) - s.eval(x - h)) / (2 * h)
    assert np.allclose(fd, s.eval(x, 1), atol=1e-6)


@pytest.mark.parametrize("seed", range(4))
def test_simmspline_matches_opensim(seed):
    osim = pytest.importorskip("opensim")
    rng = np.random.default_rng(seed)
    n = [4, 5, 7, 12][seed]
    x = np.sort(rng.uniform(-2, 2, n))
    y = rng.normal(size=n)
    ref = osim.SimmSpline()
    for a, b in zip(x, y):
        ref.addPoint(float(a), float(b))
    s = CubicSpline(x, y, kind="simm")
    for t in np.concatenate([rng.uniform(x[0] - 1, x[-1] + 1, 40), x]):
        v = osim.Vector(1, float(t))
        assert s.eval(t) == pytest.approx(ref.calcValue(v), abs=1e-12)
        assert s.eval(t, 1) == pytest.approx(ref.calcDerivative(osim.StdVectorInt([0]), v), abs=1e-10)
        assert s.eval(t, 2) == pytest.approx(ref.calcDerivative(osim.StdVectorInt([0, 0]), v), abs=1e-8)


def test_knee_spline_matches_opensim():
    osim = pytest.importorskip("opensim")
    m = read_osim(RUNMAD)
    knee = [j for j in m.joints if j.name == "knee_r"][0]
    for ax in knee.spatial_transform[3:5]:
        ref = osim.SimmSpline()
        for a, b in zip(ax.function.x, ax.function.y):
            ref.addPoint(float(a), float(b))
        for t in np.linspace(-2.79, 0.17, 101):  # includes extrapolation below -2.0944
            v = osim.Vector(1, float(t))
            assert ax.function.eval(t) == pytest.approx(ref.calcValue(v), abs=1e-14)


def _modified_copy(src, tmp_path, fn, name="bad.osim"):
    tree = ET.parse(src)
    fn(tree.getroot())
    p = tmp_path / name
    tree.write(p)
    return p


def test_unsupported_joint(tmp_path):
    def change(root):
        je = root.find(".//JointSet/objects/PinJoint[@name='hip_r']")
        je.tag = "BallJoint"

    p = _modified_copy(GAIT2D, tmp_path, change, "badjoint.osim")
    with pytest.raises(OsimError) as ei:
        read_osim(p)
    msg = str(ei.value)
    assert "BallJoint" in msg and "hip_r" in msg and "badjoint.osim" in msg
    assert "\n" not in msg


def test_unsupported_function(tmp_path):
    def change(root):
        for ta in root.iter("TransformAxis"):
            fe = ta.find("function")
            if fe is not None and fe.find("LinearFunction") is not None:
                fe.find("LinearFunction").tag = "StepFunction"
                return

    p = _modified_copy(RUNMAD, tmp_path, change, "badfunc.osim")
    with pytest.raises(OsimError) as ei:
        read_osim(p)
    msg = str(ei.value)
    assert "StepFunction" in msg and "ground_pelvis" in msg and "badfunc.osim" in msg
    assert isinstance(ei.value, ValueError)


def test_constraint_rejected(tmp_path):
    def change(root):
        cs = root.find(".//ConstraintSet/objects")
        ET.SubElement(cs, "CoordinateCouplerConstraint", name="cc1")

    p = _modified_copy(RUNMAD, tmp_path, change, "badcons.osim")
    with pytest.raises(OsimError, match="CoordinateCouplerConstraint.*cc1.*badcons.osim"):
        read_osim(p)
