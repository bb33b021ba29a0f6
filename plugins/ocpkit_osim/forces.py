"""Coordinate forces of the ``osim`` model: ExpressionBasedCoordinateForce (SymPy, generated numpy).

An OpenSim ``ExpressionBasedCoordinateForce`` applies the generalised force F(q, q̇) given by an
expression string in ``q`` and ``qdot`` to one coordinate.  All expressions of a model are
parsed with SymPy (OpenSim's Lepton syntax: ``^`` is the power; ``exp log sqrt sin cos tan
asin acos atan sinh cosh tanh abs min max square cube recip``), differentiated symbolically and
turned into ONE generated, vectorised numpy function (common subexpressions shared) returning
all forces and their partials ∂F/∂q, ∂F/∂q̇ at all nodes at once.
"""

from __future__ import annotations

import re

import numpy as np

from ocpkit.errors import OcpkitError
from ocpkit.model import Component, ModelContext, Output
from ocpkit.sparse import Pattern

from .component import GENERALIZED_FORCES, speed_name

__all__ = ["ExpressionForce", "parse_expression", "ExpressionCoordinateForces", "read_expression_forces"]

_FUNCS = {
    "exp",
    "log",
    "sqrt",
    "sin",
    "cos",
    "tan",
    "asin",
    "acos",
    "atan",
    "sinh",
    "cosh",
    "tanh",
    "abs",
    "min",
    "max",
    "square",
    "cube",
    "recip",
}
_TOKEN = re.compile(r"[A-Za-z_][A-Za-z_0-9]*")
_NUMBER = re.compile(r"(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
_ALLOWED = re.compile(r"^[0-9A-Za-z_.+\-*/^(), eE]*$")


class ExpressionForce:
    """One ExpressionBasedCoordinateForce: ``name``, ``coordinate`` and ``expression`` text."""

    def __init__(self, name: str, coordinate: str, expression: str, file: str):
        self.name, self.coordinate, self.expression, self.file = name, coordinate, expression, file


def parse_expression(text: str, where: str):
    """SymPy expression of an OpenSim expression string in ``q`` and ``qdot``.

    Raises :class:`OcpkitError` naming ``where`` for anything but numbers, ``q``, ``qdot``,
    arithmetic and the functions listed in the module docstring.
    """
    import sympy as sy
    from sympy.parsing.sympy_parser import convert_xor, parse_expr, standard_transformations

    if not text or not _ALLOWED.match(text):
        raise OcpkitError(
            f"{where}: expression {text!r} has characters other than numbers, q, qdot, operators and function calls"
        )
    for tok in _TOKEN.findall(_NUMBER.sub(" ", text)):
        if tok not in _FUNCS and tok not in ("q", "qdot"):
            raise OcpkitError(f"{where}: unknown name {tok!r} in expression {text!r}")
    q, qd = sy.symbols("q qdot", real=True)
    local = {
        "q": q,
        "qdot": qd,
        "exp": sy.exp,
        "log": sy.log,
        "sqrt": sy.sqrt,
        "sin": sy.sin,
        "cos": sy.cos,
        "tan": sy.tan,
        "asin": sy.asin,
        "acos": sy.acos,
        "atan": sy.atan,
        "sinh": sy.sinh,
        "cosh": sy.cosh,
        "tanh": sy.tanh,
        "abs": sy.Abs,
        "min": sy.Min,
        "max": sy.Max,
        "square": lambda x: x**2,
        "cube": lambda x: x**3,
        "recip": lambda x: 1 / x,
    }
    try:
        expr = parse_expr(
            text,
            local_dict=local,
            global_dict={"Integer": sy.Integer, "Float": sy.Float, "Symbol": sy.Symbol},
            transformations=standard_transformations + (convert_xor,),
        )
    except Exception as exc:  # SymPy raises many types for syntax errors
        raise OcpkitError(f"{where}: cannot parse expression {text!r} ({type(exc).__name__})") from None
    expr = sy.sympify(expr)
    if not expr.free_symbols <= {q, qd}:
        raise OcpkitError(f"{where}: expression {text!r} depends on {sorted(map(str, expr.free_symbols))}")
    return expr, q, qd


def read_expression_forces(roots) -> list[ExpressionForce]:
    """ExpressionBasedCoordinateForce elements of (file, XML root) pairs, in file order."""
    out = []
    for file, root in roots:
        for el in root.iter("ExpressionBasedCoordinateForce"):
            nm = el.get("name")
            c = (el.findtext("coordinate") or "").strip()
            e = "".join((el.findtext("expression") or "").split())
            if not c or not e:
                raise OcpkitError(f"{file}: ExpressionBasedCoordinateForce {nm!r}: coordinate or expression missing")
            out.append(ExpressionForce(nm, c, e, file))
    return out


class ExpressionCoordinateForces(Component):
    """ExpressionBasedCoordinateForces as generalised forces (module docstring).

    Parameters
    ----------
    forces : list of ExpressionForce
    all_coordinates : list of str
        The skeleton's coordinate order; a force on another coordinate raises OcpkitError.
    """

    name = "expression_forces"

    def __init__(self, forces, all_coordinates):
        import sympy as sy

        self.forces = list(forces)
        coords = list(all_coordinates)
        self.ndof = len(coords)
        for f in self.forces:
            if f.coordinate not in coords:
                raise OcpkitError(
                    f"{f.file}: ExpressionBasedCoordinateForce {f.name!r}: coordinate "
                    f"{f.coordinate!r} is not a free coordinate of the model"
                )
        self.dof = np.array([coords.index(f.coordinate) for f in self.forces], int)
        self.coords = coords
        k = len(self.forces)
        Q = sy.symbols(f"q0:{k}", real=True)
        QD = sy.symbols(f"u0:{k}", real=True)
        vals, dq, dqd = [], [], []
        for i, f in enumerate(self.forces):
            e, q, qd = parse_expression(f.expression, f"{f.file}: ExpressionBasedCoordinateForce {f.name!r}")
            e = e.subs({q: Q[i], qd: QD[i]})
            vals.append(e)
            dq.append(sy.diff(e, Q[i]))
            dqd.append(sy.diff(e, QD[i]))
        self.depends_q = np.array([d != 0 for d in dq], bool)
        self.depends_qd = np.array([d != 0 for d in dqd], bool)
        # one generated numpy function: (Q, QD) columns -> all values and nonzero partials
        outs = vals + [d for d, m in zip(dq, self.depends_q) if m] + [d for d, m in zip(dqd, self.depends_qd) if m]
        one = sy.Symbol("one", real=True)  # constants times a ones-vector: every output is (n,)
        outs = [e * one if not e.free_symbols else e for e in outs]
        self._fn = sy.lambdify([Q, QD, one], outs, modules="numpy", cse=True)
        S = np.zeros((k, self.ndof))
        S[np.arange(k), self.dof] = 1.0
        self._scatter = S
        self.k = k

    def setup(self, ctx: ModelContext):
        self.iq = ctx.x([self.coords[d] for d in self.dof])
        self.iu = ctx.x([speed_name(self.coords[d]) for d in self.dof])
        self.nz = ctx.nz

    def _eval(self, z):
        return self.evaluate(z[:, self.iq], z[:, self.iu])

    def evaluate(self, q, qdot):
        """Values (n, k), then the nonzero ∂F/∂q and ∂F/∂q̇ of every force, as one (n, ·) array.

        ``q``, ``qdot``: (n, k) values and speeds of each force's coordinate.
        """
        return np.array(self._fn(q.T, qdot.T, np.ones(q.shape[0]))).T

    def contribution_patterns(self):
        rows = np.concatenate([self.dof[self.depends_q], self.dof[self.depends_qd]])
        cols = np.concatenate([self.iq[self.depends_q], self.iu[self.depends_qd]])
        return {GENERALIZED_FORCES: Pattern(rows, cols, (self.ndof, self.nz))}

    def contribute(self, data, jac):
        v = self._eval(data.z)
        tau = v[:, : self.k] @ self._scatter
        return {GENERALIZED_FORCES: (tau, v[:, self.k :] if jac else None)}

    def outputs(self):
        pat = Pattern(
            np.concatenate([np.arange(self.k)[self.depends_q], np.arange(self.k)[self.depends_qd]]),
            np.concatenate([self.iq[self.depends_q], self.iu[self.depends_qd]]),
            (self.k, self.nz),
        )

        def fn(data, jac):
            v = self._eval(data.z)
            return v[:, : self.k], (v[:, self.k :] if jac else None)

        return {"expression_forces": Output([f.name for f in self.forces], pat, fn, "N m")}
