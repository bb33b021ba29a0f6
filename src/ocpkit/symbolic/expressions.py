"""What the symbolic layer reads in an author's SymPy expressions, and what it refuses.

Symbols (the conventions of ``sympy.physics.mechanics`` and of opty):

* a **state** or **control** is a function of time, ``theta = dynamicsymbols("theta")``
  (``theta(t)``), named like the model's variable;
* a **state derivative** is ``theta.diff(t)`` (``Derivative(theta(t), t)``, first order only);
* an **instance** ``theta(0)``, ``theta(duration)`` (a state or control at a time; terms only);
* **time** is the symbol ``t`` (``dynamicsymbols._t``), or the one given as ``time=``;
* every other plain symbol is a **parameter**: a fixed value given by the author, or (terms
  only) a parameter of the problem such as ``duration``.

Not differentiable where evaluated: ``Abs``, ``Max``/``Min``, ``sign``, ``Piecewise``,
``Heaviside``, ``floor``/``ceiling``/``frac``, ``Mod``, ``DiracDelta``, ``re``/``im``/``arg``
and relations are refused with a one-line :class:`SymbolicError` that names the element and a
smooth form to use instead.  :class:`ramp2` (max(x, 0)², continuously differentiable, the
one-sided quadratic of coordinate-limit penalties) is the one non-smooth primitive allowed: its
first derivative is continuous; its second derivative jumps at 0 (as the penalty's own does).

Overflow-free exponentials (:func:`stable_exp`, applied to every expression before it is
differentiated): ``log(exp(a) + exp(b) + …)`` — the smooth maximum, and minimum with a minus —
becomes :class:`logaddexp`, and ``1/(c + exp(z))`` (c > 0, the logistic switch) becomes
:class:`logistic`; their derivatives are logistic functions of differences of the arguments,
finite wherever the arguments are.  Written out, a steep smooth maximum
``log(exp(γa) + exp(γb))/γ`` overflows (eˣ is ∞ above x ≈ 709, and its derivatives' powers of
the sum sooner) where its value and slope are ordinary numbers; the rewritten one does not.
Authors may also write the two functions themselves.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import sympy as sp
from sympy.core.function import AppliedUndef

from ..errors import SymbolicError

__all__ = ["SymbolicError", "ramp2", "logistic", "logaddexp", "stable_exp", "check_smooth", "scan", "to_plain"]


class ramp2(sp.Function):
    """max(x, 0)²: zero for x ≤ 0, x² above; derivative 2·max(x, 0), continuous.

    The one-sided quadratic of limit penalties (e.g. K·ramp2(q − q_max) beyond a range).  Its
    second derivative 2·[x > 0] jumps at 0; the exact Hessian takes it as 0 at x = 0.
    """

    nargs = 1

    @classmethod
    def eval(cls, x):
        if x.is_Number:
            return sp.Max(x, 0) ** 2

    def fdiff(self, argindex=1):
        return 2 * ramp(self.args[0])


class ramp(sp.Function):
    """max(x, 0), the derivative of :class:`ramp2` / 2 (only as a derivative: not C¹)."""

    nargs = 1

    @classmethod
    def eval(cls, x):
        if x.is_Number:
            return sp.Max(x, 0)

    def fdiff(self, argindex=1):
        return step(self.args[0])


class step(sp.Function):
    """[x > 0] (0 at x = 0), the derivative of :class:`ramp` (only as a derivative)."""

    nargs = 1

    @classmethod
    def eval(cls, x):
        if x.is_Number:
            return sp.Integer(1) if x > 0 else sp.Integer(0)

    def fdiff(self, argindex=1):
        return sp.Integer(0)


class logistic(sp.Function):
    """σ(x) = 1/(1 + e^(−x)), evaluated without overflow; σ′(x) = σ(x)·σ(−x).

    The logistic switch of smooth steps and bounds: ``logistic(γ·(x − a))`` goes from 0 to 1
    around ``x = a`` with steepness γ.  Its C form branches on the sign of x so that the
    exponential never exceeds 1.
    """

    nargs = 1

    @classmethod
    def eval(cls, x):
        if x.is_Number:
            return 1 / (1 + sp.exp(-x))

    def fdiff(self, argindex=1):
        x = self.args[0]
        return logistic(x) * logistic(-x)


class logaddexp(sp.Function):
    """log(eᵃ + eᵇ), evaluated without overflow; ∂/∂a = σ(a − b), ∂/∂b = σ(b − a).

    The smooth maximum ``logaddexp(γa, γb)/γ`` (and minimum ``−logaddexp(−γa, −γb)/γ``) of a and
    b.  Its C form is max(a, b) + log1p(e^(−|a − b|)).
    """

    nargs = 2

    @classmethod
    def eval(cls, a, b):
        if a.is_Number and b.is_Number:
            return sp.log(sp.exp(a) + sp.exp(b))

    def fdiff(self, argindex=1):
        a, b = self.args
        return logistic(a - b) if argindex == 1 else logistic(b - a)


def _exponent(term):
    """``a`` with ``term == exp(a)`` (a positive number c counts as exp(log c), c·exp(a) as
    exp(a + log c)); None for any other term."""
    if isinstance(term, sp.exp):
        return term.args[0]
    if term.is_Number:
        return sp.log(term) if term.is_positive else None
    if term.is_Mul:
        c, rest = term.as_coeff_Mul()
        if c.is_positive and isinstance(rest, sp.exp):
            return rest.args[0] + sp.log(c)
    return None


def _stable_node(e):
    """One node's rewrite (its arguments already rewritten): see :func:`stable_exp`."""
    if isinstance(e, sp.log):
        terms = sp.Add.make_args(e.args[0])
        if len(terms) >= 2 and any(t.has(sp.exp) for t in terms):
            ex = [_exponent(t) for t in terms]
            if all(a is not None for a in ex):
                out = ex[0]
                for a in ex[1:]:
                    out = logaddexp(out, a)
                return out
    elif isinstance(e, sp.Pow) and e.exp == -1 and e.base.is_Add:
        terms = e.base.args
        if len(terms) == 2:
            c, z = (terms[0], terms[1]) if terms[0].is_Number else (terms[1], terms[0])
            a = _exponent(z) if z.has(sp.exp) else None
            if c.is_Number and c.is_positive and a is not None:
                # 1/(c + e^a) = (1/c)·σ(log c − a)
                return logistic(sp.log(c) - a) / c
    return e


