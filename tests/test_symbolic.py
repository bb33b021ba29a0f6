"""The symbolic layer (ocpkit.symbolic): components, terms and constraints from SymPy expressions,
their generated derivatives (first and second), the cache, the numpy fallback and the errors."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sps
import sympy as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sympy.physics.mechanics import dynamicsymbols

from ocpkit.plugin import (
    Component,
    Model,
    ModelError,
    Pattern,
    Problem,
    SymbolicComponent,
    SymbolicConstraint,
    SymbolicError,
    SymbolicObjective,
    TaskError,
    Variable,
    check_constraint,
    check_hessian,
    check_model,
    check_model_hessian,
    check_objective,
    load_model,
    make,
    ramp2,
    sample_nodes,
    sample_point,
)
from ocpkit.symbolic import kernel
from ocpkit.testing import check_term_hessian

t = dynamicsymbols._t
th, om, tq = dynamicsymbols("theta omega torque")
T = sp.Symbol("duration")
TRANSCRIPTIONS = ("backward-euler", "midpoint", "trapezoid", "hermite-simpson", "radau3")


def pendulum_component(name="pend", **kw):
    m, l, g = sp.symbols("m l g")
    return SymbolicComponent(
        name,
        {
            "kin": om - th.diff(t),
            "dyn": m * l**2 * om.diff(t) * sp.cos(th) ** 2 + m * g * l * sp.sin(th) - tq * om,
        },
        states=[Variable("theta", -3, 3), Variable("omega", -5, 5)],
        controls=[Variable("torque", -2, 2)],
        parameters={m: 1.3, l: 0.8, g: 9.81},
        **kw,
    )


# -- components --------------------------------------------------------------------------------


def test_symbolic_pendulum_equals_the_hand_written_one():
    """The named variant pendulum-symbolic: same rows, pattern, values and output as pendulum."""
    for opts in ({}, {"gravity": 0.0}, {"mass": 2.0, "length": 0.7, "max_torque": 3.0}):
        a, b = load_model("pendulum", **opts), load_model("pendulum-symbolic", **opts)
        assert a.residual_names == b.residual_names and a.state_names == b.state_names
        np.testing.assert_array_equal(a.pattern.rows, b.pattern.rows)
        np.testing.assert_array_equal(a.pattern.cols, b.pattern.cols)
        x, xd, u = sample_nodes(a, 200, np.random.default_rng(1))
        fa, Ja = a.evaluate(x, xd, u)
        fb, Jb = b.evaluate(x, xd, u)
        assert np.max(np.abs(fa - fb)) <= 1e-10 and np.max(np.abs(Ja - Jb)) <= 1e-10
        ya, Jya = a.output("tip", x, xd, u, jac=True)
        yb, Jyb = b.output("tip", x, xd, u, jac=True)
        assert np.max(np.abs(ya - yb)) <= 1e-10 and np.max(np.abs(Jya - Jyb)) <= 1e-10


def test_component_derivatives_pass_the_checks():
    m = Model("p", [pendulum_component()])
    x, xd, u = sample_nodes(m, 30, np.random.default_rng(2))
    assert check_model(m, x, xd, u).ok
    rep = check_model_hessian(m, x, xd, u)
    assert rep.ok, str(rep)
    assert m.hessian_pattern.nnz > 0


def test_a_wrong_second_derivative_is_caught():
    """The Hessian check fails when the model's Hessian values are off (so it can fail)."""
    m = Model("p", [pendulum_component("wrong")])
    comp = m.components[0]
    orig = comp.residual_hessian
    comp.residual_hessian = lambda data, inputs, lam: orig(data, inputs, lam) * 1.01
    x, xd, u = sample_nodes(m, 10, np.random.default_rng(3))
    assert not check_model_hessian(m, x, xd, u).ok


