"""Generic objective terms, vectorised over nodes.

Node selection (option ``nodes``): ``"all"`` (every node), ``"intervals"`` (nodes 0 … N−1, i.e.
without the last node of a periodic cycle — the paper's convention for effort and tracking), or
a list of node indices.  Terms average over the selected nodes.

With a transcription that has points between the mesh nodes (``hermite-simpson``, ``radau3``),
``"all"`` and ``"intervals"`` both mean the time average over the whole duration: the terms are
evaluated at every point and weighted with the scheme's quadrature (``Layout.weights``, Σ = 1;
Simpson's or Radau's), the tracked data placed at the points' times (data arrays given to
``track-states``/``track-outputs`` then have one row per point).  A list of node indices always
selects those mesh nodes.
"""

from __future__ import annotations

import fnmatch
from typing import Sequence

import numpy as np

from ocpkit.plugin import (
    Binding,
    Objective,
    Pattern,
    Problem,
    TaskError,
    Tracked,
    select_names,
    select_nodes,
    select_points,
)


class Effort(Objective):
    """J = (1/n) Σ_i Σ_j w_j |u_ij|^e, optionally ÷ ‖v‖^e: the mean over the selected nodes of the weighted controls.

    With ``speed``, divided by the speed to the same power, as in Nitschke et al. (2020) for
    muscle effort per distance.

    Parameters
    ----------
    controls : list of str or "prefix*" or "all"
        Controls (names, patterns).
    weights : list of float or str, optional
        A list, one weight per selected control, or ``"volume"``: the model's muscle-volume
        fractions (default 1/k each). A string names a table of the model's
        ``meta["effort_weights"]``.
    exponent : float
        e ≥ 1; |u|^e has a smooth derivative for e > 1.
    nodes : "all" | "intervals" | list
        Nodes averaged over.
    speed : list of str, optional
        Speed parameters v (names); J is divided by ‖v‖^e.
    """

    name = "effort"
    check_example = {"nodes": 5, "options": {"exponent": 3.0, "speed": ["speed_x"]}, "parameters": {"speed_x": 1.3}}

    def __init__(
        self,
        controls="all",
        weights=None,
        exponent: float = 2.0,
        nodes="all",
        speed: Sequence[str] = (),
        name: str | None = None,
    ):
        self.controls, self.weights, self.e = controls, weights, float(exponent)
        self.nodes, self.speed = nodes, list(speed)
        if self.e < 1:
            raise TaskError(f"effort: exponent must be ≥ 1; got {exponent}")
        if name:
            self.name = name

    def bind(self, problem: Problem) -> Binding:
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
        pts = select_points(self.nodes, lay)
        if pts is None:
            nodes = select_nodes(self.nodes, lay.n_nodes)
            q = np.full(nodes.size, 1.0 / nodes.size)  # mean over the nodes
            idx = lay.u[nodes][:, cols]
        else:  # time average by the scheme's quadrature
            q = pts[1]
            idx = lay.up[pts[0]][:, cols]
        if self.speed:
            sp = np.array([lay.param(p) for p in self.speed])
            idx = np.hstack([idx, np.tile(sp, (idx.shape[0], 1))])
        return Binding(self, idx, w=w, q=q, nc=len(names))

    def evaluate(self, binding, V, grad):
        nc, w, q = binding.nc, binding.w, binding.q
        U = V[:, :nc]
        a = np.abs(U)
        phi = (a**self.e) @ w * q
        total = float(phi.sum())
        scale = 1.0
        if self.speed:
            v = V[0, nc:]
            s = float(np.linalg.norm(v))
            scale = s ** (-self.e)
        val = total * scale
        if not grad:
            return val, None
        G = np.zeros_like(V)
        G[:, :nc] = self.e * a ** (self.e - 1) * np.sign(U) * w * q[:, None] * scale
        if self.speed:
            # d(s^-e)/dv = -e s^(-e-2) v, assigned once (first binding) since value is global
            G[0, nc:] = total * (-self.e) * s ** (-self.e - 2) * v
        return val, G

    def hessian_pattern(self, binding):
        """Exact second derivatives, diagonal, for exponents ≥ 2 without a speed divisor (None
        otherwise: the exact-Hessian mode differences the gradient)."""
        if self.speed or self.e < 2.0:
            return None
        k = np.arange(binding.nc)
        return Pattern(k, k, (binding.n_local, binding.n_local))

    def hessian(self, binding, V):
        a = np.abs(V[:, : binding.nc])
        return self.e * (self.e - 1.0) * a ** (self.e - 2.0) * binding.w * binding.q[:, None]