def stable_exp(e):
    """``e`` with its overflow-prone exponentials in overflow-free form.

    ``log(Σ_k c_k·exp(a_k))`` (two or more terms, each an exponential with a positive factor
    c_k or a positive number) → nested :class:`logaddexp` of ``a_k + log c_k``;
    ``1/(c + k·exp(z))`` (c, k > 0) → ``logistic(log c − log k − z)/c``.  (SymPy writes
    ``exp(400.0*(1 - q))`` as ``5.2e173*exp(-400.0*q)``: the factors are taken apart again.)  The values are the same functions
    (to rounding); every other node is left as it is.

    Parameters
    ----------
    e : sympy.Expr

    Returns
    -------
    sympy.Expr
    """
    if not e.has(sp.exp):
        return e
    memo: dict = {}

    def walk(x):
        got = memo.get(x)
        if got is not None:
            return got
        if x.args:
            args = tuple(walk(a) for a in x.args)
            y = x.func(*args) if args != x.args else x
            y = _stable_node(y)
        else:
            y = x
        memo[x] = y
        return y

    return walk(e)


_SMOOTH_ABS = "sqrt(x**2 + eps**2) (eps small, e.g. 1e-3 of x's scale)"
_HINTS: list[tuple[type, str]] = [
    (sp.Abs, f"Abs is not differentiable at 0; use {_SMOOTH_ABS}"),
    (
        sp.Max,
        "Max is not differentiable where its arguments are equal; use (a + b + sqrt((a - b)**2 + eps**2))/2, "
        "or ocpkit.plugin.ramp2(x) for max(x, 0)**2",
    ),
    (
        sp.Min,
        "Min is not differentiable where its arguments are equal; use (a + b - sqrt((a - b)**2 + eps**2))/2, "
        "or ocpkit.plugin.ramp2(-x) for min(x, 0)**2",
    ),
    (sp.sign, "sign is not differentiable at 0; use x/sqrt(x**2 + eps**2) or tanh(x/eps)"),
    (sp.Heaviside, "Heaviside is not differentiable at 0; use (1 + tanh(x/eps))/2"),
    (
        sp.Piecewise,
        "Piecewise has no derivative at its breaks; blend the pieces smoothly, e.g. with (1 + tanh(x/eps))/2, "
        "or use ocpkit.plugin.ramp2(x) for a one-sided quadratic",
    ),
    (sp.DiracDelta, "DiracDelta is not a function that can be evaluated; smooth it (e.g. a narrow Gaussian)"),
    (sp.floor, "floor is not differentiable; keep integer arithmetic out of the expressions"),
    (sp.ceiling, "ceiling is not differentiable; keep integer arithmetic out of the expressions"),
    (sp.frac, "frac is not differentiable; keep integer arithmetic out of the expressions"),
    (sp.Mod, "Mod is not differentiable; keep modular arithmetic out of the expressions"),
    (sp.re, "re is not differentiable (complex); the variables are real"),
    (sp.im, "im is not differentiable (complex); the variables are real"),
    (sp.arg, "arg is not differentiable (complex); the variables are real"),
    (sp.conjugate, "conjugate is not differentiable (complex); the variables are real"),
    (ramp, "ramp (max(x, 0)) is not differentiable at 0; use ocpkit.plugin.ramp2 or a smooth form"),
    (step, "step is not differentiable at 0; use (1 + tanh(x/eps))/2"),
]