@st.composite
def smooth_expressions(draw, depth=3):
    """Random smooth expressions in two states, their derivatives and a control."""
    a, b, u = dynamicsymbols("a b u")
    leaves = [a, b, u, a.diff(t), b.diff(t), sp.Float(draw(st.floats(-2, 2, allow_nan=False)))]

    def build(d):
        if d == 0:
            return draw(st.sampled_from(leaves))
        op = draw(st.sampled_from(["add", "mul", "sin", "cos", "exp", "pow", "sqrt"]))
        x = build(d - 1)
        if op == "add":
            return x + build(d - 1)
        if op == "mul":
            return x * build(d - 1)
        if op == "pow":
            return x ** draw(st.integers(2, 3))
        if op == "exp":
            return sp.exp(sp.sin(x))
        if op == "sqrt":
            return sp.sqrt(x**2 + 1)
        return getattr(sp, op)(x)

    return [build(depth) for _ in range(2)]


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(smooth_expressions(), st.integers(0, 2**31 - 1))
def test_random_expressions_have_correct_jacobians_and_hessians(exprs, seed):
    comp = SymbolicComponent(
        "rnd",
        {"r0": exprs[0], "r1": exprs[1]},
        states=[Variable("a", -2, 2), Variable("b", -2, 2)],
        controls=[Variable("u", -2, 2)],
    )
    m = Model("rnd", [comp])
    x, xd, u = sample_nodes(m, 6, np.random.default_rng(seed))
    xd = np.clip(xd, -2, 2)
    assert check_model(m, x, xd, u, rel_tol=1e-5).ok
    assert check_model_hessian(m, x, xd, u, rel_tol=1e-5).ok


def test_ramp2_is_the_one_sided_quadratic():
    q = dynamicsymbols("q")
    comp = SymbolicComponent(
        "limit", {"r": q.diff(t) - 3 * ramp2(q - 1) + 2 * ramp2(-q - 1)}, states=[Variable("q", -3, 3)]
    )
    m = Model("limit", [comp])
    x = np.linspace(-3, 3, 61)[:, None]
    f, J = m.evaluate(x, np.zeros_like(x), np.zeros((61, 0)))
    want = -3 * np.maximum(x[:, 0] - 1, 0) ** 2 + 2 * np.minimum(x[:, 0] + 1, 0) ** 2
    np.testing.assert_allclose(f[:, 0], want, atol=1e-14)
    assert check_model(m, x + 1e-3, np.zeros_like(x), np.zeros((61, 0))).ok


@pytest.mark.parametrize("compiled", [True, False])
def test_steep_smooth_max_and_logistic_switch_stay_finite(compiled, monkeypatch):
    """log(exp(γa) + exp(γb))/γ and 1/(1 + exp(γz)), the smooth maximum and switch of opty's
    car_in_garage, written out overflow (e^x is ∞ above x ≈ 709; their second derivatives'
    powers of the sum sooner) where value and slope are ordinary numbers.  The symbolic layer
    rewrites them to logaddexp and logistic: value, Jacobian and Hessian equal the closed forms
    to rounding at arguments up to γ|q| = 4000, on either code path."""
    if not compiled:
        _core_kernels_loaded()
        monkeypatch.setenv("OCPKIT_NO_CKERNELS", "1")
        kernel._memo.clear()
    q = dynamicsymbols("q")
    g = 400.0
    smax = sp.log(sp.exp(g * q) + sp.exp(g * (1 - q))) / g  # max(q, 1 − q)
    switch = 1 / (1 + sp.exp(g * (q - 0.5)))  # 1 below q = 0.5, 0 above
    comp = SymbolicComponent(f"steep{compiled}", {"r": q.diff(t) - smax - switch}, states=[Variable("q", -10, 10)])
    m = Model("steep", [comp])
    assert comp.library.compiled == compiled
    qs = np.array([-10.0, -2.0, 0.3, 0.499, 0.5, 0.501, 0.7, 3.0, 10.0])
    x = qs[:, None]
    f, J = m.evaluate(x, np.zeros_like(x), np.zeros((len(qs), 0)))
    H = m.hessian(x, np.zeros_like(x), np.zeros((len(qs), 0)), np.ones((len(qs), 1)))
    assert np.all(np.isfinite(f)) and np.all(np.isfinite(J)) and np.all(np.isfinite(H))
    d = g * (2 * qs - 1)  # γ(q − (1 − q))
    sig = lambda z: 0.5 * (1 + np.tanh(z / 2))  # noqa: E731 (σ without overflow)
    want_f = -(np.maximum(qs, 1 - qs) + np.log1p(np.exp(-np.abs(d))) / g) - sig(-g * (qs - 0.5))
    dsmax = 2 * sig(d) - 1
    dswitch = -g * sig(g * (qs - 0.5)) * sig(-g * (qs - 0.5))
    np.testing.assert_allclose(f[:, 0], want_f, rtol=1e-12, atol=1e-14)
    col = list(m.pattern.cols).index(0)  # ∂r/∂q
    np.testing.assert_allclose(J[:, col], -(dsmax + dswitch), rtol=1e-9, atol=1e-12)
    s1, s2 = sig(g * (qs - 0.5)), sig(-g * (qs - 0.5))
    d2 = 4 * g * sig(d) * sig(-d) + (-(g**2)) * s1 * s2 * (s2 - s1)
    assert H.shape[1] == 1
    np.testing.assert_allclose(H[:, 0], -d2, rtol=1e-9, atol=1e-9)


