"""Path-length accuracy of fit-paths polynomials fitted over a model's own coordinate ranges versus
over realistic ranges, both evaluated at random poses inside the realistic ranges.

Default: Hamner2010 (hip ranges ±120°) and the validity ranges of runMaD's reference
muscle_paths.json (the runMaD model derives from Hamner2010; same coordinate names).

Run: PYTHONPATH=src:plugins python benchmarks/fitpaths_ranges.py [--muscles ...] [--poses 300]
"""

import argparse
import json
import os
import tempfile
import warnings

import numpy as np

from ocpkit_osim.fitpaths import RangeWarning, fit_paths

DATA = os.environ.get("OCPKIT_DATA", "/work/shared/data")
HAMNER = os.path.join(DATA, "osim-models", "FullBodyModel_Hamner2010_v2_0.osim")
RANGES = os.path.join(DATA, "runmad", "muscle_paths.json")


def poly_length(entry, Q):
    """sum_j coef_j prod_k q_k^exp_jk at poses Q (n, ndof) (inside the validity ranges)."""
    E = np.asarray(entry["exp"], int)
    c = np.asarray(entry["coef"], float)
    return (np.prod(Q[:, None, :] ** E[None], axis=2) * c).sum(axis=1)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--model", default=HAMNER)
    ap.add_argument("--ranges", default=RANGES)
    ap.add_argument(
        "--muscles", nargs="+", default=["glut_max1_r", "glut_med1_r", "psoas_r", "add_long_r", "iliacus_r"]
    )
    ap.add_argument("--poses", type=int, default=300)
    args = ap.parse_args()
    import opensim

    opensim.Logger.setLevelString("error")
    realistic = json.load(open(args.ranges))["validity_range"]
    with tempfile.TemporaryDirectory() as d:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", RangeWarning)
            fit_paths(args.model, os.path.join(d, "own.json"), muscles=args.muscles)
        own = json.load(open(os.path.join(d, "own.json")))
        fit_paths(args.model, os.path.join(d, "real.json"), muscles=args.muscles, coordinates_ranges=realistic)
        real = json.load(open(os.path.join(d, "real.json")))
    print(
        f"model {os.path.basename(args.model)}: {len(caught)} range warnings with its own ranges "
        f"({', '.join(str(w.message).split(chr(39))[1] for w in caught)})"
    )
    m = opensim.Model(args.model)
    s = m.initSystem()
    cs = m.getCoordinateSet()
    mus = {x.getName(): x for x in m.getMuscleList()}
    rng = np.random.default_rng(0)
    for nm in args.muscles:
        dofs = own["muscles"][nm]["dofs"]
        lo = np.array([realistic[c][0] for c in dofs])
        hi = np.array([realistic[c][1] for c in dofs])
        Q = lo + (hi - lo) * rng.random((args.poses, len(dofs)))
        L = np.empty(len(Q))
        for i, q in enumerate(Q):
            for c, v in zip(dofs, q):
                cs.get(c).setValue(s, float(v), False)
            m.realizePosition(s)
            L[i] = mus[nm].getLength(s)
        e_own = np.abs(poly_length(own["muscles"][nm], Q) - L).max()
        e_real = np.abs(poly_length(real["muscles"][nm], Q) - L).max()
        print(
            f"{nm:12s} ({', '.join(dofs)}): max length error at {args.poses} realistic poses: "
            f"fitted over own ranges {e_own * 1e3:.2f} mm, over realistic ranges {e_real * 1e3:.2f} mm"
        )


if __name__ == "__main__":
    main()
