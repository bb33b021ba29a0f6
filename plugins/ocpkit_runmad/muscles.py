"""Muscle numerics for the runMaD model (Nitschke et al. 2020).

Pure, vectorised numpy functions; no model-component machinery.  Three parts:

* :func:`load_muscle_paths` / :class:`MusclePaths` — muscle–tendon length polynomials
  L_m(q) with linear extrapolation outside the per-DOF validity ranges (Nitschke et al. 2020), their
  first derivatives on a fixed sparse (muscle, dof) pattern and second derivatives on a
  fixed (muscle, dof_a, dof_b) pattern.
* :func:`read_muscle_params` / :func:`hill_residuals` — the van den Bogert Hill model
  translated from Thelen2003 parameters (Nitschke et al. 2020): contraction residual, activation
  residual, SEE force, CE power and all elementwise partial derivatives.
* :func:`muscle_generalized_forces` / :func:`moment_jacobian_pattern` /
  :func:`muscle_moment_jacobian` — generalised forces τ_j = Σ_m −(∂L_m/∂q_j) F_SEE,m and
  their Jacobian values w.r.t. s and q on declared sparsity patterns.

Shapes: ``n`` = number of evaluation points (nodes), ``nmus`` muscles, ``ndof``
coordinates (the ``coordinate_names`` given to :func:`load_muscle_paths`).
"""

from __future__ import annotations

import json
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

__all__ = [
    "PathsError",
    "MusclePaths",
    "PathEval",
    "load_muscle_paths",
    "MuscleParams",
    "read_muscle_params",
    "HillResult",
    "hill_residuals",
    "activation_lambda",
    "muscle_generalized_forces",
    "MomentJacobianPattern",
    "moment_jacobian_pattern",
    "muscle_moment_jacobian",
]


class PathsError(ValueError):
    """Invalid muscle-path file (message names the file and the muscle/field)."""


class ParamsError(ValueError):
    """Invalid or incomplete muscle parameters in an .osim file."""


# ---------------------------------------------------------------------------------------
# Length polynomials
# ---------------------------------------------------------------------------------------

_MAXSLOT = 4  # max number of DOFs per muscle supported in the term table (padded)


@dataclass(frozen=True)
class PathEval:
    """Result of :meth:`MusclePaths.evaluate`.

    L      : (n, nmus)      muscle–tendon lengths [m]
    dLdq   : (n, npairs)    ∂L_m/∂q_j on ``MusclePaths.pairs`` [m/rad or m/m]
    d2Ldq2 : (n, ntriples)  ∂²L_m/∂q_a∂q_b on ``MusclePaths.triples`` (None if order < 2)
    """

    L: np.ndarray
    dLdq: np.ndarray | None
    d2Ldq2: np.ndarray | None