# -- errors ------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "expr, words",
    [
        (sp.Abs(th), ["Abs(theta(t))", "sqrt(x**2 + eps**2)"]),
        (sp.Max(th, 0), ["Max", "ramp2"]),
        (sp.Min(th, om), ["Min", "ramp2"]),
        (sp.sign(om), ["sign", "tanh"]),
        (sp.Heaviside(th), ["Heaviside", "tanh"]),
        (sp.Piecewise((th, th > 0), (0, True)), ["Piecewise", "blend"]),
        (sp.floor(th), ["floor"]),
    ],
)
def test_non_differentiable_elements_are_refused_with_a_smooth_form(expr, words):
    with pytest.raises(SymbolicError) as e:
        SymbolicComponent("bad", {"r": om - th.diff(t) + expr}, states=["theta", "omega"])
    msg = str(e.value)
    assert "component 'bad'" in msg and "residual 'r'" in msg and "\n" not in msg
    for w in words:
        assert w in msg, msg


def test_unknown_symbols_time_and_shapes_are_one_line_errors():
    k = sp.Symbol("k")
    with pytest.raises(SymbolicError, match=r"component 'c': residual 'r': names the symbol 'k'"):
        SymbolicComponent("c", {"r": k * th}, states=["theta"])
    with pytest.raises(SymbolicError, match=r"uses the time t; a model component is autonomous"):
        SymbolicComponent("c", {"r": t * th}, states=["theta"])
    with pytest.raises(SymbolicError, match=r"torque\.diff\(t\) — 'torque' is a control"):
        SymbolicComponent("c", {"r": tq.diff(t)}, states=["theta"], controls=["torque"])
    with pytest.raises(SymbolicError, match=r"only first time derivatives"):
        SymbolicComponent("c", {"r": th.diff(t, 2)}, states=["theta"])
    with pytest.raises(SymbolicError, match=r"a matrix of shape \(2, 1\)"):
        SymbolicComponent("c", {"r": sp.Matrix([th, om])}, states=["theta", "omega"])
    with pytest.raises(SymbolicError, match=r"instances belong in objective terms"):
        SymbolicComponent("c", {"r": th.subs(t, 0)}, states=["theta"])
    with pytest.raises(SymbolicError, match=r"is not a number"):
        SymbolicComponent("c", {"r": k * th}, states=["theta"], parameters={k: "heavy"})
    comp = SymbolicComponent("c", {"r": om - th.diff(t)}, states=["theta"])
    with pytest.raises(ModelError, match=r"component 'c': its expressions name 'omega', which is neither"):
        Model("m", [comp])


# -- generated code: cache and numpy fallback -------------------------------------------------------


