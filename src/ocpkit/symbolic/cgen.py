"""C source of the symbolic layer's kernels: SymPy's C99 printer with ocpkit's smooth functions,
and one routine per derived function, node-batched (the node loop inside C), its common
subexpressions eliminated and long routines split (:data:`CHUNK_OPS`)."""

from __future__ import annotations

import re
from typing import Any

#: version of the generated code (part of every cache key)
GENERATOR = "4"
#: upper bound on the operations (SymPy's ``count_ops`` after cse) of one generated C routine
CHUNK_OPS = 3000


class _Printer:
    """SymPy's C99 printer with small integer powers as products and ocpkit's functions."""

    p: Any

    def __init__(self):
        from sympy.printing.c import C99CodePrinter

        outer = self

        class P(C99CodePrinter):
            def _print_Pow(self, expr):
                b, e = expr.base, expr.exp
                if e.is_Integer and 2 <= abs(int(e)) <= 8:
                    base = self._print(b)
                    prod = "*".join([f"({base})"] * abs(int(e)))
                    return f"({prod})" if int(e) > 0 else f"(1.0/({prod}))"
                return super()._print_Pow(expr)

            def _print_ramp2(self, expr):
                return f"ocp_ramp2({self._print(expr.args[0])})"

            def _print_ramp(self, expr):
                return f"ocp_ramp({self._print(expr.args[0])})"

            def _print_step(self, expr):
                return f"ocp_step({self._print(expr.args[0])})"

            def _print_logistic(self, expr):
                return f"ocp_logistic({self._print(expr.args[0])})"

            def _print_logaddexp(self, expr):
                return f"ocp_logaddexp({self._print(expr.args[0])}, {self._print(expr.args[1])})"

        outer.p = P({"strict": False})

    def __call__(self, e) -> str:
        return self.p.doprint(e)


_PRELUDE = r"""
#include <math.h>
#include <stdint.h>
static inline double ocp_ramp2(double x) { return x > 0.0 ? x * x : 0.0; }
static inline double ocp_ramp(double x) { return x > 0.0 ? x : 0.0; }
static inline double ocp_step(double x) { return x > 0.0 ? 1.0 : 0.0; }
static inline double ocp_logistic(double x)
{
    if (x >= 0.0) return 1.0 / (1.0 + exp(-x));
    const double e = exp(x);
    return e / (1.0 + e);
}
static inline double ocp_logaddexp(double a, double b)
{
    const double m = a > b ? a : b;
    return m + log1p(exp(-fabs(a - b)));
}
"""

_ARGS = "int64_t n, const double *V, int64_t ldv, const int32_t *ix, const double *P, const double *D, int64_t ldd"


def _nops(e) -> int:
    """Operations of an expression (its tree's inner nodes, an n-ary one counted n − 1 times):
    the size measure of the chunks, linear in the tree (``count_ops`` is far slower)."""
    n, stack = 0, [e]
    while stack:
        x = stack.pop()
        args = x.args
        if args:
            n += max(len(args) - 1, 1)
            stack.extend(args)
    return n


def _routine(
    name: str, outs: list[tuple[str, int, object]], extra_args: str, printer, defs: list | None = None
) -> tuple[str, list[str]]:
    """C of the routine ``name``: a row loop computing ``outs`` = [(array, position, expr)] from
    the assignments ``defs`` [(symbol, expr)] (in order; each chunk evaluates those its outputs
    need), split into static chunk routines of at most :data:`CHUNK_OPS` operations each."""
    defs = list(defs or [])
    where = {s: k for k, (s, _) in enumerate(defs)}
    size = [_nops(e) + 1 for _, e in defs]
    uses = [[where[a] for a in e.free_symbols if a in where] for _, e in defs]

    def closure(e, have: set) -> list[int]:
        """The assignments ``e`` needs that are not in ``have`` (indices)."""
        new: list[int] = []
        seen: set[int] = set()
        stack = [where[a] for a in e.free_symbols if a in where]
        while stack:
            k = stack.pop()
            if k in have or k in seen:
                continue
            seen.add(k)
            new.append(k)
            stack.extend(uses[k])
        return new

    chunks: list[tuple[list, set]] = [([], set())]
    total = 0
    for o in outs:
        new = closure(o[2], chunks[-1][1])
        c = _nops(o[2]) + 1 + sum(size[k] for k in new)
        if chunks[-1][0] and total + c > CHUNK_OPS:
            chunks.append(([], set()))
            new = closure(o[2], chunks[-1][1])
            c = _nops(o[2]) + 1 + sum(size[k] for k in new)
            total = 0
        chunks[-1][0].append(o)
        chunks[-1][1].update(new)
        total += c
    body_parts, calls = [], []
    for ci, (chunk, need) in enumerate(chunks):
        if not chunk:
            continue
        arrays = sorted({a for a, _, _ in chunk})
        order = sorted(need)
        used = set()
        for k in order:
            used |= defs[k][1].free_symbols
        for _, _, e in chunk:
            used |= e.free_symbols
        lines = []
        for s in sorted({str(u) for u in used if u not in where}, key=_natural):
            kind, k = s[0], s[1:]
            if kind == "v":
                lines.append(f"        const double {s} = Vi[ix[{k}]];")
            elif kind == "p":
                lines.append(f"        const double {s} = P[{k}];")
            elif kind == "d":
                lines.append(f"        const double {s} = Di[{k}];")
            elif kind == "l":
                lines.append(f"        const double {s} = Li[{k}];")
        for k in order:
            sym, r = defs[k]
            lines.append(f"        const double {sym} = {printer(r)};")
        for arr, k, r in chunk:
            lines.append(f"        {arr}i[{k}] = {printer(r)};")
        cname = f"{name}_c{ci}"
        ptrs = "\n".join(
            [
                "        const double *Vi = V + i * ldv;",
                "        const double *Di = D ? D + i * ldd : 0;",
                "        (void)Di;",
            ]
            + (["        const double *Li = L + i * ldl;"] if "L" in extra_args else [])
            + [f"        double *{a}i = {a} + i * ld{a};" for a in arrays]
        )
        body_parts.append(
            f"static void {cname}({_ARGS}{extra_args})\n{{\n    for (int64_t i = 0; i < n; ++i) {{\n"
            + ptrs
            + "\n"
            + "\n".join(lines)
            + "\n    }\n}\n"
        )
        calls.append(f"    {cname}(n, V, ldv, ix, P, D, ldd{_call_args(extra_args)});")
    public = f"void {name}({_ARGS}{extra_args})\n{{\n" + "\n".join(calls) + "\n}\n"
    return "\n".join(body_parts) + public, [f"void {name}({_ARGS}{extra_args});"]


def _call_args(extra_args: str) -> str:
    names = re.findall(r"(\w+)\s*(?:,|$)", extra_args)
    return "".join(f", {a}" for a in names)


def _natural(s: str):
    return (s[0], int(s[1:]) if s[1:].isdigit() else 0)
