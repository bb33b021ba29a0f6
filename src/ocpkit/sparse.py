"""Sparse-pattern utilities for batched Jacobians.

A batched sparse Jacobian is a fixed pattern ``(rows, cols)`` (int arrays of length ``nnz``)
together with values of shape ``(n_nodes, nnz)``.  Patterns are declared once; values are
computed per call for all nodes at once.  The helpers here merge patterns, scatter values into
merged patterns and multiply batched sparse matrices (chain rule) without Python loops over
nodes or entries.

The per-call work of :class:`Merger` and :class:`Product` (scatter-add and
gather-multiply-scatter over fixed index plans) runs in a small compiled C kernel (see
:mod:`ocpkit.cbuild`; built once into the cache) with the node loop outside and the entry loop
inside, on node-major ``(n, nnz)`` arrays.  Without a C compiler (or with
``$OCPKIT_NO_CKERNELS`` set) the same plans are applied with numpy; both give the same sums in
the same order.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from .cbuild import BuildError, kernels_disabled, load_kernels

_KERNEL_SOURCE = r"""
#include <math.h>
#include <stdint.h>

/* out[i*ldo + map[k]] += in[i*ldi + k]  for nodes i < n and entries k < m (in must not alias out) */
void ocp_scatter_add(int64_t n, int64_t m, const double *restrict in, int64_t ldi,
                     const int32_t *restrict map, double *restrict out, int64_t ldo)
{
    for (int64_t i = 0; i < n; ++i) {
        const double *restrict a = in + i * ldi;
        double *restrict o = out + i * ldo;
        for (int64_t k = 0; k < m; ++k)
            o[map[k]] += a[k];
    }
}

/* C[i*ldc + pos[p]] += A[i*lda + ia[p]] * B[i*ldb + ib[p]]  for nodes i < n and pairs p < np
   (A and B must not alias C) */
void ocp_product_add(int64_t n, int64_t np, const int32_t *restrict ia, const int32_t *restrict ib,
                     const int32_t *restrict pos, const double *restrict A, int64_t lda,
                     const double *restrict B, int64_t ldb, double *restrict C, int64_t ldc)
{
    for (int64_t i = 0; i < n; ++i) {
        const double *restrict a = A + i * lda, *restrict b = B + i * ldb;
        double *restrict c = C + i * ldc;
        for (int64_t p = 0; p < np; ++p)
            c[pos[p]] += a[ia[p]] * b[ib[p]];
    }
}

/* The same sum when the B entries of every A entry form one contiguous run (B sorted by row):
   A entry e pairs with B entries bstart[e] … bstart[e]+count[e]-1, pairs in the order of e. */
void ocp_product_runs_add(int64_t n, int64_t na, const int32_t *restrict bstart,
                          const int32_t *restrict count, const int32_t *restrict pos,
                          const double *restrict A, int64_t lda, const double *restrict B,
                          int64_t ldb, double *restrict C, int64_t ldc)
{
    for (int64_t i = 0; i < n; ++i) {
        const double *restrict a = A + i * lda, *restrict b = B + i * ldb;
        double *restrict c = C + i * ldc;
        const int32_t *restrict ps = pos;
        for (int64_t e = 0; e < na; ++e) {
            const int32_t cnt = count[e];
            const double av = a[e];
            const double *restrict bb = b + bstart[e];
            for (int32_t k = 0; k < cnt; ++k)
                c[ps[k]] += av * bb[k];
            ps += cnt;
        }
    }
}/* One fused assembly: for every node i, the ops in order (see ocpkit.sparse.Assembly).
   Row of slot s at node i: base[s] + i * ld[s] (ld 0: a scratch row reused at every node);
   an op whose source slot is NULL is skipped.
   kind 0: dst[0:m] = 0;  1: dst[i0[k]] += a[k];  2: runs dst[i2[..]] += a[e] * b[i0[e] + k]
   (k < i1[e]);  3: pairs dst[i2[p]] += a[i0[p]] * b[i1[p]];  4: the runs of kind 2 in groups
   i1[4g..4g+3] = (first run e0, runs ne, length cnt, offset in i2) of consecutive runs with the
   same destinations (all distinct): a destination gets its products in run order (the same
   additions in the same order as kind 2) with fewer loads and stores. */