@dataclass(frozen=True, eq=False)
class MusclePaths:
    """Parsed length polynomials with a flattened term table.

    Attributes
    ----------
    names : tuple[str]            muscle names, in evaluation order (nmus)
    coordinate_names : tuple[str] DOF names (ndof); q columns follow this order
    muscle_dofs : tuple[tuple[int]] per muscle, the global DOF indices of its polynomial
                                  columns (file order)
    lo, hi : (ndof,)              validity range per DOF (−inf/+inf where none)
    pairs : (npairs, 2) int       (muscle, dof) with a nonzero exponent in some term;
                                  sorted by muscle, then by the muscle's column order
    triples : (ntriples, 3) int   (muscle, dof_a, dof_b) where ∂²L/∂q_a∂q_b is
                                  structurally nonzero (some term with e_a ≥ 1 and
                                  e_b ≥ 1 for a ≠ b, or e_a ≥ 2 for a = b).  BOTH
                                  orders (a, b) and (b, a) are listed; sorted by muscle,
                                  then a, then b (column order)
    constant : (nmus,)            coefficient of the all-zero-exponent term (L at q = 0)
    """

    names: tuple
    coordinate_names: tuple
    muscle_dofs: tuple
    lo: np.ndarray
    hi: np.ndarray
    pairs: np.ndarray
    triples: np.ndarray
    constant: np.ndarray
    source: str
    # flattened term table (private)
    _maxexp: int = 0
    _tdof: np.ndarray = field(default=None, repr=False)  # (nterm, S) global dof per slot
    _texp: np.ndarray = field(default=None, repr=False)  # (nterm, S) exponent per slot
    _tcoef: np.ndarray = field(default=None, repr=False)  # (nterm,)
    _tstart: np.ndarray = field(default=None, repr=False)  # (nmus,) reduceat offsets
    # derivative entry tables: (entry -> term, derivative order per slot)
    _p_term: np.ndarray = field(default=None, repr=False)
    _p_ord: np.ndarray = field(default=None, repr=False)
    _p_start: np.ndarray = field(default=None, repr=False)
    _t_term: np.ndarray = field(default=None, repr=False)
    _t_ord: np.ndarray = field(default=None, repr=False)
    _t_start: np.ndarray = field(default=None, repr=False)

    @property
    def nmus(self) -> int:
        return len(self.names)

    @property
    def ndof(self) -> int:
        return len(self.coordinate_names)

    @property
    def npairs(self) -> int:
        return int(self.pairs.shape[0])

    @property
    def ntriples(self) -> int:
        return int(self.triples.shape[0])

    def power_table(self, q: np.ndarray, order: int = 2):
        """P(q_j, p), ∂P/∂q, ∂²P/∂q² for p = 0..maxexp, each (n, ndof, maxexp+1).

        Inside [lo_j, hi_j]: q^p.  Outside, for p ≥ 2, linear extrapolation from the
        nearest bound b: b^p + p b^(p−1) (q − b) (second derivative 0).  P(q,0) = 1 and
        P(q,1) = q everywhere.  (Nitschke et al. 2020.)
        """
        q = np.asarray(q, dtype=float)
        E = self._maxexp + 1
        p = np.arange(E, dtype=float)
        qc = np.clip(q, self.lo, self.hi)  # (n, ndof)
        dq = (q - qc)[..., None]
        # powers qc^k, k = 0..E-1, by repeated multiplication (no float pow)
        pw = np.empty(qc.shape + (E,))
        pw[..., 0] = 1.0
        for k in range(1, E):  # E ≤ 5: loop over exponents only
            pw[..., k] = pw[..., k - 1] * qc
        pm1 = np.concatenate([np.zeros(qc.shape + (1,)), pw[..., :-1]], axis=-1)  # qc^(p−1), 0 for p = 0
        P = pw + p * pm1 * dq
        if order < 1:
            return P, None, None
        dP = p * pm1
        if order < 2:
            return P, dP, None
        pm2 = np.concatenate([np.zeros(qc.shape + (2,)), pw[..., :-2]], axis=-1) if E > 2 else np.zeros_like(pw)
        d2P = np.where(dq == 0.0, p * (p - 1.0) * pm2, 0.0)
        return P, dP, d2P

    def evaluate(self, q: np.ndarray, order: int = 2) -> PathEval:
        """Lengths and derivatives at q (n, ndof) — or (ndof,), treated as n = 1.

        Returns :class:`PathEval` with L (n, nmus), dLdq (n, npairs) if order ≥ 1 and
        d2Ldq2 (n, ntriples) if order ≥ 2 (on ``pairs`` / ``triples``).
        """
        q = np.atleast_2d(np.asarray(q, dtype=float))
        if q.shape[1] != self.ndof:
            raise ValueError(f"q must have {self.ndof} columns, got shape {q.shape}")
        P, dP, d2P = self.power_table(q, order)
        n = q.shape[0]
        # stack derivative orders: (n, ndof, maxexp+1, 3)
        tabs = [P] + ([dP] if order >= 1 else []) + ([d2P] if order >= 2 else [])
        # pad to 3 derivative orders so flat indices do not depend on `order`
        while len(tabs) < 3:
            tabs.append(np.zeros_like(P))
        T = np.stack(tabs, axis=-1).reshape(n, -1)  # (n, ndof·(maxexp+1)·3)
        flat = self._flat_indices()

        def _reduce(key, start):
            # values (n, nentries) = coef * prod_slots T[:, dof, exp, ord]  (one flat gather)
            idx, coef = flat[key]
            vals = T[:, idx].prod(axis=-1) * coef
            return np.add.reduceat(vals, start, axis=1)

        L = _reduce("L", self._tstart)
        dL = d2L = None
        if order >= 1:
            dL = _reduce("dL", self._p_start) if self.npairs else np.zeros((n, 0))
        if order >= 2:
            d2L = _reduce("d2L", self._t_start) if self.ntriples else np.zeros((n, 0))
        return PathEval(L=L, dLdq=dL, d2Ldq2=d2L)

    def _flat_indices(self) -> dict:
        """Flat gather indices into the stacked power table (built once)."""
        cached = self.__dict__.get("_flat_cache")
        if cached is not None:
            return cached
        E = self._maxexp + 1

        def flat(term_idx, ordr):
            return (self._tdof[term_idx] * E + self._texp[term_idx]) * 3 + ordr, self._tcoef[term_idx]

        out = {"L": flat(np.arange(self._tdof.shape[0]), np.zeros_like(self._tdof))}
        if self.npairs:
            out["dL"] = flat(self._p_term, self._p_ord)
        if self.ntriples:
            out["d2L"] = flat(self._t_term, self._t_ord)
        object.__setattr__(self, "_flat_cache", out)
        return out

    def moment_arms(self, q: np.ndarray) -> np.ndarray:
        """Dense moment arms −∂L/∂q, shape (n, nmus, ndof) (convenience, tests/plots)."""
        ev = self.evaluate(q, order=1)
        out = np.zeros((ev.L.shape[0], self.nmus, self.ndof))
        out[:, self.pairs[:, 0], self.pairs[:, 1]] = -ev.dLdq
        return out