class Regularization(Objective):
    """J = 1/((n−1) k) Σ_i Σ_j ((z_{j,i+1} − z_{j,i})/(h s_j))²: the mean squared rate of change of states and controls, h = T/(n−1).

    With interior points (Hermite–Simpson, Radau) the differences are taken between consecutive
    points, J = 1/(k·T²) Σ_p Σ_j (z_{j,p+1} − z_{j,p})²/(s_j² Δτ_p) — the same ≈
    (1/(k·T))∫ (ż/s)² dt.  Of a speed state, ż is the acceleration: a cost of accelerations, as
    PredSim's, scaled per coordinate by ``scales``.

    Parameters
    ----------
    variables : list of str or "all"
        States and controls included (names, patterns).
    scales : dict of float, optional
        A table pattern → s_j > 0, the rate that counts as 1 (in the variable's unit per second;
        default 1 for every variable; a later pattern overrides an earlier one).
    """

    name = "regularization"
    check_example = {"nodes": 5, "duration": 1.5, "options": {"scales": {"omega": 4.0}}}

    def __init__(self, variables="all", scales: dict | None = None, name: str | None = None):
        self.variables = variables
        self.scales = {str(k): float(v) for k, v in (scales or {}).items()}
        for k, v in self.scales.items():
            if not (v > 0 and np.isfinite(v)):
                raise TaskError(f"regularization: scales.{k} must be a positive number; got {v}")
        if name:
            self.name = name

    def bind(self, problem: Problem) -> Binding:
        m, lay = problem.model, problem.layout
        if lay.n_nodes < 2:
            raise TaskError("regularization: needs at least 2 nodes")
        allnames = m.state_names + m.control_names
        names = select_names(self.variables, allnames, "variable", m.name)
        full = np.hstack([lay.xp, lay.up])
        cols = np.array([allnames.index(n) for n in names])
        w = np.ones(cols.size)  # 1/s_j²
        for pat, s in self.scales.items():
            hit = fnmatch.filter(names, pat)
            if not hit:
                raise TaskError(f"regularization: scales pattern {pat!r} matches no selected variable")
            for h in hit:
                w[names.index(h)] = 1.0 / (s * s)
        Z = full[:, cols]
        N = lay.n_nodes - 1
        # 1/Δτ per difference: N on a uniform node mesh
        inv_dtau = np.full(N, float(N)) if not getattr(lay, "interior", False) else 1.0 / np.diff(lay.tau)
        T = np.full((Z.shape[0] - 1, 1), lay.param("duration"))
        return Binding(
            self, np.hstack([Z[:-1], Z[1:], T]), k=cols.size, inv_dtau=inv_dtau, w=w if self.scales else None
        )

    def evaluate(self, binding, V, grad):
        k = binding.k
        d = V[:, k : 2 * k] - V[:, :k]
        T = V[0, -1]
        # (1/(N k)) Σ w (d/h)^2 with h = T/N on nodes
        c = (binding.inv_dtau / (k * T**2))[:, None]
        if binding.w is not None:  # only with ``scales``: unscaled tasks keep their exact floating-point path
            c = c * binding.w[None, :]
        val = float(np.sum(c * d * d))
        if not grad:
            return val, None
        G = np.zeros_like(V)
        G[:, :k] = -2 * c * d
        G[:, k : 2 * k] = 2 * c * d
        G[0, -1] = -2 * val / T
        return val, G


