"""Sparse-pattern utilities for batched Jacobians.

A batched sparse Jacobian is a fixed pattern ``(rows, cols)`` (int arrays of length ``nnz``)
together with values of shape ``(n_nodes, nnz)``.  Patterns are declared once; values are
computed per call for all nodes at once.  The helpers here merge patterns, scatter values into
merged patterns and multiply batched sparse matrices (chain rule) without Python loops over
nodes or entries.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp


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
        self._maps = [inv[offs[i]:offs[i + 1]] for i in range(len(patterns))]
        # A piece whose entries are unique can be added with fancy indexing; otherwise np.add.at.
        self._unique = [np.unique(m).size == m.size for m in self._maps]

    def merge(self, values: list[np.ndarray | None]) -> np.ndarray:
        """Sum batched values ``[(n, nnz_i)]`` into ``(n, nnz_union)``; ``None`` entries skipped."""
        n = next(v.shape[0] for v in values if v is not None)
        out = np.zeros((n, self.pattern.nnz))
        for v, m, u in zip(values, self._maps, self._unique):
            if v is None or m.size == 0:
                continue
            if u:
                out[:, m] += v
            else:
                np.add.at(out, (slice(None), m), v)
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
        self._ia, self._ib = ia, ib
        # summation of the pairwise products into the output entries, as one sparse matrix
        self._sum = sp.csr_matrix((np.ones(ia.size), (inv, np.arange(ia.size))), shape=(uniq.size, ia.size))

    def __call__(self, a_vals: np.ndarray, b_vals: np.ndarray) -> np.ndarray:
        if self._ia.size == 0:
            return np.zeros((a_vals.shape[0], 0))
        # node index last: gathers and the sparse sum run over contiguous rows
        prod = np.ascontiguousarray(a_vals.T)[self._ia] * np.ascontiguousarray(b_vals.T)[self._ib]
        return (self._sum @ prod).T