def _fail(path, where, msg):
    raise PathsError(f"{path}: {where}: {msg}")


def load_muscle_paths(path, coordinate_names: Sequence[str], muscle_names: Sequence[str] | None = None) -> MusclePaths:
    """Parse ``muscle_paths.json`` into a :class:`MusclePaths`.

    Parameters
    ----------
    path : str | Path        the JSON file (format "ocp muscle-tendon length polynomials v1")
    coordinate_names : seq   model DOF names; q columns of ``evaluate`` follow this order
    muscle_names : seq|None  muscles to load, in this order (default: file order).  A name
                             not in the file raises :class:`PathsError`.

    Raises :class:`PathsError` (one line, naming the file and the muscle/field) for an
    unreadable file, a missing muscle, a DOF not in ``coordinate_names``, a malformed
    ``dofs``/``exp``/``coef`` entry, or a malformed ``validity_range``.
    """
    path = Path(path)
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, json.JSONDecodeError) as exc:
        raise PathsError(f"{path}: cannot read: {exc}".replace("\n", " ")) from None
    if not isinstance(data, dict) or not isinstance(data.get("muscles"), dict):
        _fail(path, "muscles", "missing or not an object")
    coords = [str(c) for c in coordinate_names]
    cindex = {c: i for i, c in enumerate(coords)}
    if len(cindex) != len(coords):
        raise ValueError("coordinate_names contains duplicates")
    ndof = len(coords)

    # validity ranges
    lo = np.full(ndof, -np.inf)
    hi = np.full(ndof, np.inf)
    vr = data.get("validity_range", {})
    if vr is None:
        vr = {}
    if not isinstance(vr, dict):
        _fail(path, "validity_range", "not an object")
    for dof, rng in vr.items():
        if dof not in cindex:
            _fail(path, f"validity_range[{dof!r}]", "DOF not in coordinate_names")
        if rng is None:
            continue
        if (
            not isinstance(rng, (list, tuple))
            or len(rng) != 2
            or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in rng)
            or not rng[0] < rng[1]
        ):
            _fail(path, f"validity_range[{dof!r}]", f"expected [lo, hi] with lo < hi, got {rng!r}")
        lo[cindex[dof]], hi[cindex[dof]] = float(rng[0]), float(rng[1])

    mus_data = data["muscles"]
    names = list(mus_data.keys()) if muscle_names is None else [str(m) for m in muscle_names]
    if len(set(names)) != len(names):
        raise ValueError("muscle_names contains duplicates")

    tdof, texp, tcoef, tstart, const, mdofs = [], [], [], [], [], []
    pairs, triples = [], []
    p_term, p_ord, t_term, t_ord = [], [], [], []
    p_start, t_start = [], []
    maxexp = 1
    for m, name in enumerate(names):
        if name not in mus_data:
            _fail(path, f"muscle {name!r}", "missing from file")
        ent = mus_data[name]
        if not isinstance(ent, dict):
            _fail(path, f"muscle {name!r}", "entry is not an object")
        for key in ("dofs", "exp", "coef"):
            if key not in ent:
                _fail(path, f"muscle {name!r} field {key!r}", "missing")
        dofs, exps, coefs = ent["dofs"], ent["exp"], ent["coef"]
        if (
            not isinstance(dofs, list)
            or not dofs
            or len(dofs) > _MAXSLOT
            or not all(isinstance(d, str) for d in dofs)
            or len(set(dofs)) != len(dofs)
        ):
            _fail(path, f"muscle {name!r} field 'dofs'", f"expected 1..{_MAXSLOT} distinct DOF names, got {dofs!r}")
        for d in dofs:
            if d not in cindex:
                _fail(path, f"muscle {name!r} field 'dofs'", f"DOF {d!r} not in coordinate_names")
        gd = [cindex[d] for d in dofs]
        nd = len(gd)
        if not isinstance(exps, list) or not exps:
            _fail(path, f"muscle {name!r} field 'exp'", "expected a non-empty list of exponent rows")
        for row in exps:
            if (
                not isinstance(row, list)
                or len(row) != nd
                or not all(isinstance(e, int) and not isinstance(e, bool) and 0 <= e <= 8 for e in row)
            ):
                _fail(path, f"muscle {name!r} field 'exp'", f"each row must be {nd} integers in 0..8, got {row!r}")
        if (
            not isinstance(coefs, list)
            or len(coefs) != len(exps)
            or not all(isinstance(c, (int, float)) and not isinstance(c, bool) and math.isfinite(c) for c in coefs)
        ):
            _fail(path, f"muscle {name!r} field 'coef'", f"expected {len(exps)} finite numbers (one per exp row)")
        E = np.array(exps, dtype=int)
        if len({tuple(r) for r in exps}) != len(exps):
            _fail(path, f"muscle {name!r} field 'exp'", "duplicate exponent rows")
        maxexp = max(maxexp, int(E.max()))
        zero_rows = np.flatnonzero(E.sum(axis=1) == 0)
        const.append(float(coefs[zero_rows[0]]) if zero_rows.size else 0.0)
        mdofs.append(tuple(gd))

        base = len(tcoef)
        tstart.append(base)
        for j, row in enumerate(exps):
            tdof.append(gd + [0] * (_MAXSLOT - nd))
            texp.append(list(row) + [0] * (_MAXSLOT - nd))
            tcoef.append(float(coefs[j]))
        # pairs: slot k with some nonzero exponent
        for k in range(nd):
            terms = np.flatnonzero(E[:, k] > 0)
            if terms.size == 0:
                continue
            pairs.append((m, gd[k]))
            p_start.append(len(p_term))
            for t in terms:
                o = [0] * _MAXSLOT
                o[k] = 1
                p_term.append(base + t)
                p_ord.append(o)
        # triples
        for ka in range(nd):
            for kb in range(nd):
                if ka == kb:
                    terms = np.flatnonzero(E[:, ka] >= 2)
                else:
                    terms = np.flatnonzero((E[:, ka] >= 1) & (E[:, kb] >= 1))
                if terms.size == 0:
                    continue
                triples.append((m, gd[ka], gd[kb]))
                t_start.append(len(t_term))
                for t in terms:
                    o = [0] * _MAXSLOT
                    if ka == kb:
                        o[ka] = 2
                    else:
                        o[ka] = 1
                        o[kb] = 1
                    t_term.append(base + t)
                    t_ord.append(o)

    def iarr(x, ncol=None):
        a = np.array(x, dtype=np.intp)
        if ncol is not None:
            a = a.reshape(-1, ncol)
        return a

    return MusclePaths(
        names=tuple(names),
        coordinate_names=tuple(coords),
        muscle_dofs=tuple(mdofs),
        lo=lo,
        hi=hi,
        pairs=iarr(pairs, 2),
        triples=iarr(triples, 3),
        constant=np.array(const),
        source=str(path),
        _maxexp=maxexp,
        _tdof=iarr(tdof, _MAXSLOT),
        _texp=iarr(texp, _MAXSLOT),
        _tcoef=np.array(tcoef),
        _tstart=iarr(tstart),
        _p_term=iarr(p_term),
        _p_ord=iarr(p_ord, _MAXSLOT),
        _p_start=iarr(p_start),
        _t_term=iarr(t_term),
        _t_ord=iarr(t_ord, _MAXSLOT),
        _t_start=iarr(t_start),
    )


