"""Periodicity constraints between the first and the last node: x_N = R·x_0 + t.

:class:`AffinePeriodicity` covers the paper's two cases:

* straight running: R = I, t = T·(v_x·e_fwd + v_z·e_side) (speeds and duration are NLP
  parameters) — use ``translate``;
* running on a circle: R rotates horizontal (X, Z) pairs about the vertical axis through the
  global origin by θ and the heading coordinate advances by θ, where θ is either fixed
  (``angle``) or follows from the chord, θ = 2·arcsin(‖v‖·T / (2r)) (``radius`` and ``speed``).
"""
from __future__ import annotations

import fnmatch
from typing import Sequence

import numpy as np

from ocpkit.errors import TaskError
from ocpkit.problem import Constraint, Problem
from ocpkit.sparse import Pattern


class AffinePeriodicity(Constraint):
    """x_N − R(θ)·x_0 − t = 0 for all states, and u_N − u_0 = 0 for all controls.

    Parameters
    ----------
    rotate_pairs : list of [str, str]
        State pairs (X-component, Z-component) rotated by R(θ) = [[cos θ, sin θ], [−sin θ, cos θ]]
        (rotation by +θ about +Y: a left turn for X forward, Z right).
    heading : list of str
        States advanced by +θ (e.g. ``pelvis_rotation``).
    angle : float
        Fixed θ in rad (used when ``radius`` is not given).
    radius : float, optional
        Circle radius r (m); θ = 2·arcsin(‖v‖·T/(2r)) with v the ``speed`` parameters.
    speed : list of str
        Names of the speed parameters (m/s).
    translate : dict str → list of str
        Parameter name → states advanced by ``T × parameter`` (straight periodicity).
    controls : bool
        Also require u_N = u_0.
    """

    name = "periodicity"
    check_example = {"nodes": 4, "duration": 1.5, "parameters": {"speed_x": 1.2, "speed_z": 0.5},
                     "options": {"rotate_pairs": [["theta", "omega"]], "radius": 3.0, "speed": ["speed_x", "speed_z"]}}

    def __init__(self, rotate_pairs: Sequence[Sequence[str]] = (), heading: Sequence[str] = (),
                 angle: float = 0.0, radius: float | None = None, speed: Sequence[str] = (),
                 translate: dict | None = None, controls: bool = True, name: str | None = None):
        self.rotate_pairs = [tuple(p) for p in rotate_pairs]
        self.heading = list(heading)
        self.angle = float(angle)
        self.radius = None if radius is None else float(radius)
        if self.radius is not None and self.radius <= 0:
            raise TaskError(f"periodicity: radius must be > 0; got {radius}")
        self.speed = list(speed)
        self.translate = dict(translate or {})
        self.controls = bool(controls)
        if name:
            self.name = name

    def bind(self, problem: Problem) -> np.ndarray:
        m, lay = problem.model, problem.layout
        if lay.n_nodes < 2:
            raise TaskError(f"{self.name}: needs at least 2 nodes")
        self.nx, self.nu = m.nx, m.nu
        pos = {n: i for i, n in enumerate(m.state_names)}

        def idx(n):
            if n not in pos:
                raise TaskError(f"{self.name}: unknown state {n!r} in model {m.name}")
            return pos[n]

        def expand(names):  # fnmatch wildcards, e.g. "CP_*_x"
            out = []
            for n in names:
                hits = fnmatch.filter(m.state_names, n) if any(ch in n for ch in "*?[") else [n]
                if not hits:
                    raise TaskError(f"{self.name}: no state of model {m.name} matches {n!r}")
                out += hits
            return out

        pairs = []
        for a, b in self.rotate_pairs:
            ea, eb = expand([a]), expand([b])
            if len(ea) != len(eb):
                raise TaskError(f"{self.name}: rotate pair {a!r}/{b!r} matches {len(ea)} vs {len(eb)} states")
            pairs += list(zip(ea, eb))
        self._pairs = np.array([[idx(a), idx(b)] for a, b in pairs], dtype=int).reshape(-1, 2)
        self._head = np.array([idx(n) for n in expand(self.heading)], dtype=int)
        self._trans = [(k, np.array([idx(n) for n in expand(v)], dtype=int)) for k, v in self.translate.items()]
        pnames = ["duration"] + self.speed + [k for k in self.translate if k not in self.speed]
        self._pnames = list(dict.fromkeys(pnames))
        self._pcol = {p: i for i, p in enumerate(self._pnames)}
        if self.radius is not None and not self.speed:
            raise TaskError(f"{self.name}: radius given but no speed parameters")
        nu = self.nu if self.controls else 0
        self._nu = nu
        self.nl = 2 * self.nx + 2 * nu + len(self._pnames)
        self._build_pattern()
        cols = [lay.x[0], lay.u[0, :nu], lay.x[-1], lay.u[-1, :nu], [lay.param(p) for p in self._pnames]]
        return np.concatenate([np.asarray(c, int) for c in cols])[None, :]

    # local columns
    def _cx0(self, j): return j
    def _cu0(self, j): return self.nx + j
    def _cxN(self, j): return self.nx + self._nu + j
    def _cuN(self, j): return 2 * self.nx + self._nu + j
    def _cp(self, p): return 2 * self.nx + 2 * self._nu + self._pcol[p]

    def _theta_params(self):
        return ["duration"] + self.speed if self.radius is not None else []

    def _build_pattern(self):
        nx = self.nx
        rows, cols = [], []
        for j in range(nx):
            rows += [j, j]; cols += [self._cxN(j), self._cx0(j)]
        for a, b in self._pairs:
            rows += [a, b]; cols += [self._cx0(b), self._cx0(a)]
            for p in self._theta_params():
                rows += [a, b]; cols += [self._cp(p), self._cp(p)]
        for h in self._head:
            for p in self._theta_params():
                rows.append(h); cols.append(self._cp(p))
        for k, js in self._trans:
            for j in js:
                rows += [j, j]; cols += [self._cp("duration"), self._cp(k)]
        for j in range(self._nu):
            rows += [nx + j, nx + j]; cols += [self._cuN(j), self._cu0(j)]
        keys = np.unique(np.array(rows) * self.nl + np.array(cols))
        self._keys = keys
        self._pattern = Pattern(keys // self.nl, keys % self.nl, (nx + self._nu, self.nl))

    def n_rows(self) -> int:
        return self.nx + self._nu

    def local_pattern(self) -> Pattern:
        return self._pattern

    def theta(self, T: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Turning angle per binding and its gradient w.r.t. ``[T, v…]``.

        Parameters
        ----------
        T : ndarray, shape (n,)
            Durations (s).
        v : ndarray, shape (n, n_speed)
            Speed parameters (m/s).

        Returns
        -------
        theta : ndarray, shape (n,)
        dtheta : ndarray, shape (n, 1 + n_speed)
        """
        n = T.shape[0]
        if self.radius is None:
            return np.full(n, self.angle), np.zeros((n, 1 + len(self.speed)))
        s = np.linalg.norm(v, axis=1)
        arg = s * T / (2 * self.radius)
        if np.any(arg >= 1):
            k = int(np.argmax(arg))
            raise TaskError(f"{self.name}: chord ‖v‖·T = {s[k] * T[k]:.3f} m exceeds the diameter 2r = {2 * self.radius} m")
        th = 2 * np.arcsin(arg)
        dth_darg = 2 / np.sqrt(1 - arg ** 2)
        dT = dth_darg * s / (2 * self.radius)
        unit = np.divide(v, s[:, None], out=np.zeros_like(v), where=s[:, None] > 0)
        dv = (dth_darg * T / (2 * self.radius))[:, None] * unit
        return th, np.column_stack([dT, dv])

    def _at(self, r, c) -> np.ndarray:
        """Positions in the local pattern of the entries (r, c)."""
        return np.searchsorted(self._keys, np.asarray(r) * self.nl + np.asarray(c))

    def evaluate(self, V: np.ndarray, jac: bool):
        nx, nu = self.nx, self._nu
        n = V.shape[0]
        x0, u0 = V[:, :nx], V[:, nx:nx + nu]
        xN, uN = V[:, nx + nu:2 * nx + nu], V[:, 2 * nx + nu:2 * nx + 2 * nu]
        P = {p: V[:, self._cp(p)] for p in self._pnames}
        T = P["duration"]
        v = np.column_stack([P[p] for p in self.speed]) if self.speed else np.zeros((n, 0))
        th, dth = self.theta(T, v)
        c, s = np.cos(th)[:, None], np.sin(th)[:, None]
        rx = xN - x0
        D = np.zeros((n, self._pattern.nnz))
        j = np.arange(nx)
        D[:, self._at(j, self._cxN(j))] = 1.0
        D[:, self._at(j, self._cx0(j))] = -1.0
        tp = self._theta_params()
        if self._pairs.size:
            a, b = self._pairs[:, 0], self._pairs[:, 1]
            rx[:, a] = xN[:, a] - (c * x0[:, a] + s * x0[:, b])
            rx[:, b] = xN[:, b] - (-s * x0[:, a] + c * x0[:, b])
            D[:, self._at(a, self._cx0(a))] = -c
            D[:, self._at(a, self._cx0(b))] = -s
            D[:, self._at(b, self._cx0(a))] = s
            D[:, self._at(b, self._cx0(b))] = -c
            da = -(-s * x0[:, a] + c * x0[:, b])   # ∂rx_a/∂θ
            db = -(-c * x0[:, a] - s * x0[:, b])   # ∂rx_b/∂θ
            for k, p in enumerate(tp):
                D[:, self._at(a, self._cp(p))] += da * dth[:, k:k + 1]
                D[:, self._at(b, self._cp(p))] += db * dth[:, k:k + 1]
        if self._head.size:
            rx[:, self._head] -= th[:, None]
            for k, p in enumerate(tp):
                D[:, self._at(self._head, self._cp(p))] -= dth[:, k:k + 1]
        for k, js in self._trans:          # one entry per translation parameter (≤ 2)
            rx[:, js] -= (T * P[k])[:, None]
            D[:, self._at(js, self._cp("duration"))] = -P[k][:, None]
            D[:, self._at(js, self._cp(k))] = -T[:, None]
        ru = uN - u0
        ju = np.arange(nu)
        D[:, self._at(nx + ju, self._cuN(ju))] = 1.0
        D[:, self._at(nx + ju, self._cu0(ju))] = -1.0
        r = np.hstack([rx, ru])
        if not jac:
            return r, None
        return r, D


class TranslationPeriodicity(AffinePeriodicity):
    """Straight periodicity: x_N = x_0 + T·(Σ_p v_p e_p), u_N = u_0 (``translate`` only)."""

    check_example = {"nodes": 4, "duration": 1.5, "parameters": {"speed_x": 1.2},
                     "options": {"translate": {"speed_x": ["theta"]}}}

    def __init__(self, translate: dict, controls: bool = True, name: str | None = None):
        super().__init__(translate=translate, controls=controls, name=name)
