"""Generic objective terms, vectorised over nodes.

Node selection (option ``nodes``): ``"all"`` (every node), ``"intervals"`` (nodes 0 … N−1, i.e.
without the last node of a periodic cycle — the paper's convention for effort and tracking), or
a list of node indices.  Terms average over the selected nodes.

With a transcription that has points between the mesh nodes (``hermite-simpson``, ``radau3``),
``"all"`` and ``"intervals"`` both mean the time average over the whole duration: the terms are
evaluated at every point and weighted with the scheme's quadrature (``Layout.weights``, Σ = 1;
Simpson's or Radau's), the tracked data placed at the points' times.  A list of node indices
always selects those mesh nodes.
"""
from __future__ import annotations

import fnmatch
from typing import Sequence

import numpy as np

from ocpkit.errors import TaskError
from ocpkit.problem import Objective, Problem


def select_nodes(spec, n_nodes: int) -> np.ndarray:
    """Resolve a node selection to indices."""
    if spec == "all":
        return np.arange(n_nodes)
    if spec == "intervals":
        return np.arange(max(n_nodes - 1, 1))
    idx = np.asarray(spec, dtype=int)
    if idx.size == 0 or idx.min() < -n_nodes or idx.max() >= n_nodes:
        raise TaskError(f"nodes {spec!r} outside 0…{n_nodes - 1}")
    return idx % n_nodes


def select_points(spec, layout) -> tuple[np.ndarray, np.ndarray] | None:
    """Points and quadrature weights ``(rows of layout.xp, weights (Σ = 1))`` for a node selection
    on a layout with interior points and ``spec`` ``"all"``/``"intervals"``; else None (use nodes)."""
    if not getattr(layout, "interior", False) or not isinstance(spec, str):
        return None
    return np.arange(layout.n_points), np.asarray(layout.weights, float)


def select_names(spec, all_names: Sequence[str], what: str, model: str) -> list[str]:
    """Resolve names or fnmatch patterns (``"u_*"``) against ``all_names``; ``"all"``/None = all.

    Raises TaskError naming the model for an unknown name or a pattern that matches nothing.
    """
    if spec in (None, "all"):
        return list(all_names)
    if isinstance(spec, str):
        spec = [spec]
    out: list[str] = []
    for s in spec:
        if any(ch in s for ch in "*?["):   # fnmatch wildcard, e.g. "u_*"
            hits = fnmatch.filter(all_names, s)
            if not hits:
                raise TaskError(f"no {what} of model {model} matches {s!r}")
            out += [h for h in hits if h not in out]
        elif s not in all_names:
            raise TaskError(f"unknown {what} {s!r} in model {model}")
        else:
            out.append(s)
    return out