# ---------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------

#: muscle constants (Nitschke et al. 2020)
A_HILL = 0.25
PEE_SLACK = 1.0
U_MAX = 0.04
K_REL = 1.0
LAMBDA0, LAMBDA1 = 0.5025, 0.5341
CE_DAMPING = 0.001
PENNATION_MIN = 0.01


@dataclass(frozen=True, eq=False)
class MuscleParams:
    """Per-muscle parameters, each an (nmus,) array (broadcast against (n, nmus)).

    Fmax [N], Lceopt [m], Lslack [m], phi0 [rad], Tact, Tdeact [s] from the .osim;
    W = sqrt(KshapeActive) (=√0.5), gmax = Flen (=1.8), A = 0.25, Vmax (=10, in Lceopt/s,
    i.e. the normalised maximal shortening velocity), c3 = Vmax·A·(gmax−1)/(A+1)
    (=1.6 Lceopt/s), kPEE = k_rel/W² (=2, Fmax/Lceopt²), kSEE = 1/(0.04·Lslack)² (Fmax/m²),
    k1PEE = Lceopt/Fmax (1 N/m linear PEE term in normalised units), PEEslack = 1,
    b = sin φ0, pennated = φ0 ≥ 0.01, weight = Fmax·Lceopt (volume weight, N·m).
    """

    names: tuple
    Fmax: np.ndarray
    Lceopt: np.ndarray
    Lslack: np.ndarray
    phi0: np.ndarray
    Tact: np.ndarray
    Tdeact: np.ndarray
    W: np.ndarray
    gmax: np.ndarray
    A: np.ndarray
    Vmax: np.ndarray
    c3: np.ndarray
    kPEE: np.ndarray
    kSEE: np.ndarray
    k1PEE: np.ndarray
    PEEslack: np.ndarray
    b: np.ndarray
    pennated: np.ndarray
    weight: np.ndarray

    @property
    def nmus(self) -> int:
        return len(self.names)

    @classmethod
    def from_arrays(
        cls, names, Fmax, Lceopt, Lslack, phi0, Tact=0.01, Tdeact=0.04, KshapeActive=0.5, Flen=1.8, Vmax=10.0
    ) -> "MuscleParams":
        """Build parameters from raw arrays (derived constants, Nitschke et al. 2020)."""
        nm = len(names)

        def arr(x):
            return np.broadcast_to(np.asarray(x, dtype=float), (nm,)).copy()

        Fmax, Lceopt, Lslack, phi0 = arr(Fmax), arr(Lceopt), arr(Lslack), arr(phi0)
        W = np.sqrt(arr(KshapeActive))
        gmax = arr(Flen)
        A = arr(A_HILL)
        Vmax = arr(Vmax)
        pennated = phi0 >= PENNATION_MIN
        return cls(
            names=tuple(names),
            Fmax=Fmax,
            Lceopt=Lceopt,
            Lslack=Lslack,
            phi0=phi0,
            Tact=arr(Tact),
            Tdeact=arr(Tdeact),
            W=W,
            gmax=gmax,
            A=A,
            Vmax=Vmax,
            c3=Vmax * A * (gmax - 1.0) / (A + 1.0),
            kPEE=K_REL / W**2,
            kSEE=1.0 / (U_MAX * Lslack) ** 2,
            k1PEE=Lceopt / Fmax,
            PEEslack=arr(PEE_SLACK),
            b=np.where(pennated, np.sin(phi0), 0.0),
            pennated=pennated,
            weight=Fmax * Lceopt,
        )


