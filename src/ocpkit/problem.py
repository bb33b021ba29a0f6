"""Objective and Constraint contracts, the variable layout and the optimal control problem.

Terms follow the binding idea of Drake's ``Binding<Constraint>``: one term object is bound to many
slices of the NLP variable vector.  ``term.bind(problem)`` returns an immutable :class:`Binding`:
an int array ``index`` of shape ``(n_bindings, n_local)`` holding global NLP variable indices plus
whatever per-problem data the term needs (data resampled to the nodes, resolved columns, the
model); the term evaluates all bindings in one vectorised call ``term.evaluate(binding, V, …)`` on
``V = z[binding.index]``.  The term object itself keeps no per-problem state, so one term can be
bound to several problems.  The global gradient and Jacobian pattern follow from the bindings, so
a term declares its sparsity once, on its node-local variables.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Sequence

import numpy as np

from .errors import BoundsError, TaskError
from .model import Model
from .sparse import Pattern
from .variables import Variable


class Layout:
    """Where every variable of a transcribed problem sits in the NLP vector.

    With N = ``n_nodes``, nx states, nu controls and P parameters, the free vector is, in order::

        z = [x_0, x_1, …, x_{N−1},           states, node-major        x[i, j] = i·nx + j
             u_0, u_1, …, u_{N−1},           controls, node-major      u[i, j] = N·nx + i·nu + j
             ẋ_0, …, ẋ_{N−1}  (if with_xdot) state derivatives       xdot[i, j] = N·(nx + nu) + i·nx + j
             duration, p_1, …, p_{P−1}]      parameters                params[name] = n₀ + k

    (n₀ = N·(nx + nu) [+ N·nx]; ``duration`` is always parameter 0, then the task's parameters
    such as ``speed_x`` in declaration order).  The inverse, NLP index k → (block, node, column):
    k < N·nx gives ``("x", k // nx, k % nx)``; then ``("u", (k − N·nx) // nu, (k − N·nx) % nu)``;
    then ``("xdot", …)`` alike; then ``("param", None, name)`` — see :meth:`locate`.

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

    def locate(self, k: int) -> tuple[str, int | None, int | str]:
        """Inverse of the layout: NLP index ``k`` → ``(block, node, column)``.

        ``block`` is ``"x"``, ``"u"``, ``"xdot"`` (column: state/control position) or ``"param"``
        (node None, column: the parameter's name).

        Raises
        ------
        IndexError
            If ``k`` is outside ``0 … n − 1``.
        """
        k = int(k)
        if not 0 <= k < self.n:
            raise IndexError(f"NLP index {k} outside 0…{self.n - 1}")
        N, nx, nu = self.n_nodes, self.model.nx, self.model.nu
        if k < N * nx:
            return "x", k // nx, k % nx
        k2 = k - N * nx
        if k2 < N * nu:
            return "u", k2 // nu, k2 % nu
        k2 -= N * nu
        if self.xdot is not None and k2 < N * nx:
            return "xdot", k2 // nx, k2 % nx
        name = next(p for p, i in self.params.items() if i == k)
        return "param", None, name

    def unpack(self, z: np.ndarray) -> dict[str, Any]:
        """Split an NLP vector into ``{"x": (n_nodes, nx), "u": …, "params": {...}}``."""
        out = {"x": z[self.x], "u": z[self.u], "params": {k: float(z[i]) for k, i in self.params.items()}}
        if self.xdot is not None:
            out["xdot"] = z[self.xdot]
        return out


class Binding:
    """A term bound to one problem: global NLP indices plus per-binding data (read-only).

    Made by :meth:`Term.bind` and handed back to the term's :meth:`~Objective.evaluate`; the term
    object itself keeps no per-problem state, so one term object can be bound to several
    problems (as Drake's ``Binding<Constraint>`` pairs one evaluator with its variables).

    Parameters
    ----------
    term : Term
        The term that made the binding.
    index : array_like of int, shape (n_bindings, n_local)
        Global NLP variable indices; row b is the local vector ``V_b = z[index[b]]``.
    pattern : Pattern, optional
        Constraints only (required there): pattern of ∂g/∂V_b, shape ``(n_rows, n_local)``,
        identical for all bindings.
    lower, upper : array_like, shape (n_rows,), optional
        Constraints only: bounds of each row (default: equality to 0).
    **data
        Anything the term needs at evaluation time (data arrays, column selections, the model),
        read as attributes: ``binding.mu``.  Arrays are stored as read-only copies.

    Raises
    ------
    ValueError
        If ``index`` is not 2-D, or ``pattern`` does not have ``n_local`` columns.
    """

    __slots__ = ("term", "index", "pattern", "lower", "upper", "_data")

    def __init__(self, term: "Term", index, *, pattern: Pattern | None = None, lower=None, upper=None,
                 **data: Any):
        idx = np.array(index, dtype=np.int64)
        name = getattr(term, "name", type(term).__name__)
        if idx.ndim != 2:
            raise ValueError(f"term {name}: binding index must be 2-D (n_bindings, n_local); got shape {idx.shape}")
        idx.flags.writeable = False
        set_ = object.__setattr__
        set_(self, "term", term)
        set_(self, "index", idx)
        set_(self, "pattern", pattern)
        if pattern is not None:
            if pattern.shape[1] != idx.shape[1]:
                raise ValueError(f"term {name}: local pattern {pattern.shape} does not have {idx.shape[1]} columns")
            nr = pattern.shape[0]
            lo = np.zeros(nr) if lower is None else np.array(np.broadcast_to(np.asarray(lower, float), (nr,)))
            hi = np.zeros(nr) if upper is None else np.array(np.broadcast_to(np.asarray(upper, float), (nr,)))
            lo.flags.writeable = hi.flags.writeable = False
            set_(self, "lower", lo)
            set_(self, "upper", hi)
        else:
            set_(self, "lower", None)
            set_(self, "upper", None)
        frozen = {}
        for k, v in data.items():
            if isinstance(v, np.ndarray):
                v = v.copy()
                v.flags.writeable = False
            frozen[k] = v
        set_(self, "_data", MappingProxyType(frozen))

    def __getattr__(self, name: str) -> Any:
        data = object.__getattribute__(self, "_data")
        try:
            return data[name]
        except KeyError:
            raise AttributeError(f"binding of term {self.term.name!r} has no data {name!r}") from None

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"a binding is immutable (tried to set {name!r})")

    def __reduce__(self):
        return (_make_binding, (self.term, self.index, self.pattern, self.lower, self.upper, dict(self._data)))

    @property
    def data(self) -> MappingProxyType:
        """The per-binding data (read-only mapping)."""
        return self._data

    @property
    def n_bindings(self) -> int:
        return int(self.index.shape[0])

    @property
    def n_local(self) -> int:
        return int(self.index.shape[1])

    @property
    def n_rows(self) -> int:
        """Rows per binding (constraints); 0 for objectives."""
        return 0 if self.pattern is None else int(self.pattern.shape[0])

    def evaluate(self, V: np.ndarray, derivative: bool):
        """``term.evaluate(self, V, derivative)``; ``V`` of shape ``(n_bindings, n_local)``."""
        return self.term.evaluate(self, V, derivative)

    def __repr__(self) -> str:
        return (f"Binding({self.term.name!r}, index {self.index.shape}, "
                f"data {sorted(self._data)})")