class _Tracking(Objective):
    """(1/(k·n)) Σ_i Σ_j (y_ij − μ_ij)² / σ²_ij on the selected nodes.

    Bindings carry ``mu`` (n, k), ``iv`` = 1/σ² (n, k), ``scale`` = 1/(k·n), ``names`` (k),
    and the report ``unit``/``unit_scale``.  On a layout with interior points and ``nodes``
    ``"all"``/``"intervals"`` the rows are every point and ``scale`` is ``q_p/k`` (n, 1) with the
    scheme's quadrature weights q (:func:`select_points`).
    """

    #: unit and factor of the tracked values in reports (set per instance by TrackData)
    unit, unit_scale = "", 1.0

    def _data(self, mean, var, n_nodes_sel: int, k: int) -> dict:
        mean = np.asarray(mean, float)
        var = np.ones_like(mean) if var is None else np.asarray(var, float)
        if mean.shape != (n_nodes_sel, k) or var.shape != mean.shape:
            raise TaskError(f"{self.name}: data shape {mean.shape} / {var.shape}; expected ({n_nodes_sel}, {k})")
        if np.any(var <= 0) or not np.all(np.isfinite(var)):
            raise TaskError(f"{self.name}: variances must be positive and finite")
        return {"mu": mean, "iv": 1.0 / var, "scale": 1.0 / (k * n_nodes_sel)}

    def _rows(self, lay):
        """(state index rows, control index rows, point weights (Σ = 1) or None) of the selection."""
        pts = select_points(self.nodes, lay)
        if pts is not None:
            return lay.xp[pts[0]], lay.up[pts[0]], pts[1]
        nodes = select_nodes(self.nodes, lay.n_nodes)
        return lay.x[nodes], lay.u[nodes], None

    def _data_at(self, lay, k: int):
        X, U, q = self._rows(lay)
        d = self._data(self.mean, self.var, X.shape[0], k)
        if q is not None:
            d["scale"] = q[:, None] / k
        return X, U, d

    def values(self, binding, V) -> np.ndarray:
        """The tracked model values ``(n, k)`` at the local variables ``V``."""
        return V

    def tracked(self, binding, z):
        V = np.asarray(z)[binding.index]
        return Tracked(
            list(binding.names),
            self.values(binding, V),
            np.asarray(binding.mu),
            np.sqrt(1.0 / binding.iv),
            self.unit,
            self.unit_scale,
        )


class TrackStates(_Tracking):
    """J = (1/(k n)) Σ (x_ij − μ_ij)² / σ²_ij for named states against data given in the task.

    Parameters
    ----------
    states : list of str
        State names (or patterns).
    mean : array
        μ, shape (selected nodes, k).
    var : array, optional
        σ², the same shape (default 1).
    nodes : "all" | "intervals" | list
        Nodes the rows of ``mean`` belong to.
    unit : str
        How reports show the tracked values (e.g. ``"deg"``), with ``unit_scale``.
    unit_scale : float
        Factor from the model's values to ``unit`` in reports (e.g. 180/π).
    """

    name = "track-states"
    check_example = {
        "nodes": 5,
        "options": {
            "states": ["theta", "omega"],
            "mean": [[0.0, 1.0], [0.5, 0.5], [1.0, 0.0], [1.5, -0.5], [2.0, -1.0]],
            "var": [[1.0, 2.0]] * 5,
        },
    }

    def __init__(
        self,
        states: Sequence[str],
        mean,
        var=None,
        nodes="all",
        name: str | None = None,
        unit: str = "",
        unit_scale: float = 1.0,
    ):
        self.states, self.mean, self.var, self.nodes = list(states), mean, var, nodes
        self.unit, self.unit_scale = unit, float(unit_scale)
        if name:
            self.name = name

    def bind(self, problem: Problem) -> Binding:
        m, lay = problem.model, problem.layout
        names = select_names(self.states, m.state_names, "state", m.name)
        X, _, d = self._data_at(lay, len(names))
        return Binding(self, X[:, [m.state_names.index(n) for n in names]], names=names, **d)

    def evaluate(self, binding, V, grad):
        r = V - binding.mu
        c, iv = binding.scale, binding.iv
        val = float(np.sum(c * r * r * iv))
        return val, (2 * c * r * iv if grad else None)