class Effort(Objective):
    """J = (1/n) Σ_i Σ_j w_j |u_ij|^e  [÷ ‖v‖^e].

    Parameters
    ----------
    controls : list of str or "prefix*" or "all"
        Controls to include.
    weights : list of float or str, optional
        Per-control weights (default 1 / n_controls); the string ``"volume"`` asks the model for
        ``meta["effort_weights"][name]`` (e.g. muscle volume fractions).
    exponent : float
        e ≥ 1; |u|^e with a smooth derivative for e > 1.
    nodes : "all" | "intervals" | list
    speed : list of str, optional
        Speed parameters v; divide by ‖v‖^e when given.
    """

    name = "effort"
    check_example = {"nodes": 5, "options": {"exponent": 3.0, "speed": ["speed_x"]}, "parameters": {"speed_x": 1.3}}

    def __init__(self, controls="all", weights=None, exponent: float = 2.0, nodes="all",
                 speed: Sequence[str] = (), name: str | None = None):
        self.controls, self.weights, self.e = controls, weights, float(exponent)
        self.nodes, self.speed = nodes, list(speed)
        if self.e < 1:
            raise TaskError(f"effort: exponent must be ≥ 1; got {exponent}")
        if name:
            self.name = name

    def bind(self, problem: Problem) -> np.ndarray:
        m, lay = problem.model, problem.layout
        names = select_names(self.controls, m.control_names, "control", m.name)
        cols = np.array([m.control_names.index(n) for n in names])
        if self.weights is None:
            w = np.full(len(names), 1.0 / len(names))
        elif isinstance(self.weights, str):
            table = m.meta.get("effort_weights", {}).get(self.weights)
            if table is None:
                raise TaskError(f"effort: model {m.name} has no effort weights {self.weights!r}")
            w = np.array([table[n] for n in names], float)
        else:
            w = np.asarray(self.weights, float)
            if w.shape != (len(names),):
                raise TaskError(f"effort: {len(w)} weights for {len(names)} controls")
        self.w = w
        pts = select_points(self.nodes, lay)
        if pts is None:
            nodes = select_nodes(self.nodes, lay.n_nodes)
            self.n = nodes.size
            self.q = np.full(nodes.size, 1.0 / nodes.size)      # mean over the nodes
            idx = lay.u[nodes][:, cols]
        else:                                                  # time average by the scheme's quadrature
            self.n = pts[0].size
            self.q = pts[1]
            idx = lay.up[pts[0]][:, cols]
        if self.speed:
            sp = np.array([lay.param(p) for p in self.speed])
            idx = np.hstack([idx, np.tile(sp, (idx.shape[0], 1))])
        self.nc = len(names)
        return idx

    def evaluate(self, V, grad):
        U = V[:, :self.nc]
        a = np.abs(U)
        phi = (a ** self.e) @ self.w * self.q
        total = float(phi.sum())
        scale = 1.0
        if self.speed:
            v = V[0, self.nc:]
            s = float(np.linalg.norm(v))
            scale = s ** (-self.e)
        val = total * scale
        if not grad:
            return val, None
        G = np.zeros_like(V)
        G[:, :self.nc] = self.e * a ** (self.e - 1) * np.sign(U) * self.w * self.q[:, None] * scale
        if self.speed:
            # d(s^-e)/dv = -e s^(-e-2) v, assigned once (first binding) since value is global
            G[0, self.nc:] = total * (-self.e) * s ** (-self.e - 2) * v
        return val, G


class Regularization(Objective):
    """J = 1/((n−1)·k) Σ_i Σ_j ((z_{j,i+1} − z_{j,i})/h)², h = T/(n−1), over states and controls.

    With interior points (Hermite–Simpson, Radau) the differences are taken between consecutive
    points, J = 1/(k·T²) Σ_p Σ_j (z_{j,p+1} − z_{j,p})²/Δτ_p — the same ≈ (1/(k·T))∫ ż² dt.

    Parameters
    ----------
    variables : "all" or list of state/control names
    """

    name = "regularization"
    check_example = {"nodes": 5, "duration": 1.5}

    def __init__(self, variables="all", name: str | None = None):
        self.variables = variables
        if name:
            self.name = name

    def bind(self, problem: Problem) -> np.ndarray:
        m, lay = problem.model, problem.layout
        if lay.n_nodes < 2:
            raise TaskError("regularization: needs at least 2 nodes")
        allnames = m.state_names + m.control_names
        names = select_names(self.variables, allnames, "variable", m.name)
        full = np.hstack([lay.xp, lay.up])
        cols = np.array([allnames.index(n) for n in names])
        Z = full[:, cols]
        self.k = cols.size
        self.N = lay.n_nodes - 1
        # 1/Δτ per difference: N on a uniform node mesh
        self.inv_dtau = (np.full(self.N, float(self.N)) if not getattr(lay, "interior", False)
                         else 1.0 / np.diff(lay.tau))
        T = np.full((Z.shape[0] - 1, 1), lay.param("duration"))
        return np.hstack([Z[:-1], Z[1:], T])

    def evaluate(self, V, grad):
        k, N = self.k, self.N
        d = V[:, k:2 * k] - V[:, :k]
        T = V[0, -1]
        c = (self.inv_dtau / (k * T ** 2))[:, None]   # (1/(N k)) Σ (d/h)^2 with h = T/N on nodes
        val = float(np.sum(c * d * d))
        if not grad:
            return val, None
        G = np.zeros_like(V)
        G[:, :k] = -2 * c * d
        G[:, k:2 * k] = 2 * c * d
        G[0, -1] = -2 * val / T
        return val, G