def test_the_generated_source_is_cached_by_the_expressions(tmp_path, monkeypatch):
    monkeypatch.setenv("OCPKIT_CACHE", str(tmp_path))
    a = sp.Symbol("a_unique_for_the_cache_test")
    first = SymbolicComponent(
        "cached", {"r": om - th.diff(t) * sp.cosh(a)}, states=["theta", "omega"], parameters={a: 0.3}
    )
    assert first.library.compiled and first.library.timing["generate"] > 0
    files = list((tmp_path / "symbolic").glob("s_component_cached-*.json"))
    assert len(files) == 1
    kernel._memo.clear()
    again = SymbolicComponent(
        "cached", {"r": om - th.diff(t) * sp.cosh(a)}, states=["theta", "omega"], parameters={a: 0.3}
    )
    assert again.library.timing["generate"] == 0.0
    assert again.library.key == first.library.key
    # another parameter value: the same code (values are inputs of the generated functions)
    kernel._memo.clear()
    other = SymbolicComponent(
        "cached", {"r": om - th.diff(t) * sp.cosh(a)}, states=["theta", "omega"], parameters={a: 0.9}
    )
    assert other.library.key == first.library.key and other.library.timing["generate"] == 0.0
    m1, m2 = Model("a", [again]), Model("b", [other])
    x, xd, u = sample_nodes(m1, 5, np.random.default_rng(0))
    f1, _ = m1.evaluate(x, xd, u)
    f2, _ = m2.evaluate(x, xd, u)
    np.testing.assert_allclose(f1[:, 0] - f2[:, 0], -xd[:, 0] * (np.cosh(0.3) - np.cosh(0.9)), rtol=1e-12)


def test_routines_split_into_chunks_compute_the_same(tmp_path, monkeypatch):
    """With a tiny CHUNK_OPS every routine is split into many C functions; same values."""
    monkeypatch.setenv("OCPKIT_CACHE", str(tmp_path))
    whole = Model("p", [pendulum_component("chunks")])
    from ocpkit.symbolic import cgen

    monkeypatch.setattr(kernel, "CHUNK_OPS", 5)  # the cache key
    monkeypatch.setattr(cgen, "CHUNK_OPS", 5)  # the routines
    kernel._memo.clear()
    comp = pendulum_component("chunks")
    assert comp.library.key != whole.components[0].library.key  # the chunk size is part of the key
    src = (tmp_path / "symbolic" / f"s_component_chunks-{comp.library.key}.json").read_text()
    assert src.count("_c3(") >= 2  # routines of several chunks were generated
    split = Model("p", [comp])
    x, xd, u = sample_nodes(whole, 15, np.random.default_rng(11))
    lam = np.random.default_rng(12).standard_normal((15, 2))
    for a, b in zip(whole.evaluate(x, xd, u), split.evaluate(x, xd, u)):
        np.testing.assert_allclose(a, b, rtol=1e-14)
    np.testing.assert_allclose(whole.hessian(x, xd, u, lam), split.hessian(x, xd, u, lam), rtol=1e-14)