_CLASSES = tuple(c for c, _ in _HINTS)


def _short(e, n: int = 60) -> str:
    s = str(e)
    return s if len(s) <= n else s[: n - 1] + "…"


def as_expr(e, what: str):
    """``e`` as a SymPy expression (numbers allowed), else a :class:`SymbolicError`."""
    if isinstance(e, (int, float)) and not isinstance(e, bool):
        return sp.Float(e) if isinstance(e, float) else sp.Integer(e)
    if isinstance(e, sp.MatrixBase):
        raise SymbolicError(f"{what}: a matrix of shape {e.shape}, expected one scalar expression")
    if not isinstance(e, sp.Expr):
        raise SymbolicError(f"{what}: {type(e).__name__} {_short(e)!r} is not a SymPy expression")
    return e


def check_smooth(e, what: str) -> None:
    """Refuse an expression with a non-differentiable element (one line naming it)."""
    found = e.atoms(*_CLASSES) if e.has(*_CLASSES) else set()
    for cls, hint in _HINTS:
        hit = [a for a in found if isinstance(a, cls)]
        if hit:
            raise SymbolicError(f"{what}: {_short(hit[0])} — {hint}")
    rel = e.atoms(sp.core.relational.Relational)
    if rel:
        raise SymbolicError(f"{what}: the relation {_short(next(iter(rel)))} is not differentiable; use a smooth form")
    for bad in (sp.nan, sp.zoo, sp.oo, -sp.oo):
        if e.has(bad):
            raise SymbolicError(f"{what}: the expression contains {bad} (not finite)")


@dataclass
class Scan:
    """The symbols of a set of expressions, by kind (see the module notes)."""

    now: set[str] = field(default_factory=set)  # f(t): states or controls at the current point
    deriv: set[str] = field(default_factory=set)  # Derivative(f(t), t)
    instances: list[tuple[str, object]] = field(default_factory=list)  # f(time expression)
    symbols: set = field(default_factory=set)  # plain symbols (parameters, time)
    uses_time: bool = False