class _Tracking(Objective):
    """(1/(k·n)) Σ_i Σ_j (y_ij − μ_ij)² / σ²_ij on the selected nodes.

    :class:`TrackData` may set ``_at = (points, weights)`` before binding: then rows are points
    (``Layout.xp`` rows) and the mean over nodes becomes the quadrature Σ_p q_p (…)/k.
    """

    _at: tuple | None = None

    def _rows(self, lay, k: int):
        """(state index rows, control index rows, scale (n, 1) or float) of the tracked points."""
        if self._at is not None:
            pts, q = self._at
            return lay.xp[pts], lay.up[pts], np.asarray(q, float)[:, None] / k
        nodes = select_nodes(self.nodes, lay.n_nodes)
        return lay.x[nodes], lay.u[nodes], 1.0 / (k * nodes.size)

    def _set_data(self, mean, var, n_nodes_sel: int, k: int):
        mean = np.asarray(mean, float)
        var = np.ones_like(mean) if var is None else np.asarray(var, float)
        if mean.shape != (n_nodes_sel, k) or var.shape != mean.shape:
            raise TaskError(f"{self.name}: data shape {mean.shape} / {var.shape}; expected ({n_nodes_sel}, {k})")
        if np.any(var <= 0) or not np.all(np.isfinite(var)):
            raise TaskError(f"{self.name}: variances must be positive and finite")
        self.mu, self.iv = mean, 1.0 / var


class TrackStates(_Tracking):
    """Track named states against data ``mean`` and ``var`` (arrays ``(n_selected_nodes, k)``)."""

    name = "track-states"
    check_example = {"nodes": 5, "options": {"states": ["theta", "omega"],
                     "mean": [[0.0, 1.0], [0.5, 0.5], [1.0, 0.0], [1.5, -0.5], [2.0, -1.0]], "var": [[1.0, 2.0]] * 5}}

    def __init__(self, states: Sequence[str], mean, var=None, nodes="all", name: str | None = None):
        self.states, self.mean, self.var, self.nodes = list(states), mean, var, nodes
        if name:
            self.name = name

    def bind(self, problem: Problem) -> np.ndarray:
        m, lay = problem.model, problem.layout
        names = select_names(self.states, m.state_names, "state", m.name)
        X, _, self.scale = self._rows(lay, len(names))
        self._set_data(self.mean, self.var, X.shape[0], len(names))
        return X[:, [m.state_names.index(n) for n in names]]

    def evaluate(self, V, grad):
        r = V - self.mu
        val = float(self.scale * np.sum(r * r * self.iv))
        return val, (2 * self.scale * r * self.iv if grad else None)


class TrackOutputs(_Tracking):
    """Track components of a model output (e.g. ``grf``) that depends on x and u only."""

    name = "track-outputs"
    check_example = {"nodes": 5, "options": {"output": "tip", "labels": ["x", "y"],
                     "mean": [[0.0, -1.0], [0.3, -0.9], [0.6, -0.8], [0.8, -0.6], [1.0, 0.0]], "var": [[0.5, 0.25]] * 5}}

    def __init__(self, output: str, labels: Sequence[str] | None, mean, var=None, nodes="all",
                 name: str | None = None):
        self.output, self.labels, self.mean, self.var, self.nodes = output, labels, mean, var, nodes
        if name:
            self.name = name

    def bind(self, problem: Problem) -> np.ndarray:
        m, lay = problem.model, problem.layout
        if self.output not in m.outputs:
            raise TaskError(f"{self.name}: model {m.name} has no output {self.output!r}")
        o = m.outputs[self.output]
        labels = list(o.labels) if self.labels is None else list(self.labels)
        bad = [l for l in labels if l not in o.labels]
        if bad:
            raise TaskError(f"{self.name}: output {self.output} has no component {bad[0]!r}")
        self.sel = np.array([o.labels.index(l) for l in labels])
        p = o.pattern
        if np.any((p.cols >= m.nx) & (p.cols < 2 * m.nx)):
            raise TaskError(f"{self.name}: output {self.output} depends on state derivatives; cannot track it")
        self.o, self.m = o, m
        X, U, self.scale = self._rows(lay, len(labels))
        self._set_data(self.mean, self.var, X.shape[0], len(labels))
        return np.hstack([X, U])

    def evaluate(self, V, grad):
        from ocpkit.model import NodeData
        nx = self.m.nx
        X, U = V[:, :nx], V[:, nx:]
        y, J = self.o.fn(NodeData(X, np.zeros_like(X), U), grad)
        r = y[:, self.sel] - self.mu
        val = float(self.scale * np.sum(r * r * self.iv))
        if not grad:
            return val, None
        w = np.zeros_like(y)
        w[:, self.sel] = 2 * self.scale * r * self.iv          # dval/dy  (n, dim)
        p = self.o.pattern
        gz = np.zeros((V.shape[0], self.m.nz))
        contrib = J * w[:, p.rows]
        np.add.at(gz, (slice(None), p.cols), contrib)
        G = np.hstack([gz[:, :nx], gz[:, 2 * nx:]])
        return val, G