typedef struct { int32_t kind, m, dst, a, b; const int32_t *i0, *i1, *i2; } ocp_op;

/* x * y + z as the compiler contracts `c += a * b` in the loops above: fused where the target
   has FMA (kind 4 must give kind 2's sums bit for bit) */
#ifdef __FMA__
#define OCP_MADD(x, y, z) fma((x), (y), (z))
#else
#define OCP_MADD(x, y, z) ((z) + (x) * (y))
#endif

void ocp_assemble(int64_t n, int64_t nops, const ocp_op *ops, double *const *base, const int64_t *ld)
{
    for (int64_t i = 0; i < n; ++i) {
        for (int64_t o = 0; o < nops; ++o) {
            const ocp_op *op = ops + o;
            double *restrict c = base[op->dst] + i * ld[op->dst];
            if (op->kind == 0) {
                for (int32_t k = 0; k < op->m; ++k) c[k] = 0.0;
                continue;
            }
            if (!base[op->a]) continue;
            const double *restrict a = base[op->a] + i * ld[op->a];
            if (op->kind == 1) {
                const int32_t *restrict map = op->i0;
                for (int32_t k = 0; k < op->m; ++k) c[map[k]] += a[k];
                continue;
            }
            if (!base[op->b]) continue;
            const double *restrict b = base[op->b] + i * ld[op->b];
            if (op->kind == 2) {
                const int32_t *restrict ps = op->i2;
                for (int32_t e = 0; e < op->m; ++e) {
                    const int32_t cnt = op->i1[e];
                    const double av = a[e];
                    const double *restrict bb = b + op->i0[e];
                    for (int32_t k = 0; k < cnt; ++k)
                        c[ps[k]] += av * bb[k];
                    ps += cnt;
                }
            } else if (op->kind == 4) {
                const int32_t *restrict g = op->i1, *restrict bs = op->i0;
                for (int32_t q = 0; q < op->m; ++q, g += 4) {
                    const int32_t e0 = g[0], ne = g[1], cnt = g[2];
                    const int32_t *restrict ps = op->i2 + g[3];
                    /* runs four at a time, then one at a time: every destination still gets
                       the products in run order */
                    int32_t j = 0;
                    for (; j + 4 <= ne; j += 4) {
                        const double a0 = a[e0 + j], a1 = a[e0 + j + 1], a2 = a[e0 + j + 2], a3 = a[e0 + j + 3];
                        const double *restrict b0 = b + bs[e0 + j], *restrict b1 = b + bs[e0 + j + 1];
                        const double *restrict b2 = b + bs[e0 + j + 2], *restrict b3 = b + bs[e0 + j + 3];
                        for (int32_t k = 0; k < cnt; ++k) {
                            double acc = c[ps[k]];
                            acc = OCP_MADD(a0, b0[k], acc);
                            acc = OCP_MADD(a1, b1[k], acc);
                            acc = OCP_MADD(a2, b2[k], acc);
                            c[ps[k]] = OCP_MADD(a3, b3[k], acc);
                        }
                    }
                    for (; j < ne; ++j) {
                        const double a0 = a[e0 + j], *restrict b0 = b + bs[e0 + j];
                        for (int32_t k = 0; k < cnt; ++k) c[ps[k]] = OCP_MADD(a0, b0[k], c[ps[k]]);
                    }
                }
            } else {
                const int32_t *restrict ia = op->i0, *restrict ib = op->i1, *restrict pos = op->i2;
                for (int32_t p = 0; p < op->m; ++p)
                    c[pos[p]] += a[ia[p]] * b[ib[p]];
            }
        }
    }
}
"""

_KERNEL_CDEF = """
void ocp_scatter_add(int64_t n, int64_t m, const double *in, int64_t ldi,
                     const int32_t *map, double *out, int64_t ldo);
