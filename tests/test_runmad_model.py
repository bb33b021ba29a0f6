"""The composed runMaD model: sizes and order (docs/runmad.md), sanity checks of the reference implementation, derivatives."""

from __future__ import annotations

import shutil
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ocpkit
from ocpkit.data import data_dir
from ocpkit.errors import OcpkitError
from ocpkit.testing import check_model, sample_nodes

pytestmark = pytest.mark.skipif(not (data_dir(must_exist=False) / "runmad").is_dir(), reason="no runMaD data")


@pytest.fixture(scope="module")
def model():
    return ocpkit.load_model("runmad")


def test_sizes_and_order(model):
    assert (model.nx, model.nu, model.nf) == (346, 102, 346)
    s = model.state_names
    assert s[:6] == ["pelvis_rotation", "pelvis_obliquity", "pelvis_tilt", "pelvis_tx", "pelvis_ty", "pelvis_tz"]
    assert s[32] == "pro_sup_l" and s[33] == "pelvis_rotation_speed"
    assert s[66] == "s_glut_med1_r" and s[66 + 43] == "s_glut_med1_l" and s[157] == "s_extobl_l"
    assert s[158] == "a_glut_med1_r"
    assert s[250:256] == [f"CP_RCPM_{c}" for c in ("Fx", "Fy", "Fz", "x", "y", "z")]
    assert model.control_names[92:] == [
        f"tau_{c}"
        for c in (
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
        )
    ]
    r = model.residual_names
    assert r[0] == "kin_pelvis_rotation" and r[33] == "eom_pelvis_rotation" and r[66] == "con_glut_med1_r"
    assert r[158] == "act_glut_med1_r" and r[250] == "CP_RCPM_px"


def test_body_weight_and_bounds(model):
    assert model.meta["body_mass"] == pytest.approx(74.9646, abs=1e-4)
    assert model.meta["body_weight"] == pytest.approx(735.1516, abs=1e-3)
    lo, hi = model.state_bounds()
    i = model.state_names.index
    assert (lo[i("s_soleus_r")], hi[i("s_soleus_r")]) == (-1, 3)
    assert (lo[i("a_soleus_r")], hi[i("a_soleus_r")]) == (0, 5)
    assert (lo[i("CP_LTAL_Fy")], hi[i("CP_LTAL_Fy")]) == (-0.5, 3)
    assert hi[i("knee_angle_r")] == pytest.approx(np.radians(10), abs=1e-4)
    w = model.meta["effort_weights"]["volume"]
    assert sum(w.values()) == pytest.approx(1.0)
    assert max(w, key=w.get) in ("u_ercspn_r", "u_ercspn_l") and w["u_ercspn_r"] == pytest.approx(0.0460, abs=1e-4)


def test_neutral_free_fall_residual(model):
    """Neutral state, pelvis accelerating at −g: EOM ≈ 0 up to the 1 N/m SEE/PEE terms."""
    x, u = model.neutral_state(), model.neutral_controls()
    xd = np.zeros_like(x)
    xd[model.state_names.index("pelvis_ty_speed")] = -9.80665
    f = model.residual(x, xd, u)
    eom = [k for k, n in enumerate(model.residual_names) if n.startswith("eom_")]
    assert np.abs(f[eom]).max() < 2e-4  # BW; the linear slack terms give ~6e-5
    xd[model.state_names.index("pelvis_ty_speed")] = 0.0
    f0 = model.residual(x, xd, u)
    assert f0[model.residual_names.index("eom_pelvis_ty")] == pytest.approx(-1.0, abs=1e-3)  # weight, in BW


def test_contact_at_neutral(model):
    """Neutral pose: contact points at y = 0.04624 m; Fy(y = 0, ẏ = 0) = 0.05 BW per point.

    The reference's 0.04624 m comes from the reference's quartic knee fit; with OpenSim's knee spline
    (our choice, docs/runmad.md) the points sit 0.11 mm lower, all at the same height.
    """
    x, u = model.neutral_state(), model.neutral_controls()
    sk = model.skeleton
    mk = sk.marker_positions(x[:33])
    for p in model.meta["contact_points"]:
        assert mk[p][1] == pytest.approx(0.04624, abs=2e-4)
        assert mk[p][1] == pytest.approx(mk["CP_RCPM"][1], abs=1e-9)
        for c, v in zip("xyz", mk[p]):
            x[model.state_names.index(f"{p}_{c}")] = v
    f = model.residual(x, np.zeros_like(x), u)
    pos = [k for k, n in enumerate(model.residual_names) if n.endswith(("_px", "_py", "_pz"))]
    assert np.abs(f[pos]).max() < 1e-12
    # on the ground and at rest the normal-force residual vanishes at Fy = 0.05 BW
    for p in model.meta["contact_points"]:
        x[model.state_names.index(f"{p}_y")] = 0.0
        x[model.state_names.index(f"{p}_Fy")] = 0.05
    f = model.residual(x, np.zeros_like(x), u)
    nrm = [k for k, n in enumerate(model.residual_names) if n.endswith("_normal")]
    assert np.abs(f[nrm]).max() < 1e-12


def test_grf_output_sums_contact_forces(model):
    rng = np.random.default_rng(3)
    x = model.neutral_state() + 0.0
    for p in model.meta["contact_points"]:
        for c in ("Fx", "Fy", "Fz"):
            x[model.state_names.index(f"{p}_{c}")] = rng.uniform(-1, 1)
    y, _ = model.output("grf", x, np.zeros_like(x), model.neutral_controls())
    right = [p for p in model.meta["contact_points"] if p.startswith("CP_R")]
    assert y[1] == pytest.approx(sum(x[model.state_names.index(f"{p}_Fy")] for p in right))


@settings(max_examples=10, deadline=None, suppress_health_check=list(HealthCheck))
@given(seed=st.integers(0, 2**32 - 1))
def test_jacobians_match_finite_differences(model, seed):
    """Every Jacobian entry against central differences at random states within bounds.

    (794 floats per node are too large for Hypothesis' own shrinking; it draws the seed of a
    uniform sample within the bounds instead.)
    """
    x, xd, u = sample_nodes(model, 2, seed)
    rep = check_model(model, x, xd, u, rel_tol=1e-6)
    assert rep.ok, str(rep)


def test_bad_inputs(tmp_path):
    with pytest.raises(OcpkitError, match="does not exist"):
        ocpkit.load_model("runmad", data=str(tmp_path / "nowhere"))
    src = data_dir() / "runmad"
    d = tmp_path / "data" / "runmad"
    d.mkdir(parents=True)
    (d / "runMaD.osim").write_text((src / "runMaD.osim").read_text().replace('<Marker name="CP_', '<Marker name="XX_'))
    shutil.copy(src / "muscle_paths.json", d / "muscle_paths.json")
    with pytest.raises(OcpkitError, match=r"runMaD.osim has no contact-point markers"):
        ocpkit.load_model("runmad", data=str(tmp_path / "data"))
    import json

    (d / "runMaD.osim").write_text((src / "runMaD.osim").read_text())
    paths = json.loads((src / "muscle_paths.json").read_text())
    del paths["muscles"]["soleus_r"]
    (d / "muscle_paths.json").write_text(json.dumps(paths))
    with pytest.raises(OcpkitError, match="soleus_r"):
        ocpkit.load_model("runmad", data=str(tmp_path / "data"))


def test_cli_check_runmad():
    r = subprocess.run(
        [sys.executable, "-m", "ocpkit.cli", "check", "runmad", "--samples", "3"], capture_output=True, text=True
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "PASS  model runmad" in r.stdout