def read_muscle_params(osim_path, muscle_names: Sequence[str]) -> MuscleParams:
    """Read Thelen2003Muscle parameters for ``muscle_names`` (in that order) from an .osim.

    Fields read per muscle: max_isometric_force, optimal_fiber_length, tendon_slack_length,
    pennation_angle_at_optimal, activation_time_constant, deactivation_time_constant, and
    (if present, else the reference's defaults) KshapeActive (0.5), Flen (1.8),
    max_contraction_velocity (10).  Elements inside <defaults> are ignored.
    Raises :class:`ParamsError` naming the file and muscle/field if missing or non-numeric.
    """
    osim_path = Path(osim_path)
    try:
        root = ET.parse(osim_path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ParamsError(f"{osim_path}: cannot read: {exc}") from None
    defaults = set()
    for d in root.iter("defaults"):
        defaults.update(id(e) for e in d.iter())
    found = {}
    for el in root.iter("Thelen2003Muscle"):
        if id(el) in defaults:
            continue
        found.setdefault(el.get("name"), el)
    required = {
        "Fmax": "max_isometric_force",
        "Lceopt": "optimal_fiber_length",
        "Lslack": "tendon_slack_length",
        "phi0": "pennation_angle_at_optimal",
        "Tact": "activation_time_constant",
        "Tdeact": "deactivation_time_constant",
    }
    optional = {
        "KshapeActive": ("KshapeActive", 0.5),
        "Flen": ("Flen", 1.8),
        "Vmax": ("max_contraction_velocity", 10.0),
    }
    vals = {k: [] for k in list(required) + list(optional)}
    for name in muscle_names:
        el = found.get(name)
        if el is None:
            raise ParamsError(f"{osim_path}: muscle {name!r}: no Thelen2003Muscle of that name")
        for key, tag in required.items():
            node = el.find(tag)
            try:
                vals[key].append(float(node.text))
            except (AttributeError, TypeError, ValueError):
                raise ParamsError(f"{osim_path}: muscle {name!r} field {tag!r}: missing or not a number") from None
        for key, (tag, default) in optional.items():
            node = el.find(tag)
            try:
                vals[key].append(float(node.text) if node is not None else default)
            except (TypeError, ValueError):
                raise ParamsError(f"{osim_path}: muscle {name!r} field {tag!r}: not a number") from None
    return MuscleParams.from_arrays(tuple(muscle_names), **vals)


# ---------------------------------------------------------------------------------------
# Hill model
# ---------------------------------------------------------------------------------------


def activation_lambda(a):
    """λ(a) = 0.5025 + 0.5341·a (activation-dependent Vmax factor, Nitschke et al. 2020)."""
    return LAMBDA0 + LAMBDA1 * np.asarray(a, dtype=float)


@dataclass(frozen=True)
class HillResult:
    """Output of :func:`hill_residuals`; every array is (n, nmus).

    f_con [Fmax units], f_act [1/s]; F_see [N]; P_CE [W] (positive when shortening).
    Partial derivatives (None when jac=False):
    dfcon_ds, dfcon_dsdot, dfcon_da, dfcon_dL [1/m];
    dfact_da, dfact_dadot, dfact_du;  dFsee_ds [N], dFsee_dL [N/m].
    (f_con does not depend on adot/u; f_act does not depend on s/sdot/L.)
    """

    f_con: np.ndarray
    f_act: np.ndarray
    F_see: np.ndarray
    P_CE: np.ndarray
    dfcon_ds: np.ndarray | None = None
    dfcon_dsdot: np.ndarray | None = None
    dfcon_da: np.ndarray | None = None
    dfcon_dL: np.ndarray | None = None
    dfact_da: np.ndarray | None = None
    dfact_dadot: np.ndarray | None = None
    dfact_du: np.ndarray | None = None
    dFsee_ds: np.ndarray | None = None
    dFsee_dL: np.ndarray | None = None


def hill_residuals(s, sdot, a, adot, u, L, params: MuscleParams, jac: bool = True) -> HillResult:
    """Contraction and activation residuals (Nitschke et al. 2020), elementwise.

    Inputs s, sdot, a, adot, u, L: arrays broadcastable to (n, nmus) — s, sdot in
    Lceopt and Lceopt/s, L (muscle–tendon length) in m.  Returns :class:`HillResult`.

      pennation: φ0 < 0.01 → Lce = s, cos φ = 1; else Lce = √(s² + sin²φ0), cos φ = s/Lce
      L̇ce = ṡ cos φ;  F1 = exp(−((Lce−1)/W)²);  λ = 0.5025 + 0.5341 a
      F2 = (λVmax + L̇ce)/(λVmax − L̇ce/A)        (L̇ce < 0)
         = (gmax L̇ce + λc3)/(L̇ce + λc3)         (L̇ce ≥ 0)
      F3 = (Lceopt/Fmax)(Lce−1) + kPEE max(Lce−1, 0)²
      e  = L − s Lceopt − Lslack [m];  F4 = e/Fmax + kSEE max(e, 0)²;  F5 = 0.001 ṡ
      f_con = F4 − (a F1 F2 + F3) cos φ − F5
      f_act = ȧ − (u/Tact + (1−u)/Tdeact)(u − a)
      F_see = Fmax F4;  P_CE = −Fmax a F1 F2 L̇ce Lceopt
    """
    p = params
    s, sdot, a, adot, u, L = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (s, sdot, a, adot, u, L)))

    # pennation
    b2 = p.b**2
    Lp = np.sqrt(s * s + b2)
    pen = p.pennated
    Lce = np.where(pen, Lp, s)
    with np.errstate(divide="ignore", invalid="ignore"):
        cosphi = np.where(pen, s / Lp, 1.0)
        dcos_ds = np.where(pen, b2 / Lp**3, 0.0)
    dLce_ds = cosphi  # d√(s²+b²)/ds = s/Lce = cos φ (and 1 when not pennated)
    v = sdot * cosphi

    # force-length
    x = (Lce - 1.0) / p.W
    F1 = np.exp(-x * x)
    dF1_dLce = -2.0 * x / p.W * F1

    # force-velocity
    lam = LAMBDA0 + LAMBDA1 * a
    Vl = lam * p.Vmax
    c = lam * p.c3
    conc = v < 0.0
    den_c = Vl - v / p.A
    den_e = v + c
    with np.errstate(divide="ignore", invalid="ignore"):
        F2 = np.where(conc, (Vl + v) / den_c, (p.gmax * v + c) / den_e)
        dF2_dv = np.where(conc, Vl * (1.0 + 1.0 / p.A) / den_c**2, c * (p.gmax - 1.0) / den_e**2)
        dF2_da = np.where(
            conc,
            -v * (1.0 + 1.0 / p.A) / den_c**2 * (LAMBDA1 * p.Vmax),
            v * (1.0 - p.gmax) / den_e**2 * (LAMBDA1 * p.c3),
        )

    # PEE
    d = Lce - p.PEEslack
    dpos = np.maximum(d, 0.0)
    F3 = p.k1PEE * d + p.kPEE * dpos**2
    dF3_dLce = p.k1PEE + 2.0 * p.kPEE * dpos

    # SEE
    e = L - s * p.Lceopt - p.Lslack
    epos = np.maximum(e, 0.0)
    F4 = e / p.Fmax + p.kSEE * epos**2
    dF4_de = 1.0 / p.Fmax + 2.0 * p.kSEE * epos

    F5 = CE_DAMPING * sdot

    act = a * F1 * F2
    f_con = F4 - (act + F3) * cosphi - F5
    rate = u / p.Tact + (1.0 - u) / p.Tdeact
    f_act = adot - rate * (u - a)
    F_see = p.Fmax * F4
    P_CE = -p.Fmax * act * v * p.Lceopt

    if not jac:
        return HillResult(f_con=f_con, f_act=f_act, F_see=F_see, P_CE=P_CE)

    dF4_ds = -p.Lceopt * dF4_de
    dact_ds = a * (dF1_dLce * dLce_ds * F2 + F1 * dF2_dv * sdot * dcos_ds)
    dfcon_ds = dF4_ds - (dact_ds + dF3_dLce * dLce_ds) * cosphi - (act + F3) * dcos_ds
    dfcon_dsdot = -a * F1 * dF2_dv * cosphi * cosphi - CE_DAMPING
    dfcon_da = -(F1 * F2 + a * F1 * dF2_da) * cosphi
    dfcon_dL = dF4_de
    dfact_da = rate
    dfact_dadot = np.ones_like(adot)
    dfact_du = -(1.0 / p.Tact - 1.0 / p.Tdeact) * (u - a) - rate
    return HillResult(
        f_con=f_con,
        f_act=f_act,
        F_see=F_see,
        P_CE=P_CE,
        dfcon_ds=dfcon_ds,
        dfcon_dsdot=dfcon_dsdot,
        dfcon_da=dfcon_da,
        dfcon_dL=dfcon_dL,
        dfact_da=dfact_da,
        dfact_dadot=dfact_dadot,
        dfact_du=dfact_du,
        dFsee_ds=p.Fmax * dF4_ds,
        dFsee_dL=p.Fmax * dF4_de,
    )