void ocp_product_add(int64_t n, int64_t np, const int32_t *ia, const int32_t *ib,
                     const int32_t *pos, const double *A, int64_t lda, const double *B,
                     int64_t ldb, double *C, int64_t ldc);
void ocp_product_runs_add(int64_t n, int64_t na, const int32_t *bstart, const int32_t *count,
                          const int32_t *pos, const double *A, int64_t lda, const double *B,
                          int64_t ldb, double *C, int64_t ldc);
typedef struct { int32_t kind, m, dst, a, b; const int32_t *i0, *i1, *i2; } ocp_op;
void ocp_assemble(int64_t n, int64_t nops, const ocp_op *ops, double *const *base, const int64_t *ld);
"""

_kernels_state: list = []  # [] = not tried yet; [None] = unavailable; [(ffi, lib)]


def _kernels():
    """The compiled sparse kernels ``(ffi, lib)``, or None (numpy fallback)."""
    if not _kernels_state:
        k = None
        if not kernels_disabled():
            try:
                k = load_kernels("ocpsparse", _KERNEL_SOURCE, _KERNEL_CDEF)
            except BuildError as exc:  # pragma: no cover - depends on the machine
                warnings.warn(f"ocpkit.sparse: C kernels unavailable, using numpy ({exc})")
        _kernels_state.append(k)
    return _kernels_state[0]


def _rows(ffi, a: np.ndarray):
    """Pointer and row stride (in elements) of a 2-D float64 array with contiguous rows."""
    if (
        a.dtype != np.float64
        or a.ndim != 2
        or (a.shape[1] > 1 and a.strides[1] != 8)
        or a.strides[0] % 8
        or a.strides[0] < 0
    ):
        a = np.ascontiguousarray(a, dtype=np.float64).reshape(a.shape[0], -1)
    if a.flags.c_contiguous:
        return ffi.from_buffer("double[]", a), a.strides[0] // 8, a
    # a view with contiguous rows further apart than its width (a column block of a wider
    # array): its first element; the caller keeps ``a`` alive
    return ffi.cast("double *", a.ctypes.data), a.strides[0] // 8, a


def _index(ffi, a: np.ndarray):
    if a.dtype != np.int32 or not a.flags.c_contiguous:
        raise TypeError("sparse kernels take C-contiguous int32 index arrays (see index_array)")
    return ffi.from_buffer("int32_t[]", a)


def index_array(a) -> np.ndarray:
    """An index plan as the kernels take it: C-contiguous int32 (checked to fit)."""
    a = np.asarray(a)
    if a.size and (a.min() < 0 or a.max() > np.iinfo(np.int32).max):
        raise ValueError("index plan entry outside the int32 range")
    return np.ascontiguousarray(a, dtype=np.int32)


def scatter_add(out: np.ndarray, map_: np.ndarray, values: np.ndarray) -> None:
    """``out[:, map_] += values`` with repeated ``map_`` entries summed (in entry order).

    Parameters
    ----------
    out : ndarray, shape (n, nout), float64, C-contiguous rows; updated in place
    map_ : ndarray of int32 (see :func:`index_array`), shape (m,)
        Output column of each value column (entries in ``0 … nout-1``).
    values : ndarray, shape (n, m)
    """
    if map_.size == 0 or out.shape[0] == 0:
        return
    k = _kernels()
    if k is None:
        # numpy's stubs do not allow a tuple index in ufunc.at; numpy does
        np.add.at(out, (slice(None), map_), values)  # type: ignore[arg-type]
        return
    ffi, lib = k
    pv, ldv, _keep = _rows(ffi, values)
    po, ldo, o = _rows(ffi, out)
    if o is not out:
        raise ValueError("scatter_add: out must be float64 with contiguous rows")
    lib.ocp_scatter_add(out.shape[0], map_.size, pv, ldv, _index(ffi, map_), po, ldo)


def product_add(
    out: np.ndarray,
    pos: np.ndarray,
    ia: np.ndarray,
    ib: np.ndarray,
    a_vals: np.ndarray,
    b_vals: np.ndarray,
    runs: tuple | None = None,
) -> None:
    """``out[:, pos[p]] += a_vals[:, ia[p]] * b_vals[:, ib[p]]`` for all pairs p (in order).

    Parameters
    ----------
    out : ndarray, shape (n, nout), float64, C-contiguous rows; updated in place
    pos, ia, ib : ndarray of int32 (see :func:`index_array`), shape (npairs,)
    a_vals : ndarray, shape (n, nA)
    b_vals : ndarray, shape (n, nB)
    runs : (bstart, count), optional
        int32 arrays ``(nA,)`` when the pairs are ``A`` entry by ``A`` entry (``ia`` sorted,
        covering all ``nA`` entries) and each entry's ``ib`` is the contiguous run
        ``bstart[e] … bstart[e] + count[e] - 1`` (see :attr:`Product.runs`); the kernel then
        reads no ``ia``/``ib``.  Same sums in the same order.
    """
    if pos.size == 0 or out.shape[0] == 0:
        return
    k = _kernels()
    if k is None:
        # numpy's stubs do not allow a tuple index in ufunc.at; numpy does
        np.add.at(out, (slice(None), pos), a_vals[:, ia] * b_vals[:, ib])  # type: ignore[arg-type]
        return
    ffi, lib = k
    pa, lda, _ka = _rows(ffi, a_vals)
    pb, ldb, _kb = _rows(ffi, b_vals)
    po, ldo, o = _rows(ffi, out)
    if o is not out:
        raise ValueError("product_add: out must be float64 with contiguous rows")
    if runs is not None:
        bstart, count = runs
        if bstart.size != a_vals.shape[1]:
            raise ValueError("product_add: runs must cover every A entry")
        lib.ocp_product_runs_add(
            out.shape[0],
            bstart.size,
            _index(ffi, bstart),
            _index(ffi, count),
            _index(ffi, pos),
            pa,
            lda,
            pb,
            ldb,
            po,
            ldo,
        )
        return
    lib.ocp_product_add(
        out.shape[0], pos.size, _index(ffi, ia), _index(ffi, ib), _index(ffi, pos), pa, lda, pb, ldb, po, ldo
    )


@dataclass(frozen=True)
class Pattern:
    """Sparsity pattern of an ``(nrows, ncols)`` matrix: structural non-zeros ``(rows, cols)``."""

    rows: np.ndarray
    cols: np.ndarray
    shape: tuple[int, int]

    def __post_init__(self) -> None:
        r = np.asarray(self.rows, dtype=np.int64).ravel()
        c = np.asarray(self.cols, dtype=np.int64).ravel()
        if r.shape != c.shape:
            raise ValueError("pattern rows and cols differ in length")
        if r.size and (r.min() < 0 or r.max() >= self.shape[0] or c.min() < 0 or c.max() >= self.shape[1]):
            raise ValueError(f"pattern entry outside matrix shape {self.shape}")
        object.__setattr__(self, "rows", r)
        object.__setattr__(self, "cols", c)

    @property
    def nnz(self) -> int:
        return int(self.rows.size)

    def keys(self) -> np.ndarray:
        """Linear (row-major) keys of the entries, shape ``(nnz,)``."""
        return self.rows * self.shape[1] + self.cols

    def is_unique(self) -> bool:
        return np.unique(self.keys()).size == self.nnz

    def to_csr(self, values: np.ndarray) -> sp.csr_matrix:
        """One node's values ``(nnz,)`` as a CSR matrix (duplicates summed)."""
        return sp.csr_matrix((np.asarray(values, float), (self.rows, self.cols)), shape=self.shape)

    @staticmethod
    def dense(nrows: int, ncols: int) -> "Pattern":
        r, c = np.divmod(np.arange(nrows * ncols), ncols)
        return Pattern(r, c, (nrows, ncols))

    @staticmethod
    def empty(nrows: int, ncols: int) -> "Pattern":
        return Pattern(np.zeros(0, int), np.zeros(0, int), (nrows, ncols))