def test_numpy_fallback_equals_the_compiled_code(monkeypatch):
    _core_kernels_loaded()
    compiled = Model("p", [pendulum_component("fb")])
    monkeypatch.setenv("OCPKIT_NO_CKERNELS", "1")
    kernel._memo.clear()
    fallback = Model("p", [pendulum_component("fb")])
    assert compiled.components[0].library.compiled and not fallback.components[0].library.compiled
    x, xd, u = sample_nodes(compiled, 20, np.random.default_rng(4))
    lam = np.random.default_rng(5).standard_normal((20, 2))
    for a, b in zip(compiled.evaluate(x, xd, u), fallback.evaluate(x, xd, u)):
        np.testing.assert_allclose(a, b, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(compiled.hessian(x, xd, u, lam), fallback.hessian(x, xd, u, lam), rtol=1e-13)
    assert check_model_hessian(fallback, x, xd, u).ok


def _core_kernels_loaded():
    """Load the core's sparse kernels before a test disables compilation: they are loaded once
    per process, and the rest of the session should keep them."""
    from ocpkit.sparse import _kernels

    _kernels()


def test_without_a_compiler_the_numpy_code_runs_after_a_one_line_warning(tmp_path, monkeypatch):
    _core_kernels_loaded()
    monkeypatch.setenv("OCPKIT_CACHE", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-compiler"))
    kernel._memo.clear()
    with pytest.warns(UserWarning, match=r"component 'nocc': compiled kernel unavailable, using numpy") as w:
        comp = pendulum_component("nocc")
    assert len(w) == 1 and "\n" not in str(w[0].message)
    assert not comp.library.compiled
    monkeypatch.delenv("CC")
    kernel._memo.clear()
    ref = Model("p", [pendulum_component("nocc")])
    m = Model("p", [comp])
    x, xd, u = sample_nodes(m, 10, np.random.default_rng(9))
    np.testing.assert_allclose(m.evaluate(x, xd, u)[1], ref.evaluate(x, xd, u)[1], rtol=1e-13)


class _UpperTriangle(SymbolicObjective):
    """A term whose Hessian pattern is above the diagonal (a contract violation)."""

    def hessian_pattern(self, binding):
        return Pattern([0], [1], (binding.n_local, binding.n_local))


def test_a_term_hessian_off_the_lower_triangle_is_an_error_naming_the_term():
    from ocpkit.hessian import LagrangianHessian

    bad = _UpperTriangle("bad", tq**2 * om)
    prob = Problem(load_model("pendulum"), 4, objectives=[(1.0, bad)])
    nlp = make("transcriptions", "backward-euler").assemble(prob)
    with pytest.raises(ValueError, match=r"term bad: Hessian pattern has entries above the diagonal"):
        LagrangianHessian(nlp)
    modes = LagrangianHessian(nlp, second_derivatives="differences").modes
    assert modes == {"constraint dynamics": "differences", "objective bad": "differences"}


# -- channels -------------------------------------------------------------------------------------


class _PointMass(Component):
    """m·v̇ − F = 0, F from the channel "force" (affine in it, constant coefficient)."""

    name = "mass"

    def states(self):
        return [Variable("p"), Variable("v")]

    def residual_names(self):
        return ["kin", "dyn"]

    def channels(self):
        return {"force": 1}

    def setup(self, ctx):
        self.ip, self.iv, self.nz = ctx.x("p"), ctx.x("v"), ctx.nz

    def residual_patterns(self):
        return {
            "z": Pattern([0, 0, 1], [self.iv, self.ip + 2, self.iv + 2], (2, self.nz)),
            "force": Pattern([1], [0], (2, 1)),
        }

    def residual(self, data, inputs, jac):
        z = data.z
        f = np.column_stack([z[:, self.iv] - z[:, self.ip + 2], 2.0 * z[:, self.iv + 2] - inputs["force"][:, 0]])
        n = data.n
        return f, {"z": np.tile([1.0, -1.0, 2.0], (n, 1)), "force": -np.ones((n, 1))}

    def residual_hessian_pattern(self):
        return Pattern.empty(self.nz, self.nz)

    def residual_hessian(self, data, inputs, lam):
        return np.zeros((data.n, 0))


def test_channel_contributions_and_their_second_derivatives():
    p, v = dynamicsymbols("p v")
    spring = SymbolicComponent("spring", contributions={"force": {0: -4.0 * sp.sin(p) - 0.5 * v**3}})
    m = Model("osc", [_PointMass(), spring])
    x, xd, u = sample_nodes(m, 20, np.random.default_rng(6))
    f, _ = m.evaluate(x, xd, u)
    np.testing.assert_allclose(f[:, 1], 2 * xd[:, 1] + 4 * np.sin(x[:, 0]) + 0.5 * x[:, 1] ** 3, rtol=1e-12)
    assert check_model(m, x, xd, u).ok
    rep = check_model_hessian(m, x, xd, u)
    assert rep.ok and m.hessian_pattern.nnz == 2, str(rep)


# -- terms -----------------------------------------------------------------------------------------


def _terms():
    k = sp.Symbol("k")
    objs = [
        SymbolicObjective("e", tq**2 + k * sp.sin(th) * t, parameters={k: 0.7}),
        SymbolicObjective("m", tq**2 * om, kind="mean"),
        SymbolicObjective("fin", (th - 3) ** 2 * T, kind="nodes", nodes=[-1, 2]),
        SymbolicObjective("once", (th.subs(t, T) - th.subs(t, 0)) ** 2 + T**2, kind="once"),
    ]
    cons = [
        SymbolicConstraint("path", [om**2 + tq * t, sp.cos(th) * om], lower=[-1, -np.inf], upper=[1, 2]),
        SymbolicConstraint(
            "per", {"a": th.subs(t, T) - th.subs(t, 0) - 2 * sp.pi, "b": om.subs(t, T) * om.subs(t, 0)}, nodes="once"
        ),
    ]
    return objs, cons


@pytest.mark.parametrize("transcription", TRANSCRIPTIONS)
def test_terms_pass_the_first_and_second_derivative_checks(transcription):
    objs, cons = _terms()
    prob = Problem(
        load_model("pendulum"),
        6,
        objectives=[(1.0, o) for o in objs],
        constraints=list(cons),
        duration=Variable("duration", 0.5, 3, 1.0),
    )
    nlp = make("transcriptions", transcription).assemble(prob)
    z = sample_point(nlp, np.random.default_rng(7))
    for o in objs:
        assert check_objective(o, prob, z).ok
        assert check_term_hessian(o, prob, z).ok
    for c in cons:
        assert check_constraint(c, prob, z).ok
        assert check_term_hessian(c, prob, z).ok


@pytest.mark.parametrize(
    "transcription, degree", [("backward-euler", 1), ("trapezoid", 1), ("hermite-simpson", 3), ("radau3", 4)]
)
def test_integrals_use_the_transcriptions_quadrature(transcription, degree):
    """∫₀ᵀ t^d dt = T^(d+1)/(d+1), exact up to the quadrature's degree (trapezoid 1, Simpson 3, Radau 4)."""
    for d in range(degree + 1):
        obj = SymbolicObjective(f"t{d}", t**d)
        prob = Problem(load_model("pendulum"), 5, objectives=[(1.0, obj)], duration=Variable("duration", 2.5, 2.5, 2.5))
        nlp = make("transcriptions", transcription).assemble(prob)
        z = np.zeros(nlp.n)
        z[nlp.layout.param("duration")] = 2.5
        assert nlp.objective(z) == pytest.approx(2.5 ** (d + 1) / (d + 1), rel=1e-12)
    mean = SymbolicObjective("mean", tq**2, kind="mean")
    prob = Problem(load_model("pendulum"), 5, objectives=[(1.0, mean)], duration=Variable("duration", 2.5, 2.5, 2.5))
    nlp = make("transcriptions", transcription).assemble(prob)
    z = np.zeros(nlp.n)
    z[nlp.layout.up] = 3.0
    assert nlp.objective(z) == pytest.approx(9.0, rel=1e-12)


def test_instances_fall_on_mesh_nodes():
    def nlp_of(term, dur):
        prob = Problem(load_model("pendulum"), 5, constraints=[term], duration=dur)
        return make("transcriptions", "backward-euler").assemble(prob)

    fixed = Variable("duration", 2.0, 2.0, 2.0)
    free = Variable("duration", 1.0, 3.0, 2.0)
    nlp = nlp_of(SymbolicConstraint("c", th.subs(t, 1.5), nodes="once"), fixed)
    assert nlp.constraints[-1].index[0, 0] == nlp.layout.x[3, 0]
    nlp = nlp_of(SymbolicConstraint("c", th.subs(t, T / 2), nodes="once"), free)
    assert nlp.constraints[-1].index[0, 0] == nlp.layout.x[2, 0]
    with pytest.raises(TaskError, match=r"theta\(1\.2\): time 0\.6·duration is not a mesh node"):
        nlp_of(SymbolicConstraint("c", th.subs(t, 1.2), nodes="once"), fixed)
    with pytest.raises(TaskError, match=r"a fixed time in a problem of free duration"):
        nlp_of(SymbolicConstraint("c", th.subs(t, 1.5), nodes="once"), free)
    with pytest.raises(SymbolicError, match=r"evaluated once, at instances .* but it reads theta"):
        SymbolicConstraint("c", th, nodes="once")
    with pytest.raises(TaskError, match=r"names the symbol 'speed', which is neither a fixed parameter"):
        nlp_of(SymbolicConstraint("c", th * sp.Symbol("speed")), fixed)
    with pytest.raises(SymbolicError, match=r"terms see states, controls, parameters and time"):
        SymbolicObjective("o", th.diff(t) ** 2)


@pytest.mark.parametrize("transcription", TRANSCRIPTIONS + ("static",))
def test_exact_lagrangian_hessian_matches_differences_on_every_transcription(transcription):
    """The dynamics' second derivatives through each scheme's map (T terms included) and the
    terms' own, assembled, against the finite-difference mode and against differences of ∇L."""
    from ocpkit.hessian import LagrangianHessian

    model = Model("p", [pendulum_component("lag")])
    objs = [SymbolicObjective("e", tq**2 * sp.cos(th) + t * om)]
    cons = [SymbolicConstraint("path", [om * tq * sp.sin(th)], lower=-1, upper=1)]
    nn = 1 if transcription == "static" else 5
    prob = Problem(
        model, nn, objectives=[(1.3, o) for o in objs], constraints=cons, duration=Variable("duration", 0.5, 3, 1.0)
    )
    nlp = make("transcriptions", transcription).assemble(prob)
    rng = np.random.default_rng(8)
    z, lam = sample_point(nlp, rng), rng.standard_normal(nlp.m)

    def dense(H):
        v = H(z, lam, 0.7)
        r, c = H.structure()
        A = sps.coo_matrix((v, (r, c)), shape=(nlp.n, nlp.n)).toarray()
        return A + np.tril(A, -1).T

    exact, diff = LagrangianHessian(nlp), LagrangianHessian(nlp, second_derivatives="differences")
    assert set(exact.modes.values()) == {"analytic"} and set(diff.modes.values()) == {"differences"}
    A, D = dense(exact), dense(diff)
    assert np.max(np.abs(A - D)) <= 1e-7 * max(1.0, np.max(np.abs(A)))
    assert check_hessian(nlp, z).ok


@pytest.mark.parametrize("transcription", ["backward-euler", "radau3"])
def test_known_trajectories_are_tracked(transcription):
    """A known trajectory r(t), given at the nodes, enters as data: ∫(θ − r)² dt and a path
    constraint θ − r ≤ 0.1; the values equal a direct computation."""
    r = dynamicsymbols("r")
    data = np.linspace(0.0, 1.0, 6) ** 2
    track = SymbolicObjective("track", (th - r) ** 2, known={r: data})
    near = SymbolicConstraint("near", th - r, upper=0.1, lower=-np.inf, known={"r": data})
    prob = Problem(
        load_model("pendulum"), 6, objectives=[(1.0, track)], constraints=[near], duration=Variable("duration", 2, 2, 2)
    )
    nlp = make("transcriptions", transcription).assemble(prob)
    z = sample_point(nlp, np.random.default_rng(10))
    lay = nlp.layout
    ref = np.interp(lay.tau, lay.tau[lay.node_points], data)
    want = 2.0 * np.sum(lay.weights * (z[lay.xp[:, 0]] - ref) ** 2)
    assert nlp.objective(z) == pytest.approx(want, rel=1e-12)
    g = nlp.constraints_fn(z)[nlp.row0[-2] :]
    np.testing.assert_allclose(g, z[lay.xp[:, 0]] - ref, rtol=1e-12, atol=1e-14)
    assert check_objective(track, prob, z).ok and check_term_hessian(track, prob, z).ok
    assert check_constraint(near, prob, z).ok
    bad = Problem(load_model("pendulum"), 8, objectives=[(1.0, track)])
    with pytest.raises(TaskError, match=r"known trajectory 'r' has 6 values; the problem has 8 nodes"):
        make("transcriptions", "backward-euler").assemble(bad)
    with pytest.raises(SymbolicError, match=r"known trajectory 'q' is not used"):
        SymbolicObjective("o", th**2, known={"q": data})


def test_terms_can_be_pickled():
    import pickle

    objs, cons = _terms()
    for term in objs + cons:
        again = pickle.loads(pickle.dumps(term))
        assert type(again) is type(term) and again.name == term.name


def _tree_derivatives(exprs, V):
    """Jacobian and λ-weighted Hessian (lower triangle) by differentiating the trees."""
    lam = sp.symbols(f"l0:{len(exprs)}")
    jac = {(i, j): sp.diff(e, v) for i, e in enumerate(exprs) for j, v in enumerate(V)}
    L = sum(li * e for li, e in zip(lam, exprs))
    hess = {(j, k): sp.diff(L, V[j], V[k]) for j in range(len(V)) for k in range(j + 1)}
    return {k: d for k, d in jac.items() if d != 0}, {k: d for k, d in hess.items() if d != 0}, lam


@settings(max_examples=6, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(smooth_expressions(depth=2), st.integers(0, 2**31 - 1))
def test_the_derivative_program_equals_tree_derivatives(exprs, seed):
    """:func:`ocpkit.symbolic.derive.derive` (forward and reverse mode on the cse form) gives
    the tree derivatives' values, on a pattern that contains theirs."""
    from ocpkit.symbolic.derive import derive

    V = sp.symbols("v0:5")
    a, b, u = dynamicsymbols("a b u")
    sub = {a.diff(t): V[2], b.diff(t): V[3], a: V[0], b: V[1], u: V[4]}
    base = [e.subs(sub) for e in exprs]
    # shared subexpressions, nested: what cse turns into assignments
    s1 = sp.sin(base[0]) * base[1]
    s2 = sp.exp(s1 / 3) + s1**2
    exprs = [base[0] + s2 * V[4], s2 * s1 - base[1], V[2]]
    prog = derive(exprs, list(V), hessian=True)
    tj, th, lam = _tree_derivatives(exprs, list(V))
    assert {(i, j) for i, j, _ in prog.jac} >= set(tj)
    assert {jk for jk, _ in prog.hess} >= set(th)
    rng = np.random.default_rng(seed)
    point = dict(zip(V, rng.uniform(-1, 1, 5))) | dict(zip(lam, rng.uniform(-1, 1, 3)))
    val = {k: sp.Float(x) for k, x in point.items()}
    for s, e in prog.defs:  # the straight-line program, in order
        val[s] = sp.Float(float(e.xreplace(val)))

    def close(a, b):
        return abs(a - b) <= 1e-10 * max(1.0, abs(b))

    for i, j, d in prog.jac:
        assert close(float(d.xreplace(val)), float(tj.get((i, j), sp.Integer(0)).xreplace(point)))
    for jk, d in prog.hess:
        assert close(float(d.xreplace(val)), float(th.get(jk, sp.Integer(0)).xreplace(point)))
    for i, y in enumerate(prog.y):
        assert close(float(sp.sympify(y).xreplace(val)), float(exprs[i].xreplace(point)))


def test_clear_cache_forgets_the_libraries_of_the_process(tmp_path, monkeypatch):
    from ocpkit.symbolic import clear_cache

    monkeypatch.setenv("OCPKIT_CACHE", str(tmp_path))
    first = pendulum_component("forget").library
    assert clear_cache() >= 1 and not kernel._memo
    again = pendulum_component("forget").library
    assert again is not first and again.key == first.key
    assert again.timing["generate"] == 0.0  # read back from the cache folder, not derived again
