"""The opty adapter of benchmarks/opty_gallery.py (not a timed test; opty is not needed).

A definition in opty's form, written by hand, must give an ocpkit NLP whose constraints are
opty's discretisation (backward Euler at nodes 2…N, the midpoint rule on the intervals, instance
constraints at the nearest node or at k·h, bounded equations of motion as inequality rows), whose
restated objective is the sum it stands for, and whose free-vector maps invert each other.  Two
small gallery problems (the fixed-duration pendulum swing-up, Betts 10.7) are solved with L-BFGS
and the exact Hessian to the same optimum; with opty installed, opty's own solve is the reference.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import sympy as sm

# the adapter builds through the symbolic layer (ocpkit.symbolic, issue 29's other half)
pytest.importorskip("ocpkit.symbolic", reason="needs the symbolic layer, ocpkit.symbolic")

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
try:
    import opty_adapter as oa
finally:
    sys.path.pop(0)

t = sm.symbols("t")
x, v, F, r = (sm.Function(n)(t) for n in ("x", "v", "F", "r"))
c, k = sm.symbols("c k")


def _definition(method: str, variable: bool, N: int = 7) -> oa.OptyDefinition:
    """A damped oscillator x'' = F + r − c·v − k·x with a free damping c, a known input r, a
    path constraint x + v ≥ −1 written as a bounded equation of motion, instance constraints."""
    h = sm.Symbol("h") if variable else 0.25
    eom = sm.Matrix([x.diff(t) - v, v.diff(t) - F - r + c * v + k * x, x + v])
    T = (N - 1) * h
    inst = (x.func(0) - 1.0, v.func(0), x.func(T) + 0.5 * v.func(T))
    return oa.OptyDefinition(
        eom,
        (x, v),
        N,
        h,
        known_parameters={k: 2.0},
        known_trajectories={r: np.linspace(0.0, 1.0, N)},
        instance_constraints=inst,
        time=t,
        method=method,
        bounds={F: (-3.0, 3.0), c: (0.0, 5.0), **({h: (0.01, 1.0)} if variable else {})},
        eom_bounds={2: (-1.0, np.inf)},
    )


def _opty_rows(d: oa.OptyDefinition, free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """opty's constraint values by its documented formulas: eom (N − 1, 3) and instances (3,)."""
    N = d.N
    X, V, Fv = free[:N], free[N : 2 * N], free[2 * N : 3 * N]
    cv = free[3 * N]
    h = free[-1] if d.variable else d.h
    R = d.known_trajectories[r]
    if d.method == "backward euler":
        a = slice(1, None)
        xm, vm, fm, rm = X[a], V[a], Fv[a], R[a]
    else:
        xm, vm, fm, rm = ((A[1:] + A[:-1]) / 2 for A in (X, V, Fv, R))
    xd, vd = np.diff(X) / h, np.diff(V) / h
    eom = np.column_stack([xd - vm, vd - fm - rm + cv * vm + 2.0 * xm, xm + vm])
    inst = np.array([X[0] - 1.0, V[0], X[-1] + 0.5 * V[-1]])
    return eom, inst