class Merger:
    """Scatter the values of several patterns into their (sorted, unique) union.

    Parameters
    ----------
    patterns : list of Pattern
        All with the same shape. Entries may repeat across and within patterns; repeated
        entries are summed.
    """

    def __init__(self, patterns: list[Pattern]):
        if not patterns:
            raise ValueError("Merger needs at least one pattern")
        shape = patterns[0].shape
        keys = [p.keys() for p in patterns]
        allk = np.concatenate(keys) if keys else np.zeros(0, int)
        uniq, inv = np.unique(allk, return_inverse=True)
        self.pattern = Pattern(uniq // shape[1], uniq % shape[1], shape)
        offs = np.cumsum([0] + [k.size for k in keys])
        self._maps = [index_array(inv[offs[i] : offs[i + 1]]) for i in range(len(patterns))]
        # A piece whose entries are unique can be added with fancy indexing; otherwise np.add.at.
        self._unique = [np.unique(m).size == m.size for m in self._maps]

    @property
    def maps(self) -> list[np.ndarray]:
        """Per input pattern, the union entry of each of its entries (int32, ``(nnz_i,)``)."""
        return self._maps

    def merge(self, values: list[np.ndarray | None]) -> np.ndarray:
        """Sum batched values ``[(n, nnz_i)]`` into ``(n, nnz_union)``; ``None`` entries skipped."""
        n = next(v.shape[0] for v in values if v is not None)
        out = np.zeros((n, self.pattern.nnz))
        if _kernels() is not None:
            for v, m in zip(values, self._maps):
                if v is not None and m.size:
                    scatter_add(out, m, v)
            return out
        for v, m, u in zip(values, self._maps, self._unique):
            if v is None or m.size == 0:
                continue
            if u:
                out[:, m] += v
            else:
                # numpy's stubs do not allow a tuple index in ufunc.at; numpy does
                np.add.at(out, (slice(None), m), v)  # type: ignore[arg-type]
        return out


class Product:
    """Batched sparse product ``C = A @ B`` for fixed patterns (the chain rule).

    ``A`` is ``(m, k)`` and ``B`` is ``(k, p)``; :meth:`__call__` takes values ``(n, nnzA)`` and
    ``(n, nnzB)`` and returns ``(n, nnzC)`` on :attr:`pattern`.
    """

    def __init__(self, a: Pattern, b: Pattern):
        if a.shape[1] != b.shape[0]:
            raise ValueError(f"inner dimensions differ: {a.shape} @ {b.shape}")
        # For each A entry (i, j) pair with every B entry (j, l).
        order = np.argsort(b.rows, kind="stable")
        b_rows_sorted = b.rows[order]
        starts = np.searchsorted(b_rows_sorted, np.arange(a.shape[1]), side="left")
        ends = np.searchsorted(b_rows_sorted, np.arange(a.shape[1]), side="right")
        counts = ends[a.cols] - starts[a.cols]
        ia = np.repeat(np.arange(a.nnz), counts)
        # position within each run
        run_start = np.repeat(starts[a.cols], counts)
        within = np.arange(ia.size) - np.repeat(np.cumsum(counts) - counts, counts)
        ib = order[run_start + within] if ia.size else np.zeros(0, int)
        rows = a.rows[ia]
        cols = b.cols[ib]
        keys = rows * b.shape[1] + cols
        uniq, inv = np.unique(keys, return_inverse=True)
        self.pattern = Pattern(uniq // b.shape[1], uniq % b.shape[1], (a.shape[0], b.shape[1]))
        self._ia, self._ib = index_array(ia), index_array(ib)
        #: output entry of each pairwise product, shape (npairs,)
        self.pair_pos = index_array(inv)
        # B sorted by row (e.g. a Merger's union): every A entry pairs with one contiguous run
        run_b = starts[a.cols]
        self.runs = None
        if ia.size == 0 or np.array_equal(ib, run_b[ia] + within):
            self.runs = (index_array(run_b), index_array(counts))
        # summation of the pairwise products into the output entries, as one sparse matrix
        self._sum = sp.csr_matrix((np.ones(ia.size), (inv, np.arange(ia.size))), shape=(uniq.size, ia.size))

    #: ``(bstart, count)`` int32 ``(nnzA,)`` when every A entry's B partners are one contiguous
    #: run of B entries (B's pattern sorted by row), else None; see :func:`product_add`.
    runs: tuple | None

    @property
    def pairs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The fixed plan ``(pos, ia, ib)``: ``C[pos[p]] += A[ia[p]] · B[ib[p]]`` (int32, (npairs,))."""
        return self.pair_pos, self._ia, self._ib

    def __call__(self, a_vals: np.ndarray, b_vals: np.ndarray) -> np.ndarray:
        """Values of ``C`` ``(n, nnzC)`` from values of ``A`` ``(n, nnzA)`` and ``B`` ``(n, nnzB)``."""
        if self._ia.size == 0:
            return np.zeros((a_vals.shape[0], 0))
        if _kernels() is not None:
            out = np.zeros((a_vals.shape[0], self.pattern.nnz))
            product_add(out, self.pair_pos, self._ia, self._ib, a_vals, b_vals, self.runs)
            return out
        # node index last: gathers and the sparse sum run over contiguous rows
        prod = np.ascontiguousarray(a_vals.T)[self._ia] * np.ascontiguousarray(b_vals.T)[self._ib]
        return (self._sum @ prod).T


def colour_columns(pattern: Pattern) -> np.ndarray:
    """Greedy column colouring: columns of one colour share no row.  Returns ``colour (ncols,)``."""
    m, n = pattern.shape
    order = np.argsort(pattern.cols, kind="stable")
    rows_sorted, cols_sorted = pattern.rows[order], pattern.cols[order]
    starts = np.searchsorted(cols_sorted, np.arange(n + 1))
    degree = np.diff(starts)
    colour = np.full(n, -1, dtype=np.int64)
    used: list[np.ndarray] = []
    for c in np.argsort(-degree, kind="stable"):
        rr = rows_sorted[starts[c] : starts[c + 1]]
        for k, mask in enumerate(used):
            if not mask[rr].any():
                break
        else:
            used.append(np.zeros(m, dtype=bool))
            k = len(used) - 1
        used[k][rr] = True
        colour[c] = k
    return colour


def _group_runs(count: np.ndarray, pos: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Groups of consecutive product runs with the same destination list (no destination
    repeated within it): ``(groups (4 g,) = [first run, runs, length, offset] each, positions)`` with
    each group's destinations stored once (the fused kernel's op kind 4)."""
    offs = np.concatenate([[0], np.cumsum(count)]).astype(np.int64)
    groups, chunks, e, E, off = [], [], 0, count.size, 0
    while e < E:
        c = int(count[e])
        p = pos[offs[e] : offs[e] + c]
        f = e + 1
        if np.unique(p).size == c:
            while f < E and count[f] == c and np.array_equal(pos[offs[f] : offs[f] + c], p):
                f += 1
        groups.append((e, f - e, c, off))
        chunks.append(p)
        off += c
        e = f
    gpos = np.concatenate(chunks) if chunks else np.zeros(0, np.int64)
    return index_array(np.array(groups, dtype=np.int64).reshape(-1)), index_array(gpos)


class Assembly:
    """A fixed sequence of scatter-adds and chain-rule products run in one C call.

    Slots are the value arrays of one call: slot 0 is the output ``(n, nout)``, slots ``1 …
    nscratch`` are scratch rows (e.g. a merged channel Jacobian, only needed inside the
    assembly) and the remaining slots are the call's inputs ``(n, m_s)``.  The kernel applies
    the ops node by node (so a node's rows stay in cache), in the order they were added; every
    output entry therefore receives the same additions in the same order as the op-by-op
    :func:`scatter_add` / :func:`product_add` calls, and gives the same sums bit for bit.

    Parameters
    ----------
    nout : int
        Entries of the output per node.
    scratch : list of int
        Entries per node of each scratch slot.
    ninputs : int
        Number of input slots.
    """

    def __init__(self, nout: int, scratch: list[int], ninputs: int):
        self.nout, self.scratch = int(nout), [int(s) for s in scratch]
        self.ninputs = int(ninputs)
        self.nslots = 1 + len(self.scratch) + self.ninputs
        self._ops: list[tuple] = []
        self._keep: list[np.ndarray] = []
        self._compiled = None

    def input_slot(self, k: int) -> int:
        return 1 + len(self.scratch) + k

    def zero(self, dst: int, m: int) -> None:
        """``dst[:, :m] = 0``."""
        self._ops.append((0, m, dst, 0, 0, None, None, None))

    def scatter(self, dst: int, src: int, map_: np.ndarray) -> None:
        """``dst[:, map_] += src`` (repeated entries summed in order)."""
        if map_.size == 0:
            return
        self._ops.append((1, map_.size, dst, src, 0, index_array(map_), None, None))

    def product(
        self, dst: int, a: int, b: int, pos: np.ndarray, ia: np.ndarray, ib: np.ndarray, runs: tuple | None = None
    ) -> None:
        """``dst[:, pos[p]] += a[:, ia[p]] * b[:, ib[p]]`` (as :func:`product_add`)."""
        if pos.size == 0:
            return
        if runs is not None:
            groups, gpos = _group_runs(np.asarray(runs[1]), np.asarray(pos))
            if groups.size // 4 < runs[1].size:
                self._ops.append((4, groups.size // 4, dst, a, b, index_array(runs[0]), index_array(groups), gpos))
            else:
                self._ops.append(
                    (2, runs[0].size, dst, a, b, index_array(runs[0]), index_array(runs[1]), index_array(pos))
                )
        else:
            self._ops.append((3, pos.size, dst, a, b, index_array(ia), index_array(ib), index_array(pos)))

    def _compile(self, ffi):
        ops = ffi.new("ocp_op[]", max(1, len(self._ops)))
        for o, (kind, m, dst, a, b, i0, i1, i2) in enumerate(self._ops):
            op = ops[o]
            op.kind, op.m, op.dst, op.a, op.b = kind, m, dst, a, b
            for name, arr in (("i0", i0), ("i1", i1), ("i2", i2)):
                if arr is not None and arr.size:
                    self._keep.append(arr)
                    setattr(op, name, ffi.from_buffer("int32_t[]", arr))
        self._compiled = ops
        return ops

    def __call__(self, n: int, inputs: list[np.ndarray | None]) -> np.ndarray:
        """Run the ops on ``n`` nodes; ``inputs[k]`` is the value array of input slot ``k``
        (None: the ops reading it are skipped).  Returns the output ``(n, nout)``.

        Needs the C kernels (:func:`_kernels` not None)."""
        ffi, lib = _kernels()
        ops = self._compiled if self._compiled is not None else self._compile(ffi)
        out = np.empty((n, self.nout))
        scratch = np.empty(max(1, sum(self.scratch)))
        base = ffi.new("double *[]", self.nslots)
        ld = np.zeros(self.nslots, dtype=np.int64)
        keep = [out, scratch]
        base[0] = ffi.from_buffer("double[]", out)
        ld[0] = self.nout
        off = 0
        for s, m in enumerate(self.scratch):
            base[1 + s] = ffi.from_buffer("double[]", scratch[off:])
            off += m
        s0 = 1 + len(self.scratch)
        for k, v in enumerate(inputs):
            if v is None or v.size == 0:
                continue
            p, l, v = _rows(ffi, v)
            keep.append(v)
            base[s0 + k] = p
            ld[s0 + k] = l
        if n:
            lib.ocp_assemble(n, len(self._ops), ops, base, ffi.from_buffer("int64_t[]", ld))
        return out