# ---------------------------------------------------------------------------------------
# Generalised forces
# ---------------------------------------------------------------------------------------


def _incidence(idx: np.ndarray, ncols: int) -> np.ndarray:
    S = np.zeros((idx.shape[0], ncols))
    S[np.arange(idx.shape[0]), idx] = 1.0
    return S


def muscle_generalized_forces(F_see, dLdq, pairs, ndof: int) -> np.ndarray:
    """τ_j = Σ_m −(∂L_m/∂q_j)·F_SEE,m  →  (n, ndof) [N·m or N].

    F_see (n, nmus) [N]; dLdq (n, npairs) on ``pairs`` (npairs, 2) = (muscle, dof).
    """
    F_see = np.atleast_2d(F_see)
    pairs = np.asarray(pairs, dtype=np.intp)
    contrib = -np.asarray(dLdq) * F_see[:, pairs[:, 0]]
    return contrib @ _incidence(pairs[:, 1], ndof)


@dataclass(frozen=True, eq=False)
class MomentJacobianPattern:
    """Fixed sparsity patterns of ∂τ/∂s and ∂τ/∂q (build once with
    :func:`moment_jacobian_pattern`).

    ds_rows, ds_cols : (npairs,)  rows = dof, cols = muscle   (= pairs[:,1], pairs[:,0])
    dq_rows, dq_cols : (nnzq,)    rows = dof j, cols = dof k; unique (j, k) with some
                                  muscle having nonzero exponents for both j and k
                                  (sorted row-major)
    """

    ndof: int
    nmus: int
    ds_rows: np.ndarray
    ds_cols: np.ndarray
    dq_rows: np.ndarray
    dq_cols: np.ndarray
    # product entries (muscle, pair_j, pair_k, triple or -1) mapped onto the dq pattern
    _e_mus: np.ndarray = field(default=None, repr=False)
    _e_pj: np.ndarray = field(default=None, repr=False)
    _e_pk: np.ndarray = field(default=None, repr=False)
    _e_tri: np.ndarray = field(default=None, repr=False)
    _e_pos: np.ndarray = field(default=None, repr=False)
    _e_sum: np.ndarray = field(default=None, repr=False)  # (nentries, nnzq) incidence