@pytest.mark.parametrize("method", ["backward euler", "midpoint"])
@pytest.mark.parametrize("variable", [False, True])
def test_constraints_are_optys_discretisation(method, variable):
    d = _definition(method, variable)
    assert d.inputs_free == (F,) and d.params_free == (c,) and d.inputs_known == (r,)
    assert d.n_free == 3 * d.N + 1 + int(variable)
    spec = oa.ObjectiveSpec.namespace()["nodes"](F**2) + oa.ObjectiveSpec.namespace()["once"](x.func(d.N - 1) ** 2)
    ad = oa.Adapted(d, spec)
    rng = np.random.default_rng(1)
    free = rng.uniform(-1, 1, d.n_free)
    if variable:
        free[-1] = 0.3
    z = ad.to_ocpkit(free)
    assert np.allclose(ad.to_opty(z), free, rtol=0, atol=0)
    eom, inst = _opty_rows(d, free)
    nlp = ad.nlp
    g = nlp.constraints_fn(z)
    got = {
        b.term.name: g[r0 : r0 + b.index.shape[0] * b.n_rows].reshape(b.index.shape[0], b.n_rows)
        for b, r0 in zip(nlp.constraints, nlp.row0)
    }
    # the model: eom0, eom1 and ṗ = 0 for the free parameter (a state of ocpkit's), per interval
    dyn = got["dynamics"]
    assert np.allclose(dyn[:, :2], eom[:, :2], atol=1e-12)
    assert np.allclose(dyn[:, 2], 0.0, atol=1e-12)  # c is the same at every node
    assert np.allclose(got["eom_bounds"][:, 0], eom[:, 2], atol=1e-12)
    assert np.allclose(got["instance"][0], inst, atol=1e-12)
    # the bounded equation is an inequality row, the rest equalities
    lo, hi = nlp.cl, nlp.cu
    b = next(b for b in nlp.constraints if b.term.name == "eom_bounds")
    r0 = nlp.row0[nlp.constraints.index(b)]
    assert np.all(lo[r0 : r0 + d.N - 1] == -1.0) and np.all(np.isinf(hi[r0 : r0 + d.N - 1]))
    # the objective: Σ F² over the nodes + x(t_f)²
    assert ad.objective(z) == pytest.approx(np.sum(free[2 * d.N : 3 * d.N] ** 2) + free[d.N - 1] ** 2, rel=1e-13)
    # bounds: F, the parameter-state c at every node, the known input fixed at its values
    lay = ad.layout
    ci = ad.state_names.index("c")
    assert np.all(nlp.lb[lay.x[:, ci]] == 0.0) and np.all(nlp.ub[lay.x[:, ci]] == 5.0)
    ri = ad.control_names.index("r")
    assert np.allclose(nlp.lb[lay.u[:, ri]], d.known_trajectories[r]) and np.allclose(
        nlp.ub[lay.u[:, ri]], d.known_trajectories[r]
    )
    T = nlp.lb[lay.param("duration")], nlp.ub[lay.param("duration")]
    assert T == ((0.01 * 6, 1.0 * 6) if variable else (1.5, 1.5))


def test_objective_of_create_objective_function():
    """opty integrates ∫f dt by h·Σ f at nodes 2…N (backward Euler) or at the interval midpoints."""
    for method in ("backward euler", "midpoint"):
        d = _definition(method, False)
        spec = oa.ObjectiveSpec.from_created(
            {
                "objective": 3 * sm.Integral(F**2 + x, t) + c,
                "node_time_interval": d.h,
                "num_collocation_nodes": d.N,
                "integration_method": method,
                "time_symbol": t,
            }
        )
        ad = oa.Adapted(d, spec)
        free = np.random.default_rng(2).uniform(-1, 1, d.n_free)
        N = d.N
        X, Fv, cv = free[:N], free[2 * N : 3 * N], free[3 * N]
        f = Fv**2 + X
        if method == "backward euler":
            want = 3 * d.h * np.sum(f[1:]) + cv
        else:
            want = 3 * d.h * np.sum(((Fv[1:] + Fv[:-1]) / 2) ** 2 + (X[1:] + X[:-1]) / 2) + cv
        assert ad.objective(ad.to_ocpkit(free)) == pytest.approx(want, rel=1e-13)


def test_instance_times_and_bad_input():
    d = _definition("backward euler", False)
    ad = oa.Adapted(d, oa.ObjectiveSpec.namespace()["nodes"](F**2))
    assert [ad._instance_node(tau) for tau in (0.0, 0.12, 0.13, 1.5)] == [0, 0, 1, 6]  # the nearest node
    with pytest.raises(oa.AdapterError, match="g\\(x\\(t\\)\\) is a function of a state without a known trajectory"):
        oa.OptyDefinition(sm.Matrix([x.diff(t) - sm.Function("g")(x)]), (x,), 5, 0.1, time=t)
    with pytest.raises(oa.AdapterError, match="not a function of time alone"):
        oa.OptyDefinition(sm.Matrix([x.diff(t) - sm.Function("g")(x, t)]), (x,), 5, 0.1, time=t)
    with pytest.raises(oa.AdapterError, match="integration method"):
        oa.OptyDefinition(sm.Matrix([x.diff(t) - F]), (x,), 5, 0.1, time=t, method="trapezoid")


