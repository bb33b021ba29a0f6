"""Passive joint moments and air drag for the runMaD model (Nitschke et al. 2020)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np

__all__ = [
    "PASSIVE_RANGES_DEG",
    "PASSIVE_Q0",
    "passive_parameters",
    "PassiveResult",
    "passive_moments",
    "air_drag",
    "DRAG_COEFFICIENT",
]

DRAG_COEFFICIENT = 0.2128  # c_d [N/(m/s)²]
DRAG_EPS2 = 1e-6  # s = √(|v_rel|² + 1e-6)

#: "passive" ranges [qlo, qhi] in degrees per DOF name (Nitschke et al. 2020); _l same as _r
_BASE_RANGES = {
    "hip_flexion": (-28, 78),
    "hip_adduction": (-13, 13),
    "hip_rotation": (-3, 18),
    "knee_angle": (-118, 8),
    "ankle_angle": (-38, 38),
    "subtalar_angle": (-13, 13),
    "mtp_angle": (-8, 48),
    "arm_flex": (-88, 88),
    "arm_rot": (-88, 88),
    "arm_add": (-118, 88),
    "elbow_flex": (2, 148),
    "pro_sup": (2, 148),
}
PASSIVE_RANGES_DEG = {f"{k}_{side}": v for k, v in _BASE_RANGES.items() for side in "rl"}
PASSIVE_RANGES_DEG.update({"lumbar_extension": (-38, 3), "lumbar_bending": (-8, 8), "lumbar_rotation": (-18, 18)})
#: neutral angles q0 (OpenSim default_value); 0 for all others
PASSIVE_Q0 = {"elbow_flex_r": 0.1, "elbow_flex_l": 0.1, "pro_sup_r": 1.5708, "pro_sup_l": 1.5708}


def passive_parameters(dof_names: Sequence[str]):
    """(q0, qlo, qhi) arrays in rad for the given DOF names (Nitschke et al. 2020)."""
    missing = [d for d in dof_names if d not in PASSIVE_RANGES_DEG]
    if missing:
        raise KeyError(f"no passive range for DOF(s) {missing}")
    q0 = np.array([PASSIVE_Q0.get(d, 0.0) for d in dof_names])
    qlo = np.array([math.radians(PASSIVE_RANGES_DEG[d][0]) for d in dof_names])
    qhi = np.array([math.radians(PASSIVE_RANGES_DEG[d][1]) for d in dof_names])
    return q0, qlo, qhi


@dataclass(frozen=True)
class PassiveResult:
    """tau (n, nsel) [N·m]; dtau_dq, dtau_dqdot (n, nsel): the (diagonal) partials
    ∂τ_i/∂q_i and ∂τ_i/∂q̇_i (None when jac=False)."""

    tau: np.ndarray
    dtau_dq: np.ndarray | None = None
    dtau_dqdot: np.ndarray | None = None


def passive_moments(q, qdot, q0, qlo, qhi, K1=1.0, K2=5000.0, B=1.0, jac: bool = True) -> PassiveResult:
    """τ = −K1(q − q0) − B q̇ + K2 min(q − qlo, 0)² − K2 max(q − qhi, 0)²  (Nitschke et al. 2020).

    q, qdot : (n, nsel) for the selected DOFs; q0, qlo, qhi : (nsel,) rad (or arrays
    broadcastable to (n, nsel)); K1 [N·m/rad], K2 [N·m/rad²], B [N·m·s/rad] scalars or (nsel,).
    """
    q = np.asarray(q, dtype=float)
    qdot = np.asarray(qdot, dtype=float)
    lo = np.minimum(q - qlo, 0.0)
    hi = np.maximum(q - qhi, 0.0)
    tau = -K1 * (q - q0) - B * qdot + K2 * lo**2 - K2 * hi**2
    if not jac:
        return PassiveResult(tau=tau)
    dq = -K1 + 2.0 * K2 * lo - 2.0 * K2 * hi
    dqd = np.broadcast_to(-np.asarray(B, dtype=float), tau.shape).copy()
    return PassiveResult(tau=tau, dtau_dq=dq * np.ones_like(tau), dtau_dqdot=dqd)


def air_drag(v_com, cd=DRAG_COEFFICIENT, wind=0.0):
    """Air drag on the pelvis COM (Nitschke et al. 2020).

    v_com (n, 3) [m/s] → (force (n, 3) [N], dF/dv (n, 3, 3)):
      v_rel = v − wind·X̂,  s = √(|v_rel|² + 1e-6),  F = −cd·s·v_rel,
      ∂F/∂v = −cd (s I + v_rel v_relᵀ / s).
    """
    v = np.atleast_2d(np.asarray(v_com, dtype=float))
    vrel = v.copy()
    vrel[:, 0] -= wind
    s = np.sqrt(np.sum(vrel * vrel, axis=1) + DRAG_EPS2)
    F = -cd * s[:, None] * vrel
    dF = -cd * (s[:, None, None] * np.eye(3) + vrel[:, :, None] * vrel[:, None, :] / s[:, None, None])
    return F, dF
