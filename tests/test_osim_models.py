"""The skeletons of the models that ship with OpenSim and of Moco's 3D walking example versus
OpenSim 4.6 at random states: body frames and markers, inverse dynamics, mass matrix.

Where OpenSim's inverse dynamics is exact (every joint rotation driven by its own coordinate)
it is compared directly at random q, q̇, q̈.  For models with a walker knee (one coordinate
driving several rotations) OpenSim's inverse dynamics is exact only at zero speed: there it is
compared at q̇ = 0 and the velocity terms are compared with the Christoffel symbols of OpenSim's
own mass matrix (docs/osim-reader.md).  The first build of each model generates and compiles
its C code (minutes for the 3D models); later runs load it from the cache."""

import os

import numpy as np
import pytest

from ocpkit_osim.multibody import Skeleton
from ocpkit_osim.opensim_oracle import christoffel_velocity_terms
from ocpkit_osim.osim import read_osim

DATA = "/work/shared/data"
MODELS = {
    "subject_walk_scaled": "moco3d/subject_walk_scaled.osim",
    "Rajagopal2016": "osim-models/Rajagopal2016.osim",
    "RajagopalLaiUhlrich2023": "osim-models/RajagopalLaiUhlrich2023.osim",
    "gait2392_thelen": "osim-models/gait2392_thelen2003muscle.osim",
    "gait2392_millard": "osim-models/gait2392_millard2012muscle.osim",
    "gait10dof18musc": "osim-models/gait10dof18musc.osim",
    "Hamner2010": "osim-models/FullBodyModel_Hamner2010_v2_0.osim",
}
NSTATES = 3


def has_walker_joint(model):
    """True if some free coordinate drives two or more rotations of one joint."""
    free = set(model.coordinate_names) | {d.name for d in model.dependent_coordinates}
    for j in model.joints:
        rot = [a.coordinates[0] for a in j.spatial_transform[:3] if a.coordinates and a.coordinates[0] in free]
        if len(rot) != len(set(rot)):
            return True
    return False


@pytest.fixture(scope="module", params=list(MODELS))
def case(request, tmp_path_factory):
    path = os.path.join(DATA, MODELS[request.param])
    if not os.path.exists(path):
        pytest.skip(f"{path} not available")
    pytest.importorskip("opensim")
    import opensim
    from ocpkit_osim.opensim_oracle import OpenSimOracle

    opensim.Logger.setLevelString("error")
    m = read_osim(path)
    sk = Skeleton.from_osim(m)
    p = tmp_path_factory.mktemp(request.param) / "skeleton.osim"
    sk.to_osim(p)
    orc = OpenSimOracle(p, sk.coordinate_names, dependent=m.dependent_coordinates)
    return request.param, sk, orc


def _states(sk, n, seed):
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(sk.q_lower, sk.q_upper, (n, sk.ndof)),
        rng.uniform(-3, 3, (n, sk.ndof)),
        rng.uniform(-20, 20, (n, sk.ndof)),
    )


def test_reader_eliminates_patella_couplers(case):
    name, sk, _ = case
    dep = [d.name for d in sk.model.dependent_coordinates]
    assert not set(dep) & set(sk.coordinate_names)
    if name.startswith(("subject", "Rajagopal")):
        assert dep == ["knee_angle_r_beta", "knee_angle_l_beta"]
        assert has_walker_joint(sk.model)
        pat = sk.ancestor_dofs("patella_r")
        assert sk.coordinate_names.index("knee_angle_r") in pat  # moved by the knee angle
    else:
        assert dep == [] and not has_walker_joint(sk.model)


def test_kinematics_vs_opensim(case):
    _, sk, orc = case
    q, _, _ = _states(sk, NSTATES, 1)
    O, R = sk.body_poses(q)
    mk = sk.marker_positions(q)
    for i in range(len(q)):
        ref = orc.body_poses(q[i], sk.body_names)
        for k, b in enumerate(sk.body_names):
            assert np.abs(ref[b][0] - O[i, k]).max() <= 1e-8 * max(1.0, np.abs(ref[b][0]).max())
            assert np.abs(ref[b][1] - R[i, k]).max() <= 1e-12
        refm = orc.marker_positions(q[i])
        assert set(refm) == set(mk)
        for nm in refm:
            assert np.abs(refm[nm] - mk[nm][i]).max() <= 1e-8 * max(1.0, np.abs(refm[nm]).max())


def test_inverse_dynamics_vs_opensim(case):
    _, sk, orc = case
    q, qd, qdd = _states(sk, NSTATES, 2)
    if has_walker_joint(sk.model):
        qd = np.zeros_like(qd)  # OpenSim is exact only at zero speed for these joints
    tau = sk.inverse_dynamics(q, qd, qdd)
    ref = np.array([orc.inverse_dynamics(q[i], qd[i], qdd[i]) for i in range(len(q))])
    assert np.abs(tau - ref).max() <= 1e-8 * np.abs(ref).max()
    M, Mr = sk.mass_matrix(q[0]), orc.mass_matrix(q[0])
    assert np.abs(M - Mr).max() <= 1e-10 * np.abs(Mr).max()


def test_velocity_terms_vs_christoffel_of_opensim_mass_matrix(case):
    _, sk, orc = case
    q, qd, _ = _states(sk, 1, 3)
    z = np.zeros(sk.ndof)
    c = sk.inverse_dynamics(q[0], qd[0], z) - sk.inverse_dynamics(q[0], z, z)
    c_ref = christoffel_velocity_terms(orc.mass_matrix, q[0], qd[0])
    assert np.abs(c_ref).max() > 1.0
    assert np.abs(c - c_ref).max() <= 1e-7 * np.abs(c_ref).max()