def _swingup(N: int):
    I, m, g, dd = sm.symbols("I m g d")
    th, om, T = (sm.Function(n)(t) for n in ("theta", "omega", "T"))
    dur = 10.0
    eom = sm.Matrix([th.diff(t) - om, I * om.diff(t) + m * g * dd * sm.sin(th) - T])
    inst = (th.func(0.0), th.func(dur) - np.pi, om.func(0.0), om.func(dur))
    d = oa.OptyDefinition(
        eom,
        (th, om),
        N,
        dur / (N - 1),
        {I: 1.0, m: 1.0, g: 9.81, dd: 1.0},
        {},
        inst,
        t,
        "backward euler",
        {T: (-2.0, 2.0)},
    )
    created = {
        "objective": sm.Integral(T**2, t),
        "node_time_interval": d.h,
        "num_collocation_nodes": N,
        "time_symbol": t,
    }
    return d, created


def _betts_10_7(N: int):
    y, u = (sm.Function(n)(t) for n in ("y", "u"))
    tf = 10000.0
    d = oa.OptyDefinition(
        sm.Matrix([-y.diff(t) - y**3 + u]), (y,), N, tf / (N - 1), {}, {}, (y.func(0.0) - 1, y.func(tf) - 1.5), t
    )
    created = {
        "objective": sm.Integral(y**2 + u**2, t),
        "node_time_interval": d.h,
        "num_collocation_nodes": N,
        "time_symbol": t,
    }
    return d, created


@pytest.mark.parametrize("make, N", [(_swingup, 251), (_betts_10_7, 101)], ids=["swingup", "betts_10_7"])
def test_small_gallery_problems_same_optimum(make, N):
    d, created = make(N)
    ad = oa.Adapted(d, oa.ObjectiveSpec.from_created(created))
    assert ad.exact
    # the gallery's swing-up starts from a random guess (from rest it is a stationary point)
    guess = np.random.default_rng(0).standard_normal(d.n_free) if make is _swingup else np.zeros(d.n_free)
    res = {h: ad.solve(guess, {"hessian_approximation": h}) for h in ("limited-memory", "exact")}
    for r in res.values():
        assert r.status == 0, r.message
        assert r.constraint_violation < 1e-7
    J = res["exact"].objective
    assert res["limited-memory"].objective == pytest.approx(J, rel=1e-5)
    opty = pytest.importorskip("opty")
    from opty.utils import create_objective_function

    obj, grad = create_objective_function(created["objective"], d.states, d.inputs_free, (), N, d.h, time_symbol=t)
    prob = opty.Problem(
        obj,
        grad,
        d.eom,
        d.states,
        N,
        d.h,
        known_parameter_map=d.known_parameters,
        instance_constraints=d.instance_constraints,
        bounds=d.bounds or None,
        time_symbol=t,
        backend="numpy",
    )
    prob.add_option("print_level", 0)
    sol, info = prob.solve(guess)
    assert info["status"] == 0
    assert abs(J - info["obj_val"]) <= 1e-4 * max(abs(info["obj_val"]), 1.0)
    # opty's optimum is feasible in ocpkit's NLP and has the same objective there
    zs = ad.to_ocpkit(sol)
    assert ad.nlp.constraint_violation(zs) < 1e-6
    assert ad.objective(zs) == pytest.approx(info["obj_val"], rel=1e-10)


@pytest.mark.parametrize("variable", [False, True])
def test_exact_hessian_equals_differences_of_the_lagrangian_gradient(variable):
    """Every term of an adapted problem gives its own second derivatives, and they are right."""
    from ocpkit.hessian import LagrangianHessian

    d = _definition("midpoint", variable)
    ns = oa.ObjectiveSpec.namespace()
    spec = ns["nodes"](F**2 * d.h) + ns["once"](-x.func(d.N - 1) * d.h) + ns["mid"](v**2 * c)
    ad = oa.Adapted(d, spec)
    nlp = ad.nlp
    rng = np.random.default_rng(3)
    free = rng.uniform(-1, 1, d.n_free)
    if variable:
        free[-1] = 0.3
    z, lam = ad.to_ocpkit(free), rng.standard_normal(nlp.m)
    H = LagrangianHessian(nlp)
    H.setup(z)
    assert set(H.modes.values()) == {"analytic"}
    rows, cols = H.structure()
    Hm = np.zeros((nlp.n, nlp.n))
    np.add.at(Hm, (rows, cols), H(z, lam, 1.0))
    Hm = np.tril(Hm) + np.tril(Hm, -1).T
    jr, jc = nlp.jacobian_structure()

    def grad_lagrangian(z):
        out = nlp.gradient(z).copy()
        np.add.at(out, jc, nlp.jacobian(z) * lam[jr])
        return out

    eps = 1e-6
    E = np.eye(nlp.n) * eps
    Hfd = np.column_stack([(grad_lagrangian(z + e) - grad_lagrangian(z - e)) / (2 * eps) for e in E])
    assert np.abs(Hm - Hfd).max() < 1e-6 * max(1.0, np.abs(Hfd).max())
    assert np.abs(Hfd).max() > 0.1  # not a vacuous comparison


