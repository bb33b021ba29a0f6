"""Exact first and second derivatives of an expression set, derived on its common-subexpression
form: a straight-line program (:class:`Program`) instead of expression trees.

Differentiating the trees themselves (``sympy.diff`` of every row by every variable, then again
for the Hessian) costs time in the size of the *trees*: an equation of motion of a few hundred
distinct operations can print as hundreds of thousands once its shared subexpressions are
written out (opty's gallery has such models: SymPy's ``count_ops`` of ball_rolling_on_spinning_disc's
equations is about 290 000, 450 after ``cse``), and every derivative of it is as large again.
Here the rows are first reduced by ``sympy.cse`` to assignments ``w_k = r_k(v, w_<k)``, each a
small expression, and the derivatives are propagated through them:

* **forward mode** for the Jacobian: ``∂w_k/∂v_j = Σ_a ∂r_k/∂a · ∂a/∂v_j`` over the direct
  arguments ``a`` of ``r_k`` (only the ``j`` each ``a`` depends on: the sparsity is structural);
* **reverse mode** for the multipliers' adjoints ``w̄_k = ∂(Σ_i λ_i y_i)/∂w_k``, and the Hessian
  of the Lagrangian as the sum over nodes of adjoint × local second derivative, sandwiched by the
  forward gradients (the second-order chain rule applied node by node)::

      ∇²_V (Σ_i λ_i y_i) = Σ_k w̄_k Σ_{a,b ∈ args(r_k)} ∂²r_k/∂a∂b · ∇_V a · ∇_V bᵀ

Every partial derivative is of one small ``r_k``; every intermediate result is a new assignment,
so the program grows linearly in the number of (node, dependency) pairs, never with the trees.
The values are those of the tree derivatives up to rounding (the same chain rule in another
order of operations); the patterns are the structural ones (an entry whose terms cancel
exactly after expansion, which tree differentiation may simplify away, is kept as a zero).
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class Program:
    """Assignments in order, then the outputs in their symbols.

    Attributes
    ----------
    defs : list of (sympy.Symbol, sympy.Expr)
        ``t_k = e_k``; ``e_k`` names the inputs and earlier ``t``'s only.
    y : list of sympy.Expr, length m
        The values.
    jac : list of (int, int, sympy.Expr)
        Jacobian entries ``(row i, input j, ∂y_i/∂v_j)``, sorted by (i, j).
    hess : list of ((int, int), sympy.Expr)
        Entries ``(j, k), j ≥ k`` of ``Σ_i λ_i ∇²y_i``, sorted; empty without ``hessian``.
    lam : list of sympy.Symbol
        The multipliers ``l0 … l{m−1}``.
    """

    defs: list = field(default_factory=list)
    y: list = field(default_factory=list)
    jac: list = field(default_factory=list)
    hess: list = field(default_factory=list)
    lam: list = field(default_factory=list)

    def expanded(self) -> tuple[list, list, list]:
        """``y``, ``jac`` and ``hess`` with every assignment substituted (expressions in the
        inputs only; for the numpy fallback, whose ``lambdify`` eliminates them again)."""
        sub: dict = {}
        for s, e in self.defs:
            sub[s] = e.xreplace(sub)
        y = [e.xreplace(sub) for e in self.y]
        jac = [(i, j, e.xreplace(sub)) for i, j, e in self.jac]
        hess = [(jk, e.xreplace(sub)) for jk, e in self.hess]
        return y, jac, hess


class _Builder:
    """New assignments ``t0, t1, …`` for every non-trivial intermediate expression."""

    def __init__(self) -> None:
        import sympy as sp

        self.sp = sp
        self.defs: list = []
        self.n = 0

    def bind(self, e):
        """``e`` itself when it is a number or a symbol, else a new assignment's symbol."""
        if e.is_Atom:
            return e
        s = self.sp.Symbol(f"t{self.n}")
        self.n += 1
        self.defs.append((s, e))
        return s


def _key(a) -> tuple:
    return (len(a.name), a.name)


def _diff(e, a):
    """∂e/∂a, with the derivatives some defined functions leave unevaluated (e.g. those of
    ``sympy.physics.biomechanics``' curves, ``Derivative(x - 1, x)``) carried out."""
    import sympy as sp

    d = sp.diff(e, a)
    if d.has(sp.Derivative):
        d = d.doit()
        if d.has(sp.Derivative):
            from ..errors import SymbolicError

            raise SymbolicError(f"{next(iter(d.atoms(sp.Derivative)))}: a derivative SymPy cannot carry out")
    return d