def moment_jacobian_pattern(pairs, triples, ndof: int, nmus: int | None = None) -> MomentJacobianPattern:
    """Declare the patterns for :func:`muscle_moment_jacobian` (construction time)."""
    pairs = np.asarray(pairs, dtype=np.intp).reshape(-1, 2)
    triples = np.asarray(triples, dtype=np.intp).reshape(-1, 3)
    if nmus is None:
        nmus = int(pairs[:, 0].max()) + 1 if pairs.size else 0
    tri_index = {tuple(t): i for i, t in enumerate(triples.tolist())}
    by_mus: dict[int, list[int]] = {}
    for ip, (m, _j) in enumerate(pairs.tolist()):
        by_mus.setdefault(m, []).append(ip)
    e_mus, e_pj, e_pk, e_tri, keys = [], [], [], [], []
    for m, plist in by_mus.items():
        for pj in plist:
            for pk in plist:
                j, k = int(pairs[pj, 1]), int(pairs[pk, 1])
                e_mus.append(m)
                e_pj.append(pj)
                e_pk.append(pk)
                e_tri.append(tri_index.get((m, j, k), -1))
                keys.append(j * ndof + k)
    for t in tri_index:
        if t[:2] not in {(int(pairs[p, 0]), int(pairs[p, 1])) for p in by_mus.get(t[0], [])}:
            raise ValueError(f"triple {t} has no matching pair")
    keys = np.array(keys, dtype=np.intp)
    ukeys, pos = np.unique(keys, return_inverse=True)
    i = lambda x: np.array(x, dtype=np.intp)  # noqa: E731
    return MomentJacobianPattern(
        ndof=ndof,
        nmus=nmus,
        ds_rows=pairs[:, 1].copy(),
        ds_cols=pairs[:, 0].copy(),
        dq_rows=ukeys // ndof,
        dq_cols=ukeys % ndof,
        _e_mus=i(e_mus),
        _e_pj=i(e_pj),
        _e_pk=i(e_pk),
        _e_tri=i(e_tri),
        _e_pos=pos,
        _e_sum=_incidence(pos, ukeys.shape[0]),
    )