class TrackData(Objective):
    """Track variables of a tracking-data file (CSV of the runMaD format, or .sto/.mot).

    The data are resampled to the selected nodes (linear, spec §8.2 step 1) and their variance
    floored (step 2) before use; J = (1/(k·n)) Σ (y − μ)²/σ².

    Parameters
    ----------
    file : str
        Path, absolute or relative to the data folder (``$OCPKIT_DATA``).
    type : str
        Data type to take the variables from (``angle``, ``GRF``, …).
    variables : list of str or "all"
        Data variable names (default all of ``type``).
    output : str, optional
        Model output whose labels are the data names (e.g. ``grf``); without it the data names
        are state names.
    nodes : "all" | "intervals" | list
    min_var : float or dict, optional
        Variance floor override (default per type, spec §8.2).
    exclude : list of str
        Data variables not to track.
    """

    name = "track-data"
    check_example = {"model": "runmad", "nodes": 4, "options": {"file": "runmad/straight_running.csv", "type": "GRF",
                     "output": "grf", "nodes": "all"}}

    def __init__(self, file: str, type: str, variables="all", output: str | None = None,
                 nodes="intervals", min_var=None, exclude=(), name: str | None = None):
        self.file, self.type, self.variables = file, type, variables
        self.exclude = list(exclude)
        self.output, self.nodes, self.min_var = output, nodes, min_var
        if name:
            self.name = name
        self._inner: Objective | None = None

    def data(self, n_nodes: int | None):
        """(names, mean (n_nodes, k), var (n_nodes, k)) after resampling and the variance floor
        (``n_nodes`` None: the file's samples)."""
        from ocpkit.data import data_file
        from ocpkit.tracking import read_storage, read_tracking_csv, to_tracking
        path = data_file(self.file)
        if path.suffix.lower() in (".sto", ".mot"):
            td = to_tracking(read_storage(path))
        else:
            td = read_tracking_csv(path)
        names = td.names(self.type) if self.variables == "all" else list(self.variables)
        names = [n for n in names if n not in self.exclude]
        td = (td if n_nodes is None else td.resample(n_nodes)).apply_variance_floor(self.min_var)
        mean, var = td.series(names, self.type)
        return names, mean, var

    def data_at(self, fractions: np.ndarray):
        """(names, mean, var) at cycle fractions ``fractions`` (n,): the variance floor applied
        to the samples, then linear interpolation (with extrapolation) as :meth:`data`."""
        from ocpkit.tracking import _interp_extrap
        names, mean0, var0 = self.data(None)
        n = mean0.shape[0]
        t_in = np.arange(n) / n
        mean = np.stack([_interp_extrap(fractions, t_in, mean0[:, j]) for j in range(mean0.shape[1])], axis=1)
        var = np.stack([np.maximum(_interp_extrap(fractions, t_in, var0[:, j]), 0.0)
                        for j in range(var0.shape[1])], axis=1)
        return names, mean, var

    def bind(self, problem: Problem) -> np.ndarray:
        lay = problem.layout
        pts = select_points(self.nodes, lay)
        if pts is not None:
            # node i of the mesh sits at cycle fraction i/N ("intervals") or i/(N+1) ("all"), as
            # the node resampling; every point at its own time on that scale
            N = lay.n_nodes - 1
            frac = lay.tau * (1.0 if self.nodes == "intervals" else N / (N + 1.0))
            names, mean, var = self.data_at(frac)
            nodes = None
        else:
            nodes = select_nodes(self.nodes, lay.n_nodes)
            names, mean, var = self.data(nodes.size)
        if self.output is None:
            self._inner = TrackStates(names, mean, var, nodes=nodes.tolist() if nodes is not None else "all",
                                      name=self.name)
        else:
            self._inner = TrackOutputs(self.output, names, mean, var,
                                       nodes=nodes.tolist() if nodes is not None else "all", name=self.name)
        self._inner._at = pts
        self.tracked = names
        self._binding = self._inner.bind(problem)
        return self._binding

    def evaluate(self, V, grad):
        return self._inner.evaluate(V, grad)