# -- a known trajectory that is a table of a state (opty's hilly_race: θ(x) by np.interp) -----------

XP = np.linspace(-2.0, 4.0, 61)
FP = np.arctan(0.5 * np.cos(1.3 * XP))


def _table_definition(method: str = "backward euler", N: int = 9, fn=None) -> oa.OptyDefinition:
    """ẋ = v cos θ(x), v̇ = F − sin θ(x): θ a table of x, given as opty's scripts give it."""
    theta = sm.Function("theta")(x)
    eom = sm.Matrix([x.diff(t) - v * sm.cos(theta), v.diff(t) - F + sm.sin(theta)])

    def calc_theta(free):
        return np.interp(free[0:N], XP, FP)

    def calc_dtheta(free):  # opty's chain rule: the adapter does not need it
        return np.interp(free[0:N], XP, np.gradient(FP, XP))

    return oa.OptyDefinition(
        eom,
        (x, v),
        N,
        0.1,
        known_trajectories={theta: fn or calc_theta, theta.diff(x): calc_dtheta},
        instance_constraints=(x.func(0), v.func(0) - 1.0),
        time=t,
        method=method,
    )


@pytest.mark.parametrize("method", ["backward euler", "midpoint"])
def test_a_table_of_a_state_is_a_spline_control_tied_to_it(method):
    d = _table_definition(method)
    ((f, tab),) = d.tables.items()
    assert tab.state == 0 and np.array_equal(tab.xp, XP) and np.array_equal(tab.fp, FP)
    assert d.inputs_free == (F,) and d.n_free == 3 * d.N  # θ is not in opty's free vector
    # the spline passes through the table, is C², and is near the linear interpolation between
    assert np.allclose(tab.spline(XP), FP, atol=1e-14)
    assert 0.0 < tab.spline_vs_linear < 1e-3
    ns = oa.ObjectiveSpec.namespace()
    ad = oa.Adapted(d, ns["nodes"](F**2))
    free = np.random.default_rng(1).uniform(-1, 2, d.n_free)
    z = ad.to_ocpkit(free)
    g = ad.nlp.constraints_fn(z)
    b = [b for b in ad.nlp.constraints if b.term.name.startswith("table_")][0]
    r0 = int(ad.nlp.row0[ad.nlp.constraints.index(b)])
    assert np.abs(g[r0 : r0 + d.N]).max() < 1e-14  # θ = S(x) at opty's point
    # the equations of motion are opty's discretisation with θ = S(x) at the nodes
    X, V, Fv = free[: d.N], free[d.N : 2 * d.N], free[2 * d.N :]
    th = tab.spline(X)
    if method == "backward euler":
        xm, vm, fm, tm = X[1:], V[1:], Fv[1:], th[1:]
    else:
        xm, vm, fm, tm = ((A[1:] + A[:-1]) / 2 for A in (X, V, Fv, th))
    want = np.column_stack([np.diff(X) / 0.1 - vm * np.cos(tm), np.diff(V) / 0.1 - fm + np.sin(tm)])
    eom = np.sort(np.abs(g[np.abs(g) > 1e-12]))
    assert np.allclose(np.sort(np.abs(want.ravel())), eom[-want.size :] if eom.size >= want.size else eom, rtol=1e-10)
    # the exact Hessian of the table constraint is the spline's second derivative
    from ocpkit.hessian import LagrangianHessian

    lam = np.random.default_rng(2).standard_normal(ad.nlp.m)
    H = LagrangianHessian(ad.nlp)
    H.setup(z)
    assert set(H.modes.values()) == {"analytic"}
    rows, cols = H.structure()
    Hm = np.zeros((ad.nlp.n, ad.nlp.n))
    np.add.at(Hm, (rows, cols), H(z, lam, 1.0))
    Hm = np.tril(Hm) + np.tril(Hm, -1).T
    jr, jc = ad.nlp.jacobian_structure()

    def grad_lagrangian(z):
        out = ad.nlp.gradient(z).copy()
        np.add.at(out, jc, ad.nlp.jacobian(z) * lam[jr])
        return out

    E = np.eye(ad.nlp.n) * 1e-6
    Hfd = np.column_stack([(grad_lagrangian(z + e) - grad_lagrangian(z - e)) / 2e-6 for e in E])
    assert np.abs(Hm - Hfd).max() < 1e-5 * max(1.0, np.abs(Hfd).max())
    assert np.abs(Hfd).max() > 0.1