class TrackOutputs(_Tracking):
    """As ``track-states``, for components of a model output (e.g. ``grf``) that depends on x and u only.

    Parameters
    ----------
    output : str
        The model output.
    labels : list of str or None
        Its components tracked (default all of the output's).
    mean : array
        μ, shape (selected nodes, k).
    var : array, optional
        σ², the same shape (default 1).
    nodes : "all" | "intervals" | list
        Nodes the rows of ``mean`` belong to.
    unit : str
        How reports show the tracked values (e.g. ``"BW"``), with ``unit_scale``.
    unit_scale : float
        Factor from the output's values to ``unit`` in reports.
    """

    name = "track-outputs"
    check_example = {
        "nodes": 5,
        "options": {
            "output": "tip",
            "labels": ["x", "y"],
            "mean": [[0.0, -1.0], [0.3, -0.9], [0.6, -0.8], [0.8, -0.6], [1.0, 0.0]],
            "var": [[0.5, 0.25]] * 5,
        },
    }

    def __init__(
        self,
        output: str,
        labels: Sequence[str] | None,
        mean,
        var=None,
        nodes="all",
        name: str | None = None,
        unit: str = "",
        unit_scale: float = 1.0,
    ):
        self.output, self.labels, self.mean, self.var, self.nodes = output, labels, mean, var, nodes
        self.unit, self.unit_scale = unit, float(unit_scale)
        if name:
            self.name = name

    def bind(self, problem: Problem) -> Binding:
        m, lay = problem.model, problem.layout
        if self.output not in m.outputs:
            raise TaskError(f"{self.name}: model {m.name} has no output {self.output!r}")
        o = m.outputs[self.output]
        labels = list(o.labels) if self.labels is None else list(self.labels)
        bad = [l for l in labels if l not in o.labels]
        if bad:
            raise TaskError(f"{self.name}: output {self.output} has no component {bad[0]!r}")
        sel = np.array([o.labels.index(l) for l in labels])
        p = o.pattern
        if np.any((p.cols >= m.nx) & (p.cols < 2 * m.nx)):
            raise TaskError(f"{self.name}: output {self.output} depends on state derivatives; cannot track it")
        X, U, d = self._data_at(lay, len(labels))
        return Binding(self, np.hstack([X, U]), sel=sel, output=o, model=m, names=labels, **d)

    def values(self, binding, V):
        from ocpkit.plugin import NodeData

        nx = binding.model.nx
        X, U = V[:, :nx], V[:, nx:]
        y, _ = binding.output.fn(NodeData(X, np.zeros_like(X), U), False)
        return y[:, binding.sel]

    def evaluate(self, binding, V, grad):
        from ocpkit.plugin import NodeData

        m, o, sel = binding.model, binding.output, binding.sel
        c, mu, iv = binding.scale, binding.mu, binding.iv
        nx = m.nx
        X, U = V[:, :nx], V[:, nx:]
        y, J = o.fn(NodeData(X, np.zeros_like(X), U), grad)
        r = y[:, sel] - mu
        val = float(np.sum(c * r * r * iv))
        if not grad:
            return val, None
        w = np.zeros_like(y)
        w[:, sel] = 2 * c * r * iv  # dval/dy  (n, dim)
        p = o.pattern
        gz = np.zeros((V.shape[0], m.nz))
        contrib = J * w[:, p.rows]
        np.add.at(gz, (slice(None), p.cols), contrib)
        G = np.hstack([gz[:, :nx], gz[:, 2 * nx :]])
        return val, G


