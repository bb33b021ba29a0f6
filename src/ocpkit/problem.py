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

    Node-major: states of node 0, then node 1, …; then controls per node; then optional
    state-derivative variables per node (some transcriptions); then named parameters
    (``duration`` always, plus task parameters such as ``speed_x``).

    Attributes
    ----------
    x : ndarray, shape (n_nodes, nx)
        Global indices of the states.
    u : ndarray, shape (n_nodes, nu)
    xdot : ndarray, shape (n_nodes, nx) or None
    params : dict str → int
    n : int
        Number of NLP variables.
    """

    def __init__(self, model: Model, n_nodes: int, parameters: Sequence[Variable], with_xdot: bool = False):
        self.model, self.n_nodes = model, n_nodes
        nx, nu = model.nx, model.nu
        k = 0
        self.x = np.arange(k, k + n_nodes * nx).reshape(n_nodes, nx); k += n_nodes * nx
        self.u = np.arange(k, k + n_nodes * nu).reshape(n_nodes, nu); k += n_nodes * nu
        self.xdot = None
        if with_xdot:
            self.xdot = np.arange(k, k + n_nodes * nx).reshape(n_nodes, nx); k += n_nodes * nx
        self.parameters = list(parameters)
        self.params = {}
        for p in self.parameters:
            self.params[p.name] = k
            k += 1
        self.n = k

    def param(self, name: str) -> int:
        try:
            return self.params[name]
        except KeyError:
            raise TaskError(f"problem has no parameter {name!r}; it has {sorted(self.params)}") from None

    def unpack(self, z: np.ndarray) -> dict[str, Any]:
        """Split an NLP vector into ``{"x": (n_nodes, nx), "u": …, "params": {...}}``."""
        out = {"x": z[self.x], "u": z[self.u], "params": {k: float(z[i]) for k, i in self.params.items()}}
        if self.xdot is not None:
            out["xdot"] = z[self.xdot]
        return out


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
        lo[layout.x] = xl; hi[layout.x] = xh
        lo[layout.u] = ul; hi[layout.u] = uh
        if layout.xdot is not None:
            lo[layout.xdot] = -np.inf; hi[layout.xdot] = np.inf
        for kind, over, names, idx in (("state", self.state_bounds, m.state_names, layout.x),
                                       ("control", self.control_bounds, m.control_names, layout.u)):
            pos = {n: i for i, n in enumerate(names)}
            for name, spec in over.items():
                if name not in pos:
                    raise TaskError(f"bounds: unknown {kind} {name!r} in model {m.name}")
                for b_lo, b_hi, nodes in ([spec] if isinstance(spec, tuple) else spec):
                    if b_lo > b_hi:
                        raise BoundsError(f"bounds: {kind} {name!r} has lower {b_lo} > upper {b_hi}")
                    rows = slice(None) if nodes is None else np.asarray(nodes, int)
                    lo[idx[rows, pos[name]]] = b_lo
                    hi[idx[rows, pos[name]]] = b_hi
        for p in self.all_parameters():
            if p.lower > p.upper:
                raise BoundsError(f"parameter {p.name!r} has lower {p.lower} > upper {p.upper}")
            lo[layout.params[p.name]] = p.lower
            hi[layout.params[p.name]] = p.upper
        bad = np.nonzero(lo > hi)[0]
        if bad.size:
            raise BoundsError(f"bounds: variable {bad[0]} has lower {lo[bad[0]]} > upper {hi[bad[0]]}")
        return lo, hi