def _make_binding(term, index, pattern, lower, upper, data):
    return Binding(term, index, pattern=pattern, lower=lower, upper=upper, **data)


@dataclass(frozen=True)
class Tracked:
    """What a tracking objective compares at a solution: model values against data.

    Returned by :meth:`Objective.tracked` for reports (RMSE, share within ±1 SD).

    Attributes
    ----------
    names : list of str, length k
        Names of the tracked quantities.
    model : ndarray, shape (n, k)
        The solution's values at the tracked nodes.
    data : ndarray, shape (n, k)
        The data (target) values.
    sd : ndarray, shape (n, k) or None
        Standard deviation of the data, if known.
    unit : str
        Unit of ``model × scale`` in reports (e.g. ``"deg"``).
    scale : float
        Factor from model units to ``unit`` (e.g. 180/π for angles in rad).
    """

    names: list
    model: np.ndarray
    data: np.ndarray
    sd: np.ndarray | None = None
    unit: str = ""
    scale: float = 1.0


class Term(ABC):
    """Common base of objectives and constraints: a name, ``bind`` and local evaluation.

    A term is configured once (``__init__``) and is immutable afterwards: everything that
    depends on a problem (indices, resolved names, data resampled to the nodes, the model) goes
    into the :class:`Binding` that :meth:`bind` returns, and :meth:`evaluate` reads it from there.
    """

    name: str = "term"

    @abstractmethod
    def bind(self, problem: "Problem") -> Binding:
        """Bind the term to ``problem`` (``problem.layout`` is set).

        Returns
        -------
        Binding
            Global NLP indices ``(n_bindings, n_local)`` and the per-binding data.
        """


class Objective(Term):
    """An objective term J = Σ_b φ(V_b).  Weighted by the task; weights are not part of the term."""

    @abstractmethod
    def evaluate(self, binding: Binding, V: np.ndarray, grad: bool) -> tuple[float, np.ndarray | None]:
        """Value and gradient.

        Parameters
        ----------
        binding : Binding
            What :meth:`bind` returned for this problem.
        V : ndarray, shape (n_bindings, n_local)
            ``z[binding.index]`` (possibly perturbed, e.g. for finite differences).
        grad : bool

        Returns
        -------
        value : float
            Sum over bindings.
        gradient : ndarray, shape (n_bindings, n_local) or None
        """

    def tracked(self, binding: Binding, z: np.ndarray) -> Tracked | None:
        """Model and data values a tracking term compares at the NLP vector ``z`` ``(n,)``.

        None (the default) for terms that track nothing.
        """
        return None


class Constraint(Term):
    """A constraint lo ≤ g(V_b) ≤ hi for every binding b, with a local sparse Jacobian.

    :meth:`bind` returns a :class:`Binding` with ``pattern`` (the pattern of ∂g/∂V_b, shape
    ``(n_rows, n_local)``, identical for all bindings) and optionally ``lower``/``upper`` (per
    row; default equality to 0).
    """

    @abstractmethod
    def evaluate(self, binding: Binding, V: np.ndarray, jac: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Residual ``(n_bindings, n_rows)`` and Jacobian values ``(n_bindings, binding.pattern.nnz)``."""

    def row_names(self, binding: Binding) -> list[str] | None:
        """Names of the ``binding.n_rows`` rows, for check reports (default: none)."""
        return None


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
