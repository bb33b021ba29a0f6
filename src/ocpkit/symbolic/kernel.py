"""Node-batched kernels of small SymPy expression sets: values, sparse Jacobian, λ-weighted Hessian.

A :class:`Function` is a list of m expressions ``y(V; P, D)`` in three kinds of plain symbols:
``V`` (n_v inputs that are differentiated), ``P`` (constants of a call, e.g. fixed parameters)
and ``D`` (per-row data, not differentiated, e.g. quadrature weights).  From it ocpkit derives

* the Jacobian pattern ``(rows, cols)`` of ∂y/∂V (structural non-zeros: derivatives that are not
  identically zero) and its entries;
* the pattern of the λ-weighted Hessian ``Σ_i λ_i ∇²_V y_i`` on the lower triangle
  (``rows ≥ cols``) and its entries, with λ one more per-row input.

A :class:`Library` puts several functions into one C source: for every function three routines
(values; values and Jacobian; Hessian), each a loop over the rows (nodes, bindings) inside C, the
straight-line program of :mod:`ocpkit.symbolic.derive` (SymPy's common-subexpression elimination,
then forward and reverse mode through its assignments: linear in the cse'd size, where
differentiating the written-out trees grows with their size), split into routines of at most
:data:`CHUNK_OPS` operations so that gcc's time per routine stays small (the lesson of
generating the whole multibody residual as one function).  The library is compiled through
:func:`ocpkit.cbuild.load_kernels` into the hash-keyed cache, and the generated source itself
(derivation, cse and printing take seconds for a mechanics model) is cached too, keyed by a
SHA-256 of the expressions' ``srepr``: a second build reads it back in milliseconds.  Without a C
compiler, or with ``$OCPKIT_NO_CKERNELS=1``, the same routines are ``sympy.lambdify``-ed to numpy,
vectorised over the rows, with a one-line warning (:func:`ocpkit.cbuild.optional_kernel`).

Calling convention of every routine (row-major arrays of float64, ``n`` rows)::

    V (n, ldv), columns ix[0 … n_v − 1]   the inputs V_k of row i are V[i·ldv + ix[k]]
    P (n_p,)                              the call's constants
    D (n, ldd)                            per-row data D_k = D[i·ldd + k]
    Y (n, m), J (n, nnz_J)                values; Jacobian entries in pattern order
    L (n, ldl), H (n, nnz_H)              multipliers λ_i = L[i·ldl + i]; Hessian entries
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import tempfile
import threading
import time
import warnings
from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from ..cbuild import BuildError, cache_root, ensure_cache_dir, kernels_disabled, load_kernels
from .cgen import CHUNK_OPS, GENERATOR, _PRELUDE, _Printer, _routine
from .derive import derive


_lock = threading.Lock()
_memo: dict[str, "Library"] = {}


@dataclass
class Function:
    """One expression set of a :class:`Library`.

    Parameters
    ----------
    name : str
        C identifier (letters, digits, ``_``), unique in its library.
    exprs : list of sympy.Expr, length m
    V, P, D : list of sympy.Symbol
        Differentiated inputs, call constants, per-row data (disjoint).
    hessian : bool
        Also derive the λ-weighted Hessian.
    """

    name: str
    exprs: list
    V: list
    P: list = field(default_factory=list)
    D: list = field(default_factory=list)
    hessian: bool = True


@dataclass
class Derived:
    """What a library knows of one of its functions after derivation (patterns, sizes)."""

    name: str
    m: int
    nv: int
    np_: int
    nd: int
    jrows: np.ndarray
    jcols: np.ndarray
    hrows: np.ndarray
    hcols: np.ndarray
    hessian: bool

    @property
    def nnz_j(self) -> int:
        return int(self.jrows.size)

    @property
    def nnz_h(self) -> int:
        return int(self.hrows.size)


def _symbols(prefix: str, n: int):
    import sympy as sp

    return [sp.Symbol(f"{prefix}{k}") for k in range(n)]


def _canonical(fn: Function):
    """The function with its symbols renamed ``v0…``, ``p0…``, ``d0…`` (the hash and the C
    names do not depend on what the author called them)."""
    V, P, D = _symbols("v", len(fn.V)), _symbols("p", len(fn.P)), _symbols("d", len(fn.D))
    if list(fn.V) == V and list(fn.P) == P and list(fn.D) == D:  # already canonical
        return list(fn.exprs), V, P, D
    sub = dict(zip(list(fn.V) + list(fn.P) + list(fn.D), V + P + D))
    exprs = [e.xreplace(sub) if hasattr(e, "xreplace") else e for e in fn.exprs]
    return exprs, V, P, D


def _derive(exprs, V, hessian: bool):
    """The values (in their overflow-free form), Jacobian entries ``[(i, j, ∂y_i/∂v_j)]`` and
    Hessian entries ``[((j, k), Σ_i λ_i ∂²y_i/∂v_j∂v_k)]`` (j ≥ k) in the inputs, λ the symbols
    ``l0…`` (the numpy fallback's expressions: :func:`ocpkit.symbolic.derive.derive`'s program with its assignments substituted)."""
    prog = derive(exprs, V, hessian)
    y, jac, hess = prog.expanded()
    return y, jac, hess, prog.lam


def library_key(lib: str, fns: Sequence[Function], canonical: list | None = None) -> str:
    """SHA-256 (32 hex digits) of a library's functions (their canonical expressions' ``srepr``,
    terms in SymPy's own argument order, which is deterministic and needs no sorting) and of
    what else shapes the generated code (:data:`GENERATOR`, :data:`CHUNK_OPS`)."""
    from sympy import srepr

    h = hashlib.sha256()
    h.update(f"ocpkit-symbolic {GENERATOR} {CHUNK_OPS} {lib}\n".encode())
    for fn, (exprs, V, P, D) in zip(fns, canonical if canonical is not None else [_canonical(f) for f in fns]):
        h.update(f"{fn.name} {len(V)} {len(P)} {len(D)} {fn.hessian}\n".encode())
        for e in exprs:
            h.update(srepr(e, order="none").encode())
            h.update(b"\n")
    return h.hexdigest()[:32]


def _source_path(lib: str, key: str) -> str:
    return os.path.join(cache_root(), "symbolic", f"{lib}-{key}.json")


def _read_cached(path: str) -> dict | None:
    try:
        with open(path) as fh:
            d = json.load(fh)
    except (OSError, ValueError):
        return None
    if not isinstance(d, dict) or not {"source", "cdef", "functions"} <= set(d):
        return None
    return d


def _write_cached(path: str, data: dict) -> None:
    folder = ensure_cache_dir(os.path.dirname(path))
    fd, tmp = tempfile.mkstemp(prefix=".sym-", dir=folder)
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(data, fh)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except OSError:
        try:
            os.unlink(tmp)
        except OSError:
            pass


def _c_name(what: str) -> str:
    """A C identifier and file-name prefix for ``what`` (e.g. ``component 'pendulum'`` →
    ``s_component_pendulum``)."""
    s = re.sub(r"_+", "_", re.sub(r"[^A-Za-z0-9_]", "_", what)).strip("_")
    return ("s_" + s)[:40]


def _generate(lib: str, fns: list[Function], canonical: list | None = None) -> tuple[str, str, list[dict]]:
    """C source, cffi cdef and per-function metadata (patterns) of a library."""
    printer = _Printer()
    src, cdef, meta = [_PRELUDE], [], []
    canonical = canonical if canonical is not None else [_canonical(f) for f in fns]
    for fn, (exprs, V, P, D) in zip(fns, canonical):
        prog = derive(exprs, V, fn.hessian)
        jac, hess, defs = prog.jac, prog.hess, prog.defs
        base = f"{lib}_{fn.name}"
        m, nj, nh = len(exprs), len(jac), len(hess)
        y_out = [("Y", i, e) for i, e in enumerate(prog.y)]
        j_out = [("J", k, d) for k, (_, _, d) in enumerate(jac)]
        s, c = _routine(f"{base}_y", y_out, ", double *Y, int64_t ldY", printer, defs)
        src.append(s)
        cdef += c
        s, c = _routine(f"{base}_yj", y_out + j_out, ", double *J, int64_t ldJ, double *Y, int64_t ldY", printer, defs)
        src.append(s)
        cdef += c
        if fn.hessian:
            h_out = [("H", k, e) for k, (_, e) in enumerate(hess)]
            s, c = _routine(f"{base}_h", h_out, ", const double *L, int64_t ldl, double *H, int64_t ldH", printer, defs)
            src.append(s)
            cdef += c
        meta.append(
            {
                "name": fn.name,
                "m": m,
                "nv": len(V),
                "np": len(P),
                "nd": len(D),
                "jrows": [int(i) for i, _, _ in jac],
                "jcols": [int(j) for _, j, _ in jac],
                "hrows": [int(j) for (j, _), _ in hess],
                "hcols": [int(k) for (_, k), _ in hess],
                "hessian": bool(fn.hessian),
                "nnz_j": nj,
                "nnz_h": nh,
            }
        )
    return "\n".join(src), "\n".join(cdef), meta


class Library:
    """Generated code of several :class:`Function` objects, compiled or as numpy.

    Build with :func:`library`; call :meth:`values`, :meth:`jacobian` and :meth:`hessian` by
    function name.

    Attributes
    ----------
    functions : dict str → Derived
        Patterns and sizes per function.
    compiled : bool
        Whether the C library is used (else numpy).
    timing : dict
        Seconds spent generating the source (0 when read from the cache) and compiling/loading.
    """

    def __init__(self, what: str, fns: Sequence[Function], key: str | None = None, canonical: list | None = None):
        self.what = what
        self.name = _c_name(what)
        fns = list(fns)
        self._fns = {f.name: f for f in fns}
        self._canon = canonical
        self.key = key if key is not None else library_key(self.name, fns)
        self.timing = {"generate": 0.0, "compile": 0.0}
        self._ffi: Any = None
        self._lib: Any = None
        self._np: dict[str, dict] = {}
        self.compiled = False
        cached = None if kernels_disabled() else _read_cached(_source_path(self.name, self.key))
        if cached is None:
            t0 = time.perf_counter()
            if kernels_disabled():
                meta = self._derive_only(fns)
                source = cdef = ""
            else:
                source, cdef, meta = _generate(self.name, fns, self._canon)
                _write_cached(
                    _source_path(self.name, self.key),
                    {"source": source, "cdef": cdef, "functions": meta, "what": what},
                )
            self.timing["generate"] = time.perf_counter() - t0
        else:
            source, cdef, meta = cached["source"], cached["cdef"], cached["functions"]
        self.functions = {
            d["name"]: Derived(
                d["name"],
                int(d["m"]),
                int(d["nv"]),
                int(d["np"]),
                int(d["nd"]),
                np.asarray(d["jrows"], np.int64),
                np.asarray(d["jcols"], np.int64),
                np.asarray(d["hrows"], np.int64),
                np.asarray(d["hcols"], np.int64),
                bool(d["hessian"]),
            )
            for d in meta
        }
        if not kernels_disabled():
            t0 = time.perf_counter()
            try:
                self._ffi, self._lib = load_kernels(self.name, source, cdef)
                self.compiled = True
                self._bind_calls()
            except BuildError as exc:  # pragma: no cover - depends on the machine
                warnings.warn(f"{what}: compiled kernel unavailable, using numpy ({exc})", stacklevel=3)
            self.timing["compile"] = time.perf_counter() - t0

    def _bind_calls(self) -> None:
        """Resolve, once, what every call needs from cffi: the C functions by (function, kind)
        and cffi's ``from_buffer`` with its array types (looked up by name on every call, this
        was most of the Python overhead of a small problem's callbacks; the C calls are the
        same)."""
        ffi = self._ffi
        self._from = getattr(ffi, "_backend", ffi).from_buffer
        self._tdouble, self._tint = ffi.typeof("double[]"), ffi.typeof("int32_t[]")
        self._null = ffi.NULL
        self._c = {
            (name, kind): getattr(self._lib, f"{self.name}_{name}_{kind}")
            for name, d in self.functions.items()
            for kind in ("y", "yj") + (("h",) if d.hessian else ())
        }

    def _dbl(self, a: np.ndarray):
        """A ``double *`` onto the C-contiguous float64 array ``a`` (NULL when empty)."""
        return self._from(self._tdouble, a, False) if a.size else self._null

    def __reduce__(self):
        return (library, (self.what, list(self._fns.values())))

    # -- numpy fallback ----------------------------------------------------------------------
    def _derive_only(self, fns: list[Function]) -> list[dict]:
        meta = []
        for fn in fns:
            exprs, V, P, D = _canonical(fn)
            y, jac, hess, lam = _derive(exprs, V, fn.hessian)
            self._np[fn.name] = {"exprs": y, "V": V, "P": P, "D": D, "jac": jac, "hess": hess, "lam": lam}
            meta.append(
                {
                    "name": fn.name,
                    "m": len(exprs),
                    "nv": len(V),
                    "np": len(P),
                    "nd": len(D),
                    "jrows": [i for i, _, _ in jac],
                    "jcols": [j for _, j, _ in jac],
                    "hrows": [j for (j, _), _ in hess],
                    "hcols": [k for (_, k), _ in hess],
                    "hessian": fn.hessian,
                }
            )
        return meta

    def _numpy(self, fname: str, kind: str):
        d = self._np.get(fname)
        if d is None:  # compiled build failed after the source was generated: derive now
            self._derive_only([self._fns[fname]])
            d = self._np[fname]
        key = f"fn_{kind}"
        if key not in d:
            import sympy as sp

            args = list(d["V"]) + list(d["P"]) + list(d["D"]) + (list(d["lam"]) if kind == "h" else [])
            if kind == "y":
                exprs = d["exprs"]
            elif kind == "j":
                exprs = [e for _, _, e in d["jac"]]
            else:
                exprs = [e for _, e in d["hess"]]
            if not exprs:
                d[key] = None
            else:
                d[key] = sp.lambdify(args, list(exprs), modules=[_NUMPY_FUNCS, "numpy"], cse=True)
        return d[key]

    def _np_eval(self, fname: str, kind: str, V, ix, P, D, L, width: int) -> np.ndarray:
        f = self._numpy(fname, kind)
        n = V.shape[0]
        if f is None:
            return np.zeros((n, width))
        cols = [V[:, int(k)] for k in ix]
        args = cols + [float(p) for p in P] + ([D[:, k] for k in range(D.shape[1])] if D is not None else [])
        if kind == "h":
            args += [L[:, k] for k in range(L.shape[1])]
        out = f(*args)
        return np.column_stack([np.broadcast_to(np.asarray(o, float), (n,)) for o in out]) if out else np.zeros((n, 0))

    # -- calls -----------------------------------------------------------------------------
    def _ptrs(self, V, ix, P, D):
        V = np.ascontiguousarray(V, dtype=np.float64)
        P = np.ascontiguousarray(P, dtype=np.float64)
        pv = self._from(self._tdouble, V, False)
        pp = self._dbl(P)
        if D is not None and D.size:
            D = np.ascontiguousarray(D, dtype=np.float64)
            pd, ldd = self._from(self._tdouble, D, False), D.shape[1]
        else:
            pd, ldd = self._null, 0
        return V, P, D, pv, pp, pd, ldd

    def _ix(self, ix: np.ndarray):
        return self._from(self._tint, ix, False)

    def values(
        self, fname: str, V: np.ndarray, ix: np.ndarray, P: np.ndarray, D: np.ndarray | None = None
    ) -> np.ndarray:
        """``y`` for every row: ``(n, m)``."""
        d = self.functions[fname]
        n = V.shape[0]
        if not self.compiled:
            return self._np_eval(fname, "y", V, ix, P, D, None, d.m)
        Y = np.empty((n, d.m))
        if n == 0 or d.m == 0:
            return Y
        V, P, D, pv, pp, pd, ldd = self._ptrs(V, ix, P, D)
        self._c[fname, "y"](n, pv, V.shape[1], self._ix(ix), pp, pd, ldd, self._from(self._tdouble, Y, False), d.m)
        return Y

    def jacobian(
        self, fname: str, V: np.ndarray, ix: np.ndarray, P: np.ndarray, D: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """``y (n, m)`` and the Jacobian entries ``(n, nnz_J)`` in pattern order."""
        d = self.functions[fname]
        n = V.shape[0]
        if not self.compiled:
            return (
                self._np_eval(fname, "y", V, ix, P, D, None, d.m),
                self._np_eval(fname, "j", V, ix, P, D, None, d.nnz_j),
            )
        Y = np.empty((n, d.m))
        J = np.empty((n, d.nnz_j))
        if n == 0:
            return Y, J
        V, P, D, pv, pp, pd, ldd = self._ptrs(V, ix, P, D)
        self._c[fname, "yj"](n, pv, V.shape[1], self._ix(ix), pp, pd, ldd, self._dbl(J), d.nnz_j, self._dbl(Y), d.m)
        return Y, J

    def hessian(
        self,
        fname: str,
        V: np.ndarray,
        ix: np.ndarray,
        P: np.ndarray,
        L: np.ndarray,
        D: np.ndarray | None = None,
    ) -> np.ndarray:
        """``Σ_i λ_i ∇²y_i`` on the lower-triangle pattern for every row: ``(n, nnz_H)``;
        ``L (n, m)`` holds the λ of every row."""
        d = self.functions[fname]
        if not d.hessian:
            raise ValueError(f"{self.what}: function {fname} was generated without second derivatives")
        n = V.shape[0]
        L = np.ascontiguousarray(L, dtype=np.float64)
        if L.shape != (n, d.m):
            raise ValueError(f"{self.what}: multipliers of shape {L.shape}; expected {(n, d.m)}")
        if not self.compiled:
            return self._np_eval(fname, "h", V, ix, P, D, L, d.nnz_h)
        H = np.empty((n, d.nnz_h))
        if n == 0 or d.nnz_h == 0:
            return np.zeros((n, d.nnz_h))
        V, P, D, pv, pp, pd, ldd = self._ptrs(V, ix, P, D)
        self._c[fname, "h"](
            n,
            pv,
            V.shape[1],
            self._ix(ix),
            pp,
            pd,
            ldd,
            self._from(self._tdouble, L, False),
            d.m,
            self._from(self._tdouble, H, False),
            d.nnz_h,
        )
        return H


def _np_ramp2(x):
    x = np.asarray(x, float)
    return np.where(x > 0.0, x * x, 0.0)


def _np_ramp(x):
    return np.where(np.asarray(x, float) > 0.0, x, 0.0)


def _np_step(x):
    return np.where(np.asarray(x, float) > 0.0, 1.0, 0.0)


def _np_logistic(x):
    from scipy.special import expit

    return expit(np.asarray(x, float))


_NUMPY_FUNCS = {
    "ramp2": _np_ramp2,
    "ramp": _np_ramp,
    "step": _np_step,
    "logistic": _np_logistic,
    "logaddexp": np.logaddexp,
}


def library(what: str, fns: Sequence[Function]) -> Library:
    """The :class:`Library` of ``fns`` (one per distinct content and process; ``what`` names it
    in warnings and in the cache file names)."""
    name = _c_name(what)
    fns = list(fns)
    canon = [_canonical(f) for f in fns]
    key = library_key(name, fns, canon)
    memo = key + ("-np" if kernels_disabled() else "")
    with _lock:
        lib = _memo.get(memo)
        if lib is None:
            lib = _memo[memo] = Library(what, fns, key, canon)
        return lib


def clear_cache() -> int:
    """Forget the libraries built in this process (the in-memory memo of :func:`library`); the
    next :func:`library` call of each content derives, generates and loads it again.  The files of
    the hash-keyed cache stay: for a cold build from scratch, also point ``$OCPKIT_CACHE`` at a
    fresh folder (as ``benchmarks/opty_gallery.py`` does per script).

    Returns
    -------
    int
        The number of libraries forgotten.
    """
    with _lock:
        n = len(_memo)
        _memo.clear()
        return n