def scan(e, time, what: str, scan_into: Scan | None = None) -> Scan:
    """Classify the symbols of ``e`` (states, derivatives, instances, parameters, time)."""
    out = scan_into if scan_into is not None else Scan()
    for d in e.atoms(sp.Derivative):
        f = d.expr
        if not isinstance(f, AppliedUndef) or f.args != (time,):
            raise SymbolicError(
                f"{what}: {_short(d)} — only time derivatives of states, written x.diff({time}), are supported"
            )
        if len(d.variable_count) != 1 or d.variable_count[0][0] != time or d.variable_count[0][1] != 1:
            raise SymbolicError(
                f"{what}: {_short(d)} — only first time derivatives are state derivatives; "
                "introduce a state for the velocity (x.diff(t) - v) and use v.diff(t)"
            )
        out.deriv.add(f.func.__name__)
    rest = e.xreplace({d: sp.Dummy() for d in e.atoms(sp.Derivative)})
    funcs = rest.atoms(AppliedUndef)
    for f in funcs:
        name = f.func.__name__
        if len(f.args) != 1:
            raise SymbolicError(f"{what}: {_short(f)} — a variable is a function of time only")
        if f.args[0] == time:
            out.now.add(name)
        else:
            if f.args[0].has(AppliedUndef) or f.args[0].has(sp.Derivative) or f.args[0].has(time):
                raise SymbolicError(
                    f"{what}: {_short(f)} — an instance time is a number or an expression in parameters (duration), not in variables or time"
                )
            out.instances.append((name, f.args[0]))
            out.symbols |= {s for s in f.args[0].free_symbols if s != time}
    plain = rest.xreplace({f: sp.Dummy() for f in funcs})
    for s in plain.free_symbols:
        if isinstance(s, sp.Dummy):
            continue
        if s == time:
            out.uses_time = True
        else:
            out.symbols.add(s)
    return out


def symbol_name(s) -> str:
    """The variable name a symbol or a function of time stands for."""
    if isinstance(s, AppliedUndef):
        return s.func.__name__
    if isinstance(s, sp.Symbol):
        return s.name
    if isinstance(s, str):
        return s
    raise SymbolicError(f"{_short(s)!r} is not a symbol, a function of time or a name")


def fixed_parameters(values, what: str) -> dict[str, float]:
    """``{symbol or name: value}`` → ``{name: float}`` (one-line error for a non-number)."""
    out: dict[str, float] = {}
    for k, v in dict(values or {}).items():
        name = symbol_name(k)
        try:
            out[name] = float(v)
        except (TypeError, ValueError):
            raise SymbolicError(f"{what}: parameter {name!r} = {_short(v)!r} is not a number") from None
    return out


def to_plain(e, time, now: dict, deriv: dict, params: dict, instances: dict | None = None, time_value=None):
    """``e`` in plain symbols: ``x.diff(t)`` → ``deriv[name]``, ``x(t)`` → ``now[name]``,
    ``x(τ)`` → ``instances[(name, τ)]``, a parameter symbol → ``params[name]`` (a symbol or an
    expression), the time → ``time_value`` (matched by name, so symbols with other assumptions
    match too)."""
    rep = {d: deriv[d.expr.func.__name__] for d in e.atoms(sp.Derivative)}
    e = e.xreplace(rep) if rep else e
    rep = {}
    for f in e.atoms(AppliedUndef):
        n = f.func.__name__
        rep[f] = now[n] if f.args == (time,) else (instances or {})[(n, f.args[0])]
    e = e.xreplace(rep) if rep else e
    rep = {}
    for s in e.free_symbols:
        if s == time:
            if time_value is not None:
                rep[s] = time_value
        elif s.name in params:
            rep[s] = params[s.name]
    return e.xreplace(rep) if rep else e