def test_a_table_that_is_not_np_interp_of_a_state_is_refused():
    N = 9
    with pytest.raises(oa.AdapterError, match="theta.*np.interp 0 times"):
        _table_definition(fn=lambda free: np.cos(free[0:N]))
    with pytest.raises(oa.AdapterError, match="theta.*not evaluated at the nodes of x"):
        _table_definition(fn=lambda free: np.interp(free[N : 2 * N], XP, FP))
    with pytest.raises(oa.AdapterError, match="theta.*not np.interp of the table alone"):
        _table_definition(fn=lambda free: 2.0 * np.interp(free[0:N], XP, FP))


def test_a_free_interval_starts_where_ipopt_starts_optys():
    """IPOPT pushes opty's h at least min(0.01·max(1, |bound|), 0.01·(upper − lower)) inside its
    bounds; ocpkit's duration T = (N − 1)·h has other bounds, so the adapter pushes h first."""
    d = _definition("backward euler", True)  # h in (0.01, 1.0)
    ad = oa.Adapted(d, oa.ObjectiveSpec.namespace()["nodes"](F**2))
    free = np.zeros(d.n_free)
    for h, want in ((0.0, 0.01 + 0.0099), (-3.0, 0.01 + 0.0099), (0.5, 0.5), (2.0, 1.0 - 0.0099)):
        free[-1] = h
        got = ad.pushed_interval(free)
        assert got[-1] == pytest.approx(want) and np.array_equal(got[:-1], free[:-1])
    free[-1] = 0.0
    assert ad.pushed_interval(free, {"bound_push": 0.1, "bound_frac": 0.5})[-1] == pytest.approx(0.11)
    dz = ad.to_ocpkit(ad.pushed_interval(free))[ad.layout.param("duration")]
    assert dz == pytest.approx((d.N - 1) * 0.0199)
    fixed = _definition("backward euler", False)
    adf = oa.Adapted(fixed, oa.ObjectiveSpec.namespace()["nodes"](F**2))
    g = np.random.default_rng(0).standard_normal(fixed.n_free)
    assert np.array_equal(adf.pushed_interval(g), g)


def test_the_cross_check_restarts_opty_with_the_cpu_cap_of_ocpkits_solves():
    """Where ocpkit ends elsewhere than opty, opty is restarted from ocpkit's solution with the
    CPU cap of ocpkit's solves (min(max(60 s, 10 × opty's), 180 s)), so that a restart that does
    not converge cannot take the script's whole time."""
    pytest.importorskip("opty")
    from opty.utils import create_objective_function

    N = 51
    d, created = _betts_10_7(N)
    obj, grad = create_objective_function(created["objective"], d.states, d.inputs_free, (), N, d.h, time_symbol=t)
    guess = np.zeros(d.n_free)
    caps: list = []

    def resolve(free, max_cpu_time=None):
        caps.append(max_cpu_time)
        return np.asarray(free, float), {"status": 0, "obj_val": float(obj(free)), "iterations": 0}

    row = oa.bench_row(
        d,
        script="betts_10_7",
        problem_index=1,
        opty_problem=None,
        obj=obj,
        obj_grad=grad,
        created=created,
        namespace={},
        guess=guess,
        options={},
        opty_solution=guess,
        opty_objective=1e6,  # "opty ended elsewhere": the cross-check runs
        opty_resolve=resolve,
        opty_cpu=2.0,
    )
    assert caps == [60.0] and row["max_cpu_time"] == 60.0
    assert row["cross_check"]["opty_from_ocpkit"]["status"] == 0
