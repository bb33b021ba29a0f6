"""Objective and Constraint contracts, the variable layout and the optimal control problem.

Terms follow the binding idea of Drake's ``DirectCollocationConstraint``: one term object is bound
to many slices of the NLP variable vector.  A binding is an int array ``index`` of shape
``(n_bindings, n_local)`` holding global NLP variable indices; the term evaluates all bindings in
one vectorised call on ``V = z[index]``.  The global gradient and Jacobian pattern follow from the
bindings, so a term declares its sparsity once, on its node-local variables.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from .errors import BoundsError, TaskError
from .model import Model
from .sparse import Pattern
from .variables import Variable


class Layout:
    """Where every variable of a transcribed problem sits in the NLP vector.

    A transcription discretises time at *points*: the mesh nodes, plus, for schemes with
    interior points (Hermite–Simpson midpoints, Radau collocation points), the points between
    them.  Point-major: the states of point 0, then point 1, …; then the controls per point; then
    optional state-derivative variables per point (some transcriptions); then named parameters
    (``duration`` always, plus task parameters such as ``speed_x``).  For the one-point-per-node
    schemes (backward Euler, midpoint, trapezoid) points and nodes coincide.

    Attributes
    ----------
    n_nodes : int
        Mesh nodes N + 1 (what a task's ``nodes`` and node-indexed bounds count).
    n_points : int
        All points (``≥ n_nodes``).
    x, u, xdot : ndarray, shapes (n_nodes, nx), (n_nodes, nu), (n_nodes, nx) or None
        Global indices of the states, controls and state derivatives at the mesh nodes.
    xp, up, xdotp : ndarray, shapes (n_points, nx), (n_points, nu), (n_points, nx) or None
        The same at every point, in time order (``xp[node_points] is`` the same as ``x``).
    tau : ndarray, shape (n_points,)
        Normalised time of each point, t = τ·T with T the duration (s); τ ∈ [0, 1].
    node_points : ndarray, shape (n_nodes,)
        Row of each mesh node in the point arrays.
    weights : ndarray, shape (n_points,)
        The scheme's quadrature weights, ``∫₀ᵀ f dt ≈ T·Σ_p weights[p]·f(t_p)`` (Σ = 1):
        Simpson's for Hermite–Simpson, Radau's for Radau collocation, the trapezoid rule for
        the one-point-per-node schemes.
    params : dict str → int
    n : int
        Number of NLP variables.
    """

    def __init__(self, model: Model, n_nodes: int, parameters: Sequence[Variable], with_xdot: bool = False,
                 tau: np.ndarray | None = None, node_points: np.ndarray | None = None,
                 weights: np.ndarray | None = None):
        self.model, self.n_nodes = model, n_nodes
        nx, nu = model.nx, model.nu
        if tau is None:
            tau = np.linspace(0.0, 1.0, n_nodes) if n_nodes > 1 else np.zeros(1)
            node_points = np.arange(n_nodes)
        self.tau = np.asarray(tau, float)
        self.n_points = P = self.tau.size
        self.node_points = np.arange(n_nodes) if node_points is None else np.asarray(node_points, int)
        if self.node_points.shape != (n_nodes,):
            raise ValueError(f"layout: node_points has shape {self.node_points.shape}; expected ({n_nodes},)")
        if weights is None:
            weights = trapezoid_weights(self.tau)
        self.weights = np.asarray(weights, float)
        k = 0
        self.xp = np.arange(k, k + P * nx).reshape(P, nx); k += P * nx
        self.up = np.arange(k, k + P * nu).reshape(P, nu); k += P * nu
        self.xdotp = None
        if with_xdot:
            self.xdotp = np.arange(k, k + P * nx).reshape(P, nx); k += P * nx
        self.x, self.u = self.xp[self.node_points], self.up[self.node_points]
        self.xdot = None if self.xdotp is None else self.xdotp[self.node_points]
        self.parameters = list(parameters)
        self.params = {}
        for p in self.parameters:
            self.params[p.name] = k
            k += 1
        self.n = k

    @property
    def interior(self) -> bool:
        """Whether the scheme has points between the mesh nodes."""
        return self.n_points > self.n_nodes

    def times(self, duration: float) -> np.ndarray:
        """Time (s) of every point for the duration ``duration`` (s), shape (n_points,)."""
        return self.tau * float(duration)

    def param(self, name: str) -> int:
        try:
            return self.params[name]
        except KeyError:
            raise TaskError(f"problem has no parameter {name!r}; it has {sorted(self.params)}") from None

    def unpack(self, z: np.ndarray) -> dict[str, Any]:
        """Split an NLP vector into ``{"x": (n_nodes, nx), "u": …, "params": {...}}``.

        Layouts with interior points add ``"points": {"tau", "x", "u"[, "xdot"]}`` (all points).
        """
        out = {"x": z[self.x], "u": z[self.u], "params": {k: float(z[i]) for k, i in self.params.items()}}
        if self.xdot is not None:
            out["xdot"] = z[self.xdot]
        if self.interior:
            pts = {"tau": self.tau.copy(), "x": z[self.xp], "u": z[self.up]}
            if self.xdotp is not None:
                pts["xdot"] = z[self.xdotp]
            out["points"] = pts
        return out


def trapezoid_weights(tau: np.ndarray) -> np.ndarray:
    """Trapezoid-rule weights on points at normalised times ``tau`` (n,), Σ = 1 (n ≥ 2)."""
    tau = np.asarray(tau, float)
    if tau.size < 2:
        return np.ones(tau.size)
    d = np.diff(tau)
    w = np.zeros(tau.size)
    w[:-1] += 0.5 * d
    w[1:] += 0.5 * d
    return w


class Term(ABC):
    """Common base of objectives and constraints: a name, a binding and local evaluation."""

    name: str = "term"

    @abstractmethod
    def bind(self, problem: "Problem") -> np.ndarray:
        """Return the binding: global NLP indices, int array ``(n_bindings, n_local)``."""


class Objective(Term):
    """An objective term J = Σ_b φ(V_b).  Weighted by the task; weights are not part of the term."""

    @abstractmethod
    def evaluate(self, V: np.ndarray, grad: bool) -> tuple[float, np.ndarray | None]:
        """Value and gradient.

        Parameters
        ----------
        V : ndarray, shape (n_bindings, n_local)
        grad : bool

        Returns
        -------
        value : float
            Sum over bindings.
        gradient : ndarray, shape (n_bindings, n_local) or None
        """


class Constraint(Term):
    """A constraint lo ≤ g(V_b) ≤ hi for every binding b, with a local sparse Jacobian."""

    @abstractmethod
    def n_rows(self) -> int:
        """Rows per binding."""

    @abstractmethod
    def local_pattern(self) -> Pattern:
        """Pattern of ∂g/∂V_b, shape ``(n_rows, n_local)``; identical for all bindings."""

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds per row, each ``(n_rows,)`` (default: equality to 0)."""
        z = np.zeros(self.n_rows())
        return z, z.copy()

    @abstractmethod
    def evaluate(self, V: np.ndarray, jac: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Residual ``(n_bindings, n_rows)`` and Jacobian values ``(n_bindings, nnz_local)``."""


@dataclass
class Problem:
    """An optimal control problem before transcription.

    Parameters
    ----------
    model : Model
    n_nodes : int
        Number of nodes (≥ 1; 1 means a static problem).
    objectives : list of (weight, Objective)
    constraints : list of Constraint
        Extra constraints (the transcription adds the dynamics).
    parameters : list of Variable
        Problem parameters besides ``duration`` (e.g. ``speed_x``).
    duration : Variable
        The duration (s); fixed when lower == upper.
    state_bounds, control_bounds : dict name → (lo, hi, nodes) or list of such tuples
        Overrides of the model's default bounds, applied in order; ``nodes`` is None (all) or a
        list of node indices.
    name : str
    """

    model: Model
    n_nodes: int
    objectives: list = field(default_factory=list)
    constraints: list = field(default_factory=list)
    parameters: list = field(default_factory=list)
    duration: Variable = field(default_factory=lambda: Variable("duration", 1.0, 1.0, 1.0, "s"))
    state_bounds: dict = field(default_factory=dict)
    control_bounds: dict = field(default_factory=dict)
    name: str = "problem"

    def __post_init__(self) -> None:
        if self.n_nodes < 1:
            raise TaskError(f"nodes must be ≥ 1; got {self.n_nodes}")
        self.layout: Layout | None = None

    def all_parameters(self) -> list[Variable]:
        return [self.duration] + list(self.parameters)

    def variable_bounds(self, layout: Layout) -> tuple[np.ndarray, np.ndarray]:
        """NLP bounds (model defaults, overrides applied); raises BoundsError if lo > hi."""
        m = self.model
        lo = np.full(layout.n, -np.inf)
        hi = np.full(layout.n, np.inf)
        xl, xh = m.state_bounds()
        ul, uh = m.control_bounds()
        lo[layout.xp] = xl; hi[layout.xp] = xh
        lo[layout.up] = ul; hi[layout.up] = uh
        if layout.xdotp is not None:
            lo[layout.xdotp] = -np.inf; hi[layout.xdotp] = np.inf
        # a bound without nodes holds at every point (interior points too); node-indexed bounds
        # hold at those mesh nodes
        for kind, over, names, idx, allp in (
                ("state", self.state_bounds, m.state_names, layout.x, layout.xp),
                ("control", self.control_bounds, m.control_names, layout.u, layout.up)):
            pos = {n: i for i, n in enumerate(names)}
            for name, spec in over.items():
                if name not in pos:
                    raise TaskError(f"bounds: unknown {kind} {name!r} in model {m.name}")
                for b_lo, b_hi, nodes in ([spec] if isinstance(spec, tuple) else spec):
                    if b_lo > b_hi:
                        raise BoundsError(f"bounds: {kind} {name!r} has lower {b_lo} > upper {b_hi}")
                    sel = allp[:, pos[name]] if nodes is None else idx[np.asarray(nodes, int), pos[name]]
                    lo[sel] = b_lo
                    hi[sel] = b_hi
        for p in self.all_parameters():
            if p.lower > p.upper:
                raise BoundsError(f"parameter {p.name!r} has lower {p.lower} > upper {p.upper}")
            lo[layout.params[p.name]] = p.lower
            hi[layout.params[p.name]] = p.upper
        bad = np.nonzero(lo > hi)[0]
        if bad.size:
            raise BoundsError(f"bounds: variable {bad[0]} has lower {lo[bad[0]]} > upper {hi[bad[0]]}")
        return lo, hi