def muscle_moment_jacobian(F_see, dFsee_ds, dFsee_dL, dLdq, d2Ldq2, pattern: MomentJacobianPattern):
    """Jacobian values of τ = muscle_generalized_forces(F_see(s, L(q)), dLdq(q), ...).

    Inputs (n, nmus): F_see, dFsee_ds, dFsee_dL (from :func:`hill_residuals`);
    dLdq (n, npairs), d2Ldq2 (n, ntriples) from :meth:`MusclePaths.evaluate`.

    Returns (ds_vals, dq_vals):
      ds_vals (n, npairs): ∂τ_j/∂s_m = −(∂L_m/∂q_j)·∂F_SEE,m/∂s at
                           (pattern.ds_rows, pattern.ds_cols) = (dof, muscle)
      dq_vals (n, nnzq):   ∂τ_j/∂q_k = Σ_m [ −∂²L_m/∂q_j∂q_k·F_SEE,m
                                           − ∂L_m/∂q_j·∂F_SEE,m/∂L·∂L_m/∂q_k ]
                           at (pattern.dq_rows, pattern.dq_cols) = (dof j, dof k)
    (Dependence of τ on s is only through F_SEE; on q through L and the moment arms.)
    """
    pt = pattern
    F_see, dFsee_ds, dFsee_dL = (np.atleast_2d(x) for x in (F_see, dFsee_ds, dFsee_dL))
    dLdq = np.atleast_2d(dLdq)
    ds_vals = -dLdq * dFsee_ds[:, pt.ds_cols]
    vals = -dLdq[:, pt._e_pj] * dFsee_dL[:, pt._e_mus] * dLdq[:, pt._e_pk]
    has_t = pt._e_tri >= 0
    if np.any(has_t):
        d2 = np.atleast_2d(d2Ldq2)
        vals[:, has_t] -= d2[:, pt._e_tri[has_t]] * F_see[:, pt._e_mus[has_t]]
    dq_vals = vals @ pt._e_sum
    return ds_vals, dq_vals
