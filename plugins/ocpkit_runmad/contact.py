"""Ground-contact numerics for the runMaD model (Nitschke et al. 2020).

Each contact point k has 6 states (Fx, Fy, Fz in BW; xc, yc, zc in m) and 6 algebraic
residuals.  Everything is vectorised over nodes n and points k.

Shapes: F, r, rdot, O : (n, k, 3); R : (n, k, 3, 3) with columns = segment axes in
ground (p_global = O + R p_local); p_local : (k, 3).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = [
    "CONTACT_STIFFNESS",
    "CONTACT_DAMPING",
    "CONTACT_EPS",
    "FRICTION_VEPS",
    "FRICTION_MU",
    "ContactResult",
    "contact_residuals",
    "normal_force",
    "WrenchResult",
    "foot_wrench",
    "grf_outputs",
    "RIGHT_POINTS",
    "LEFT_POINTS",
]

CONTACT_STIFFNESS = 100.0  # k [BW/m]; the residual uses k/2 = 50
CONTACT_DAMPING = 0.75  # c [s/m]
CONTACT_EPS = 1e-3  # smoothing ε [m]
FRICTION_VEPS = 0.01  # velocity smoothing v_ε [m/s]
FRICTION_MU = 1.0  # friction coefficient

#: default point order (docs/runmad.md): 8 right-foot points (calcn_r, toes_r), then 8 left
RIGHT_POINTS = tuple(range(0, 8))
LEFT_POINTS = tuple(range(8, 16))


#: (row, component) of the structural non-zeros of the force rows w.r.t. F and ṙ
FORCE_ENTRIES_F = ((3, 1), (4, 0), (4, 1), (5, 2), (5, 1))
FORCE_ENTRIES_RDOT = ((3, 1), (4, 0), (5, 2))


def normal_force(y, ydot, k=CONTACT_STIFFNESS, c=CONTACT_DAMPING, eps=CONTACT_EPS):
    """Fy [BW] that zeroes the normal-force residual: k/2 (√(y²+ε²) − y)(1 − c ẏ)."""
    y = np.asarray(y, dtype=float)
    return 0.5 * k * (np.sqrt(y * y + eps * eps) - y) * (1.0 - c * np.asarray(ydot))


@dataclass(frozen=True)
class ContactResult:
    """Output of :func:`contact_residuals`.

    res  : (n, k, 6)   rows [Rᵀ(r−O) − p (3), normal, friction x, friction z]
    dF   : (n, k, 6, 3)  ∂res/∂F     (columns Fx, Fy, Fz)
    dr   : (n, k, 6, 3)  ∂res/∂r     (columns xc, yc, zc)
    drdot: (n, k, 6, 3)  ∂res/∂ṙ
    dO   : (n, k, 6, 3)  ∂res/∂O     (segment origin)
    dR   : (n, k, 3, 3, 3)  ∂res_i/∂R[j, l] for the 3 position rows i (the force rows do
           not depend on R); index order [n, k, i, j, l]
    Derivative fields are None when jac=False.
    """

    res: np.ndarray
    dF: np.ndarray | None = None
    dr: np.ndarray | None = None
    drdot: np.ndarray | None = None
    dO: np.ndarray | None = None
    dR: np.ndarray | None = None
    compact: tuple | None = None


def contact_residuals(
    F,
    r,
    rdot,
    O,
    R,
    p_local,
    jac: bool = True,
    *,
    k=CONTACT_STIFFNESS,
    c=CONTACT_DAMPING,
    eps=CONTACT_EPS,
    veps=FRICTION_VEPS,
    mu=FRICTION_MU,
    compact: bool = False,
) -> ContactResult:
    """Contact residuals (Nitschke et al. 2020) for all nodes and points.

      res[0:3] = Rᵀ (r − O) − p
      res[3]   = Fy + (k/2)(yc − √(yc² + ε²))(1 − c ẏc)
      res[4]   = Fx + μ Fy ẋc / √(ẋc² + v_ε²)
      res[5]   = Fz + μ Fy żc / √(żc² + v_ε²)

    with k = 100 BW/m, c = 0.75 s/m, ε = 1e-3 m, v_ε = 0.01 m/s, μ = 1.

    With ``compact=True`` the derivatives are returned as ``ContactResult.compact = (sF, sr,
    srd, d)``: the structural non-zeros of the force rows w.r.t. F (n, k, 5) in the order of
    :data:`FORCE_ENTRIES_F`, ∂res[3]/∂yc (n, k), w.r.t. ṙ (n, k, 3) in the order of
    :data:`FORCE_ENTRIES_RDOT`, and d = r − O (n, k, 3); the position rows' partials are
    Rᵀ (w.r.t. r), −Rᵀ (w.r.t. O) and d (w.r.t. R).
    """
    F, r, rdot, O = (np.asarray(x, dtype=float) for x in (F, r, rdot, O))
    R = np.asarray(R, dtype=float)
    p_local = np.asarray(p_local, dtype=float)
    d = r - O
    n, kk = d.shape[:2]
    res = np.empty((n, kk, 6))
    res[..., 0:3] = np.einsum("nkji,nkj->nki", R, d) - p_local
    y, yd = r[..., 1], rdot[..., 1]
    sq = np.sqrt(y * y + eps * eps)
    damp = 1.0 - c * yd
    half_k = 0.5 * k
    res[..., 3] = F[..., 1] + half_k * (y - sq) * damp
    sx = np.sqrt(rdot[..., 0] ** 2 + veps**2)
    sz = np.sqrt(rdot[..., 2] ** 2 + veps**2)
    res[..., 4] = F[..., 0] + mu * F[..., 1] * rdot[..., 0] / sx
    res[..., 5] = F[..., 2] + mu * F[..., 1] * rdot[..., 2] / sz
    if not jac:
        return ContactResult(res=res)
    # the structurally non-zero partials of the force rows, computed once
    sF = np.stack(
        [np.ones_like(y), np.ones_like(y), mu * rdot[..., 0] / sx, np.ones_like(y), mu * rdot[..., 2] / sz], axis=-1
    )  # FORCE_ENTRIES_F
    sr = half_k * (1.0 - y / sq) * damp  # (3, y)
    srd = np.stack(
        [-half_k * c * (y - sq), mu * F[..., 1] * veps**2 / sx**3, mu * F[..., 1] * veps**2 / sz**3], axis=-1
    )  # FORCE_ENTRIES_RDOT
    if compact:
        return ContactResult(res=res, compact=(sF, sr, srd, d))
    RT = np.swapaxes(R, -1, -2)
    dF = np.zeros((n, kk, 6, 3))
    for e, (i, j) in enumerate(FORCE_ENTRIES_F):
        dF[..., i, j] = sF[..., e]
    dr = np.zeros((n, kk, 6, 3))
    dr[..., 0:3, :] = RT
    dr[..., 3, 1] = sr
    drdot = np.zeros((n, kk, 6, 3))
    for e, (i, j) in enumerate(FORCE_ENTRIES_RDOT):
        drdot[..., i, j] = srd[..., e]
    dO = np.zeros((n, kk, 6, 3))
    dO[..., 0:3, :] = -RT
    # res_i = Σ_j R[j,i] d_j  →  ∂res_i/∂R[j,l] = δ_il d_j
    dR = np.einsum("il,nkj->nkijl", np.eye(3), d)
    return ContactResult(res=res, dF=dF, dr=dr, drdot=drdot, dO=dO, dR=dR)


def _skew(v):
    """(…, 3) → (…, 3, 3) with skew(a) b = a × b."""
    S = np.zeros(v.shape + (3,))
    S[..., 0, 1] = -v[..., 2]
    S[..., 0, 2] = v[..., 1]
    S[..., 1, 0] = v[..., 2]
    S[..., 1, 2] = -v[..., 0]
    S[..., 2, 0] = -v[..., 1]
    S[..., 2, 1] = v[..., 0]
    return S


@dataclass(frozen=True)
class WrenchResult:
    """Output of :func:`foot_wrench` / :func:`grf_outputs`.

    value : (n, ngroups, 6)  [ΣF (3), Σ r×F about the global origin (3)]
            (grf_outputs: (n, 12) = value reshaped, group-major)
    dF    : (n, k, 6, 3)  ∂value[:, group[k], :]/∂F_k   (rows: the 6 wrench components)
    dr    : (n, k, 6, 3)  ∂value[:, group[k], :]/∂r_k
    group : (k,) int      group (foot) index of each point; −1 = point in no group
            (its dF/dr rows are zero).  For grf_outputs the output row of wrench row c
            of point k is 6·group[k] + c.
    """

    value: np.ndarray
    dF: np.ndarray | None
    dr: np.ndarray | None
    group: np.ndarray


def _group_index(groups, k):
    g = np.full(k, -1, dtype=np.intp)
    for gi, members in enumerate(groups):
        members = np.asarray(members, dtype=np.intp)
        if np.any(g[members] >= 0):
            raise ValueError("a contact point belongs to more than one group")
        g[members] = gi
    return g


def foot_wrench(F, r, groups: Sequence[Sequence[int]], jac: bool = True) -> WrenchResult:
    """Per-group force sum and moment Σ r×F about the global origin.

    F, r : (n, k, 3); groups : sequence of ngroups index lists into the k points.
    Returns :class:`WrenchResult` with value (n, ngroups, 6).
    """
    F = np.asarray(F, dtype=float)
    r = np.asarray(r, dtype=float)
    k = F.shape[1]
    g = _group_index(groups, k)
    G = np.zeros((k, len(groups)))
    inc = g >= 0
    G[np.flatnonzero(inc), g[inc]] = 1.0
    per_point = np.concatenate([F, np.cross(r, F)], axis=-1)  # (n, k, 6)
    value = np.einsum("nkc,kg->ngc", per_point, G)
    if not jac:
        return WrenchResult(value=value, dF=None, dr=None, group=g)
    n = F.shape[0]
    mask = inc.astype(float)[None, :, None, None]
    dF = np.zeros((n, k, 6, 3))
    dF[..., 0:3, :] = np.eye(3)
    dF[..., 3:6, :] = _skew(r)  # ∂(r×F)/∂F = [r]×
    dr = np.zeros((n, k, 6, 3))
    dr[..., 3:6, :] = -_skew(F)  # ∂(r×F)/∂r = −[F]×
    return WrenchResult(value=value, dF=dF * mask, dr=dr * mask, group=g)


def grf_outputs(
    F, r, right: Sequence[int] = RIGHT_POINTS, left: Sequence[int] = LEFT_POINTS, jac: bool = True
) -> WrenchResult:
    """12 GRF outputs per node (Nitschke et al. 2020): right Fx, Fy, Fz, Mx, My, Mz, then left.

    Forces in BW (contact-force states are in BW), moments about the global origin in
    BW·m.  ``right``/``left`` are the point indices of each foot (default spec order:
    calcn_r+toes_r = 0..7, calcn_l+toes_l = 8..15).  value: (n, 12); derivatives as in
    :class:`WrenchResult` (output row = 6·group[k] + c, group 0 = right, 1 = left).
    """
    w = foot_wrench(F, r, (right, left), jac=jac)
    return WrenchResult(value=w.value.reshape(w.value.shape[0], 12), dF=w.dF, dr=w.dr, group=w.group)
