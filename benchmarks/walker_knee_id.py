"""OpenSim's inverse dynamics of a walker knee (one coordinate driving several rotations) versus an
exact reference, and ocpkit's skeleton versus the same reference.

Reference: M(q) from OpenSim's own mass matrix (``calcM``, exact: it agrees with ocpkit's to
round-off), the velocity terms from its Christoffel symbols (∂M/∂q by central differences,
:func:`ocpkit_osim.opensim_oracle.christoffel_velocity_terms`), and gravity and M q̈ from
OpenSim's inverse dynamics at zero speed (exact).  States: coordinates uniform in their ranges,
all speeds zero except both knee angles at ±``--knee-speed`` rad/s, q̈ = 0.

Run: PYTHONPATH=src:plugins python benchmarks/walker_knee_id.py [--model PATH] [--states 10]
"""

import argparse
import os
import tempfile

import numpy as np

from ocpkit_osim.multibody import Skeleton
from ocpkit_osim.opensim_oracle import OpenSimOracle, christoffel_velocity_terms
from ocpkit_osim.osim import read_osim

DEFAULT = os.path.join(os.environ.get("OCPKIT_DATA", "/work/shared/data"), "moco3d", "subject_walk_scaled.osim")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default=DEFAULT)
    ap.add_argument("--states", type=int, default=10)
    ap.add_argument("--knee-speed", type=float, default=3.0)
    args = ap.parse_args()
    import opensim

    opensim.Logger.setLevelString("error")
    m = read_osim(args.model)
    sk = Skeleton.from_osim(m)
    with tempfile.TemporaryDirectory() as d:
        p = os.path.join(d, "skeleton.osim")
        sk.to_osim(p)
        orc = OpenSimOracle(p, sk.coordinate_names, dependent=m.dependent_coordinates)
        knees = [i for i, n in enumerate(sk.coordinate_names) if n.startswith("knee_angle")]
        rng = np.random.default_rng(0)
        z = np.zeros(sk.ndof)
        e_os, e_ours, e_zero = np.zeros(sk.ndof), np.zeros(sk.ndof), 0.0
        for _ in range(args.states):
            q = rng.uniform(sk.q_lower, sk.q_upper)
            qd = np.zeros(sk.ndof)
            qd[knees] = args.knee_speed * rng.choice([-1.0, 1.0], len(knees))
            ref = orc.inverse_dynamics(q, z, z) + christoffel_velocity_terms(orc.mass_matrix, q, qd)
            e_os = np.maximum(e_os, np.abs(orc.inverse_dynamics(q, qd, z) - ref))
            e_ours = np.maximum(e_ours, np.abs(sk.inverse_dynamics(q, qd, z) - ref))
            e_zero = max(e_zero, np.abs(orc.inverse_dynamics(q, z, z) - sk.inverse_dynamics(q, z, z)).max())
    print(f"model: {args.model}  ndof={sk.ndof}  states={args.states}  knee speeds ±{args.knee_speed} rad/s")
    print(f"zero speed: max |OpenSim ID − ocpkit ID| = {e_zero:.2e} N·m (N for translations)")
    print(
        f"at speed:   max |OpenSim ID − exact| = {e_os.max():.3g} ({sk.coordinate_names[int(e_os.argmax())]}); "
        f"max |ocpkit ID − exact| = {e_ours.max():.2e} N·m (N for translations)"
    )
    worst = np.argsort(-e_os)[:6]
    print("OpenSim's largest errors: " + ", ".join(f"{sk.coordinate_names[i]} {e_os[i]:.3g}" for i in worst))


if __name__ == "__main__":
    main()