def derive(exprs, V, hessian: bool) -> Program:
    """The :class:`Program` of ``exprs`` (m expressions) in the inputs ``V``: values, the sparse
    Jacobian and, with ``hessian``, the λ-weighted Hessian on the lower triangle (of the
    expressions in overflow-free form, :func:`ocpkit.symbolic.expressions.stable_exp`)."""
    import sympy as sp

    from .expressions import stable_exp

    exprs = [stable_exp(sp.sympify(e)) for e in exprs]
    m = len(exprs)
    lam = [sp.Symbol(f"l{i}") for i in range(m)]
    pos = {v: j for j, v in enumerate(V)}
    b = _Builder()
    reps, red = sp.cse(exprs, symbols=sp.numbered_symbols("c"), order="none") if exprs else ([], [])
    #: ∇_V of every active symbol (an input, or a node of the program), sparse: {j: symbol}
    grad: dict = {v: {j: sp.Integer(1)} for v, j in pos.items()}

    def node(r) -> tuple[dict, dict, dict]:
        """Local partials of r (raw expressions and their symbols) and its forward gradient."""
        raw = {}
        for a in sorted((a for a in r.free_symbols if a in grad), key=_key):
            d = _diff(r, a)
            if d != 0:
                raw[a] = d
        partials = {a: b.bind(d) for a, d in raw.items()}
        acc: dict = {}
        for a, da in partials.items():
            for j, ga in grad[a].items():
                acc.setdefault(j, []).append(da * ga)
        g = {}
        for j in sorted(acc):
            e = sp.Add(*acc[j])
            if e != 0:
                g[j] = b.bind(e)
        return raw, partials, g

    #: the primal nodes with a derivative: (symbol, raw partials, partial symbols)
    nodes: list = []
    for c, r in reps:
        b.defs.append((c, r))
        raw, partials, g = node(r)
        if g:
            grad[c] = g
            nodes.append((c, raw, partials))
    y: list = []
    jac: list = []
    seeds: list = []  # (λ_i, output symbol or atom, raw, partials)
    for i, r in enumerate(red):
        r = sp.sympify(r)
        if r.is_Atom:
            y.append(r)
            seeds.append((lam[i], r, None, None))
            gi = grad.get(r, {})
        else:
            s = b.bind(r)
            y.append(s)
            raw, partials, gi = node(r)
            seeds.append((lam[i], s, raw, partials))
        jac += [(i, j, gi[j]) for j in sorted(gi)]
    prog = Program(b.defs, y, jac, [], lam)
    if not hessian:
        return prog
    # adjoints of Σ λ_i y_i, outputs first, then the nodes in reverse order
    bar: dict = {}
    second: list = []  # (adjoint, raw partials) of every node reached by a multiplier
    for li, s, raw, partials in seeds:
        if partials is None:
            if s in grad:
                bar.setdefault(s, []).append(li)
            continue
        for a, da in partials.items():
            bar.setdefault(a, []).append(li * da)
        second.append((li, raw))
    for c, raw, partials in reversed(nodes):
        terms = bar.pop(c, None)
        if not terms:
            continue
        cb = b.bind(sp.Add(*terms))
        for a, da in partials.items():
            bar.setdefault(a, []).append(cb * da)
        second.append((cb, raw))
    # Σ_k w̄_k Σ_{a,b} ∂²r_k/∂a∂b ∇a ∇bᵀ on the lower triangle
    hess: dict = {}
    for cb, raw in second:
        args = list(raw)
        for ia, a in enumerate(args):
            for bb in args[ia:]:
                d2 = _diff(raw[a], bb)
                if d2 == 0:
                    continue
                w = b.bind(cb * d2)
                ga, gb = grad[a], grad[bb]
                if bb == a:
                    for j, gaj in ga.items():
                        for k, gak in ga.items():
                            if k <= j:
                                hess.setdefault((j, k), []).append(w * gaj * gak)
                    continue
                for j, gaj in ga.items():
                    for k, gbk in gb.items():
                        t = w * gaj * gbk
                        hess.setdefault((max(j, k), min(j, k)), []).append(2 * t if j == k else t)
    out = []
    for jk in sorted(hess):
        e = sp.Add(*hess[jk])
        if e != 0:
            out.append((jk, b.bind(e)))
    prog.hess = out
    return prog
