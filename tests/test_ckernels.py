"""Compiled kernels (sparse assembly, runMaD muscles and contact) agree with the numpy paths."""

from __future__ import annotations

import numpy as np
import pytest

import ocpkit
from ocpkit import sparse
from ocpkit.model import NodeData
from ocpkit.sparse import Assembly, Merger, Pattern, Product
from ocpkit.testing import sample_nodes


@pytest.fixture
def numpy_sparse(monkeypatch):
    """Force the numpy fallback of ocpkit.sparse for the duration of a test."""
    monkeypatch.setattr(sparse, "_kernels_state", [None])


def _random_pattern(rng, shape, nnz, dup=True):
    r = rng.integers(0, shape[0], nnz)
    c = rng.integers(0, shape[1], nnz)
    if not dup:
        k = np.unique(r * shape[1] + c)
        r, c = k // shape[1], k % shape[1]
    return Pattern(r, c, shape)


def _dense(p, v):
    D = np.zeros((v.shape[0],) + p.shape)
    for i in range(v.shape[0]):
        D[i] = p.to_csr(v[i]).toarray()
    return D


def test_sparse_kernels_compiled():
    assert sparse._kernels() is not None


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_merger_matches_numpy_and_dense(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    pats = [_random_pattern(rng, (7, 11), k, dup=(i == 1)) for i, k in enumerate((20, 30, 5))]
    vals = [rng.standard_normal((4, p.nnz)) for p in pats]
    vals[2] = None
    m = Merger(pats)
    got = m.merge(vals)
    monkeypatch.setattr(sparse, "_kernels_state", [None])
    ref = m.merge(vals)
    np.testing.assert_array_equal(got, ref)
    dense = sum(_dense(p, v) for p, v in zip(pats, vals) if v is not None)
    np.testing.assert_allclose(_dense(m.pattern, got), dense, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_product_matches_numpy_and_dense(seed, monkeypatch):
    rng = np.random.default_rng(seed)
    a = _random_pattern(rng, (6, 9), 25, dup=False)
    b_unsorted = _random_pattern(rng, (9, 13), 40, dup=False)
    order = rng.permutation(b_unsorted.nnz)
    b_perm = Pattern(b_unsorted.rows[order], b_unsorted.cols[order], b_unsorted.shape)
    for b in (Merger([b_unsorted]).pattern, b_perm):
        prod = Product(a, b)
        av, bv = rng.standard_normal((3, a.nnz)), rng.standard_normal((3, b.nnz))
        got = prod(av, bv)
        with monkeypatch.context() as mp:
            mp.setattr(sparse, "_kernels_state", [None])
            ref = prod(av, bv)
        np.testing.assert_allclose(got, ref, rtol=1e-14, atol=1e-14)
        dense = np.einsum("nij,njk->nik", _dense(a, av), _dense(b, bv))
        np.testing.assert_allclose(_dense(prod.pattern, got), dense, rtol=1e-13, atol=1e-13)
    # a row-sorted B takes the run kernel, a permuted one the general kernel
    assert Product(a, Merger([b_unsorted]).pattern).runs is not None


def test_product_runs_equal_general_kernel():
    rng = np.random.default_rng(5)
    a = _random_pattern(rng, (8, 10), 40, dup=False)
    b = Merger([_random_pattern(rng, (10, 12), 60)]).pattern
    prod = Product(a, b)
    av, bv = rng.standard_normal((5, a.nnz)), rng.standard_normal((5, b.nnz))
    pos, ia, ib = prod.pairs
    out1 = np.zeros((5, prod.pattern.nnz))
    out2 = np.zeros((5, prod.pattern.nnz))
    sparse.product_add(out1, pos, ia, ib, av, bv)
    sparse.product_add(out2, pos, ia, ib, av, bv, prod.runs)
    np.testing.assert_array_equal(out1, out2)


def test_scatter_add_rejects_bad_out():
    out = np.zeros((3, 4), dtype=np.float32)
    with pytest.raises(ValueError):
        sparse.scatter_add(out, sparse.index_array([0, 1]), np.ones((3, 2)))


def test_kernels_take_column_blocks_of_wider_arrays():
    """Row-strided views (a column block of a wider array) are read and written in place."""
    rng = np.random.default_rng(4)
    wide_in, wide_out = rng.normal(size=(4, 9)), np.zeros((4, 7))
    values, out = wide_in[:, 2:5], wide_out[:, 1:6]
    assert not values.flags.c_contiguous and not out.flags.c_contiguous
    m = sparse.index_array([4, 0, 4])
    sparse.scatter_add(out, m, values)
    want = np.zeros((4, 5))
    np.add.at(want, (slice(None), [4, 0, 4]), values)
    np.testing.assert_array_equal(out, want)
    assert not wide_out[:, [0, 6]].any()
    asm = sparse.Assembly(5, [], 1)
    asm.zero(0, 5)
    asm.scatter(0, asm.input_slot(0), m)
    np.testing.assert_array_equal(asm(4, [values]), want)


def test_assembly_groups_runs_with_shared_destinations_bit_for_bit():
    """Consecutive product runs with the same destinations (a chain rule through a channel whose
    rows share their columns, as a body wrench) are fused in one pass; the sums equal the
    run-by-run kernel's bit for bit, also with a run of other destinations in between."""
    rng = np.random.default_rng(5)
    cnt, E = 23, 14
    dest = rng.permutation(60)[:cnt]
    other = rng.permutation(60)[:cnt]
    pos = np.concatenate([dest] * 6 + [other] + [dest] * 7)
    count = np.full(E, cnt)
    bstart = np.arange(E) * cnt
    a = rng.normal(size=(5, E)) * 10.0 ** rng.uniform(-4, 4, (5, E))
    b = rng.normal(size=(5, E * cnt))
    runs = (sparse.index_array(bstart), sparse.index_array(count))
    want = rng.normal(size=(5, 60))
    init = want.copy()
    sparse.product_add(want, sparse.index_array(pos), None, None, a, b, runs)
    groups, _ = sparse._group_runs(count, pos)
    assert groups.reshape(-1, 4)[:, 1].tolist() == [6, 1, 7]
    asm = sparse.Assembly(60, [], 3)
    asm.zero(0, 60)
    asm.scatter(0, asm.input_slot(0), sparse.index_array(np.arange(60)))
    asm.product(0, asm.input_slot(1), asm.input_slot(2), sparse.index_array(pos), None, None, runs)
    got = asm(5, [init, a, b])
    np.testing.assert_array_equal(got, want)


@pytest.fixture(scope="module")
def runmad():
    return ocpkit.load_model("runmad")


def test_runmad_components_use_compiled_kernels(runmad):
    assert runmad.component("muscles")._ck is not None


@pytest.mark.parametrize("jac", [True, False])
def test_compiled_muscles_match_numpy(runmad, jac):
    mus = runmad.component("muscles")
    x, xd, u = sample_nodes(runmad, 40, 3)
    # some coordinates far outside the polynomial validity ranges (linear extrapolation)
    x[:5, mus.i_q] *= 3.0
    z = NodeData(x, xd, u).z
    got = mus._ck.evaluate(z, jac)
    ref = mus._eval_numpy(z, jac)
    for k in ("f", "Jz", "tau", "Jtau", "F_see", "P_CE"):
        g, r = getattr(got, k), getattr(ref, k)
        if not jac and k in ("Jz", "Jtau"):
            assert g is None and r is None
            continue
        assert g.shape == r.shape, k
        np.testing.assert_allclose(g, r, rtol=1e-11, atol=1e-12 * max(1.0, np.abs(r).max()), err_msg=k)


def test_runmad_evaluate_matches_numpy_paths(runmad, monkeypatch):
    x, xd, u = sample_nodes(runmad, 20, 4)
    f, J = runmad.evaluate(x, xd, u)
    monkeypatch.setenv("OCPKIT_NO_CKERNELS", "1")
    monkeypatch.setattr(sparse, "_kernels_state", [])
    ref = ocpkit.load_model("runmad")
    assert all(c._ck is None for c in ref.components if hasattr(c, "_ck"))
    np.testing.assert_array_equal(ref.pattern.rows, runmad.pattern.rows)
    np.testing.assert_array_equal(ref.pattern.cols, runmad.pattern.cols)
    f2, J2 = ref.evaluate(x, xd, u)
    scale = max(1.0, np.abs(J2).max())
    np.testing.assert_allclose(f, f2, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(J, J2, rtol=1e-10, atol=1e-12 * scale)


@pytest.mark.parametrize("name", ["contact", "drag"])
@pytest.mark.parametrize("jac", [True, False])
def test_compiled_contact_and_drag_match_numpy(runmad, name, jac, monkeypatch):
    comp = runmad.component(name)
    assert comp._ck is not None
    x, xd, u = sample_nodes(runmad, 30, 6)
    inputs = {ch: np.zeros((30, d)) for ch, d in runmad.ctx.channels.items()}

    def run():
        out = dict(comp.contribute(runmad.node_data(x, xd, u), jac))
        if comp.residual_names():
            out["res"] = comp.residual(runmad.node_data(x, xd, u), inputs, jac)
        return out

    got = run()
    monkeypatch.setattr(comp, "_ck", None)
    ref = run()
    for key in ref:
        (gv, gj), (rv, rj) = got[key], ref[key]
        np.testing.assert_allclose(gv, rv, rtol=1e-13, atol=1e-13 * max(1.0, np.abs(rv).max()))
        if key == "res":
            gj, rj = gj.get("z"), rj.get("z")
        if not jac:
            assert gj is None and rj is None
            continue
        np.testing.assert_allclose(gj, rj, rtol=1e-12, atol=1e-13 * max(1.0, np.abs(rj).max()))


def test_tune_malloc(monkeypatch):
    from ocpkit.cbuild import tune_malloc

    monkeypatch.setenv("OCPKIT_MALLOC_TUNE", "0")
    assert tune_malloc() is False


def test_empty_plans_and_zero_nodes():
    out = np.zeros((0, 3))
    sparse.scatter_add(out, sparse.index_array([0, 2]), np.zeros((0, 2)))
    out = np.ones((2, 3))
    sparse.scatter_add(out, sparse.index_array([]), np.zeros((2, 0)))
    sparse.product_add(out, *(sparse.index_array([]),) * 3, np.zeros((2, 0)), np.zeros((2, 0)))
    np.testing.assert_array_equal(out, 1.0)


def test_native_code_is_keyed_by_cpu_and_can_be_turned_off():
    """-march=native code is only reused on the same kind of CPU; OCPKIT_PORTABLE=1 drops it."""
    import subprocess
    import sys

    from ocpkit import cbuild

    generic = [f for f in cbuild.CFLAGS if f != "-march=native"]
    native = generic + ["-march=native"]
    assert cbuild.kernel_key("k", "int f(void){return 1;}", "int f(void);", native) != cbuild.kernel_key(
        "k", "int f(void){return 1;}", "int f(void);", generic
    )
    code = "from ocpkit import cbuild; print('-march=native' in cbuild.CFLAGS)"
    env = {**__import__("os").environ, "OCPKIT_PORTABLE": "1"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False"]


def test_assembly_equals_op_by_op_kernels():
    """The fused Assembly gives the same sums bit for bit as scatter_add / product_add in turn,
    with a scratch slot feeding a product, a skipped (None) input and both product kernels."""
    rng = np.random.default_rng(7)
    a = _random_pattern(rng, (8, 10), 40, dup=False)
    parts = [_random_pattern(rng, (10, 12), 30), _random_pattern(rng, (10, 12), 25)]
    mb = Merger(parts)
    prod = Product(a, mb.pattern)
    pos, ia, ib = prod.pairs
    direct = _random_pattern(rng, (8, 12), 50)
    top = Merger([direct, prod.pattern])
    n = 6
    vb = [rng.standard_normal((n, p.nnz)) for p in parts]
    va, vd = rng.standard_normal((n, a.nnz)), rng.standard_normal((n, direct.nnz))
    asm = Assembly(top.pattern.nnz, [mb.pattern.nnz], 5)
    asm.zero(1, mb.pattern.nnz)
    asm.scatter(1, asm.input_slot(0), mb.maps[0])
    asm.scatter(1, asm.input_slot(1), mb.maps[1])
    asm.scatter(1, asm.input_slot(4), mb.maps[1])  # input 4 is None: skipped
    asm.zero(0, top.pattern.nnz)
    asm.scatter(0, asm.input_slot(2), top.maps[0])
    p_top = sparse.index_array(top.maps[1][pos])
    asm.product(0, asm.input_slot(3), 1, p_top, ia, ib, prod.runs)
    asm.product(0, asm.input_slot(3), 1, p_top, ia, ib)  # general pairs kernel
    got = asm(n, [vb[0], vb[1], vd, va, None])
    merged = mb.merge(vb)
    ref = np.zeros((n, top.pattern.nnz))
    sparse.scatter_add(ref, top.maps[0], vd)
    sparse.product_add(ref, p_top, ia, ib, va, merged, prod.runs)
    sparse.product_add(ref, p_top, ia, ib, va, merged)
    np.testing.assert_array_equal(got, ref)
    assert prod.runs is not None


def test_runmad_fused_assembly_equals_op_by_op(runmad, monkeypatch):
    import ocpkit.model as om

    x, xd, u = sample_nodes(runmad, 9, 2)
    f, J = runmad.evaluate(x, xd, u)
    monkeypatch.setattr(om, "_kernels", lambda: None)
    f2, J2 = runmad.evaluate(x, xd, u)
    np.testing.assert_array_equal(f, f2)
    np.testing.assert_array_equal(J, J2)