class TrackData(Objective):
    """Tracking of a data file: the runMaD CSV format (``variable, type, …, mean, var`` per sample) or an OpenSim ``.sto``/``.mot``.

    Any suffix with a registered reader (``ocpkit_data_readers``) is read. The data are
    resampled linearly to the selected nodes and their variance floored, then tracked as
    ``track-states`` or ``track-outputs`` (Nitschke et al. 2020: J = mean of ((y − μ)/σ)²).

    Parameters
    ----------
    file : str
        Path, absolute or relative to the data folder.
    type : str
        The data type taken (``angle``, ``GRF``, ``translation``, …).
    variables : list of str or "all"
        Data variable names (default all of ``type``).
    output : str, optional
        The model output whose labels are the data names (e.g. ``grf``); without it the names
        are states.
    nodes : "all" | "intervals" | list
        Nodes the data are placed on (the data cover one cycle, sample k at node k).
    min_var : float or dict, optional
        Variance floor: one number for every type or a table by type (default the file's
        reader's floors by type; the runMaD CSV and .sto/.mot readers take
        ``ocpkit_osim.storage.DEFAULT_MIN_VAR``).
    exclude : list of str
        Data variables not tracked.
    """

    name = "track-data"
    check_example = {
        "model": "runmad",
        "nodes": 4,
        "options": {"file": "runmad/straight_running.csv", "type": "GRF", "output": "grf", "nodes": "all"},
    }

    def __init__(
        self,
        file: str,
        type: str,
        variables="all",
        output: str | None = None,
        nodes="intervals",
        min_var=None,
        exclude=(),
        name: str | None = None,
    ):
        self.file, self.type, self.variables = file, type, variables
        self.exclude = list(exclude)
        self.output, self.nodes, self.min_var = output, nodes, min_var
        if name:
            self.name = name

    def data(self, n_nodes: int):
        """(names, mean (n_nodes, k), var (n_nodes, k)) after resampling and the variance floor."""
        return self._load(n_nodes)[:3]

    def _load(self, n_nodes: int | None, fractions: np.ndarray | None = None):
        """:meth:`data` and the unit of the data (e.g. ``"BW"``, from its reader).  With
        ``fractions`` (cycle fractions of the points, (n,)): the variance floor on the file's
        samples, then linear interpolation (with extrapolation) at those fractions."""
        from ocpkit.plugin import data_file
        from ocpkit.plugin import read_tracking

        td = read_tracking(data_file(self.file))  # the reader registered for its suffix
        names = td.names(self.type) if self.variables == "all" else list(self.variables)
        names = [n for n in names if n not in self.exclude]
        if not names:
            from ocpkit.plugin import DataError

            raise DataError(
                f"{data_file(self.file).name}: no variables of type {self.type!r} to track "
                f"(types in the file: {', '.join(td.types()) or 'none'})"
            )
        if fractions is None:
            td = td.resample(n_nodes).apply_variance_floor(self.min_var)
            mean, var = td.series(names, self.type)
        else:
            from ocpkit.plugin import interp_extrap

            m0, v0 = td.apply_variance_floor(self.min_var).series(names, self.type)
            t_in = np.arange(m0.shape[0]) / m0.shape[0]
            mean = np.stack([interp_extrap(fractions, t_in, m0[:, j]) for j in range(m0.shape[1])], axis=1)
            var = np.stack(
                [np.maximum(interp_extrap(fractions, t_in, v0[:, j]), 0.0) for j in range(v0.shape[1])], axis=1
            )
        unit = td.get(self.type, names[0]).unit if names else ""
        return names, mean, var, unit

    def bind(self, problem: Problem) -> Binding:
        """Read and resample the data for this problem's nodes; the binding holds the inner
        :class:`TrackStates`/:class:`TrackOutputs` binding (``inner``) and the tracked ``names``."""
        lay = problem.layout
        if select_points(self.nodes, lay) is not None:
            # node i sits at cycle fraction i/N ("intervals") or i/(N+1) ("all"), as the node
            # resampling; every point at its own time on that scale
            N = lay.n_nodes - 1
            frac = lay.tau * (1.0 if self.nodes == "intervals" else N / (N + 1.0))
            names, mean, var, unit = self._load(None, frac)
            sel = self.nodes
        else:
            nodes = select_nodes(self.nodes, lay.n_nodes)
            names, mean, var, unit = self._load(nodes.size)
            sel = nodes.tolist()
        # angles are reported in degrees, everything else in the data's own unit
        unit, scale = ("deg", 180 / np.pi) if self.type == "angle" else (unit, 1.0)
        if self.output is None:
            inner = TrackStates(names, mean, var, nodes=sel, name=self.name, unit=unit, unit_scale=scale)
        else:
            inner = TrackOutputs(self.output, names, mean, var, nodes=sel, name=self.name, unit=unit, unit_scale=scale)
        ib = inner.bind(problem)
        return Binding(self, ib.index, inner=ib, names=names)

    def evaluate(self, binding, V, grad):
        return binding.inner.evaluate(V, grad)

    def tracked(self, binding, z):
        return binding.inner.term.tracked(binding.inner, z)
