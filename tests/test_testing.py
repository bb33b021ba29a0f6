"""ocpkit.testing: the derivative checks pass on correct code and catch wrong code."""

from __future__ import annotations

import io

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import ocpkit
from ocpkit import Binding, Component, Model, Output, Pattern, Problem, Variable
from ocpkit.testing import (
    CheckReport,
    check_constraint,
    check_model,
    check_nlp,
    check_objective,
    check_output,
    colour_columns,
    example_problem,
    node_batches,
    nlp_points,
    run_checks,
    sample_nodes,
    sample_point,
    states,
    controls,
)
from ocpkit_collocation.periodic import AffinePeriodicity, TranslationPeriodicity
from ocpkit_collocation.schemes import BackwardEuler, Midpoint, Trapezoid
from ocpkit_pendulum import Pendulum, pendulum_model
from ocpkit_terms.objectives import Effort, Regularization, TrackOutputs, TrackStates

FAST = settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# check_example values proposed for the built-in terms (set at run time here)
EXAMPLES = {
    Effort: {"nodes": 5, "options": {"exponent": 3.0, "speed": ["speed_x"]}, "parameters": {"speed_x": 1.3}},
    Regularization: {"nodes": 5, "duration": 1.5},
    TrackStates: {
        "nodes": 5,
        "options": {
            "states": ["theta", "omega"],
            "mean": [[0.0, 1.0], [0.5, 0.5], [1.0, 0.0], [1.5, -0.5], [2.0, -1.0]],
            "var": [[1.0, 2.0]] * 5,
        },
    },
    TrackOutputs: {
        "nodes": 5,
        "options": {
            "output": "tip",
            "labels": ["x", "y"],
            "mean": [[0.0, -1.0], [0.3, -0.9], [0.6, -0.8], [0.8, -0.6], [1.0, 0.0]],
            "var": [[0.5, 0.25]] * 5,
        },
    },
    AffinePeriodicity: {
        "nodes": 4,
        "duration": 1.5,
        "parameters": {"speed_x": 1.2, "speed_z": 0.5},
        "options": {"rotate_pairs": [["theta", "omega"]], "radius": 3.0, "speed": ["speed_x", "speed_z"]},
    },
    TranslationPeriodicity: {
        "nodes": 4,
        "duration": 1.5,
        "parameters": {"speed_x": 1.2},
        "options": {"translate": {"speed_x": ["theta"]}},
    },
}


@pytest.fixture
def examples(monkeypatch):
    for cls, ex in EXAMPLES.items():
        monkeypatch.setattr(cls, "check_example", ex, raising=False)


# --- toy models ----------------------------------------------------------------------------


class Body(Component):
    """A point mass on a line: v − q̇ = 0, m v̇ + c v − F − 0.1 F² = 0 with F from channel ``force``."""

    name = "body"

    def states(self):
        return [Variable("q", -3.0, 3.0), Variable("v")]

    def residual_names(self):
        return ["kin", "dyn"]

    def channels(self):
        return {"force": 1}

    def setup(self, ctx):
        self.iq, self.iv, self.iqd, self.ivd, self.nz = ctx.x("q"), ctx.x("v"), ctx.xdot("q"), ctx.xdot("v"), ctx.nz

    def residual_patterns(self):
        return {
            "z": Pattern([0, 0, 1, 1], [self.iv, self.iqd, self.ivd, self.iv], (2, self.nz)),
            "force": Pattern([1], [0], (2, 1)),
        }

    def residual(self, data, inputs, jac):
        z, F = data.z, inputs["force"][:, 0]
        v, qd, vd = z[:, self.iv], z[:, self.iqd], z[:, self.ivd]
        f = np.stack([v - qd, 2.0 * vd + 0.3 * v - F - 0.1 * F**2], axis=1)
        if not jac:
            return f, {}
        one = np.ones_like(v)
        return f, {"z": np.stack([one, -one, 2.0 * one, 0.3 * one], axis=1), "force": (-1 - 0.2 * F)[:, None]}


class Actuator(Component):
    """F = 5·a·cos(q) with control a, contributed to channel ``force``."""

    name = "actuator"

    def controls(self):
        return [Variable("a", -1.0, 1.0)]

    def setup(self, ctx):
        self.iq, self.ia, self.nz = ctx.x("q"), ctx.u("a"), ctx.nz

    def contribution_patterns(self):
        return {"force": Pattern([0, 0], [self.ia, self.iq], (1, self.nz))}

    def contribute(self, data, jac):
        q, a = data.z[:, self.iq], data.z[:, self.ia]
        F = (5 * a * np.cos(q))[:, None]
        J = np.stack([5 * np.cos(q), -5 * a * np.sin(q)], axis=1) if jac else None
        return {"force": (F, J)}


class Spring(Component):
    """F = −k·sin(q)·(1 + v²), a second contribution to the same channel."""

    name = "spring"

    def setup(self, ctx):
        self.iq, self.iv, self.nz = ctx.x("q"), ctx.x("v"), ctx.nz

    def contribution_patterns(self):
        return {"force": Pattern([0, 0], [self.iq, self.iv], (1, self.nz))}

    def contribute(self, data, jac):
        q, v = data.z[:, self.iq], data.z[:, self.iv]
        F = (-3 * np.sin(q) * (1 + v**2))[:, None]
        J = np.stack([-3 * np.cos(q) * (1 + v**2), -6 * np.sin(q) * v], axis=1) if jac else None
        return {"force": (F, J)}


def channel_model(spring: bool = True) -> Model:
    return Model("toy-channel", [Body(), Actuator()] + ([Spring()] if spring else []))


class WrongPendulum(Pendulum):
    """∂f_dyn/∂θ off by 1 %."""

    def residual(self, data, inputs, jac):
        f, jd = super().residual(data, inputs, jac)
        if jac:
            jd["z"][:, 2] *= 1.01
        return f, jd


class MissingPendulum(Pendulum):
    """Pattern lacks ∂f_dyn/∂θ."""

    def residual_patterns(self):
        p = super().residual_patterns()["z"]
        keep = np.arange(p.nnz) != 2
        return {"z": Pattern(p.rows[keep], p.cols[keep], p.shape)}

    def residual(self, data, inputs, jac):
        f, jd = super().residual(data, inputs, jac)
        if jac:
            jd["z"] = np.delete(jd["z"], 2, axis=1)
        return f, jd


class Walker(Component):
    """A planar point walker for circle periodicity: states px, pz, vx, vz, heading; controls fx, fz."""

    name = "walker"

    def states(self):
        return [Variable(n) for n in ("px", "pz", "vx", "vz", "heading")]

    def controls(self):
        return [Variable("fx", -5, 5), Variable("fz", -5, 5)]

    def residual_names(self):
        return ["kin_x", "kin_z", "dyn_x", "dyn_z", "turn"]

    def setup(self, ctx):
        self.ctx = ctx

    def residual_patterns(self):
        c = self.ctx
        rows = [0, 0, 1, 1, 2, 2, 3, 3, 4]
        cols = [
            c.x("vx"),
            c.xdot("px"),
            c.x("vz"),
            c.xdot("pz"),
            c.xdot("vx"),
            c.u("fx"),
            c.xdot("vz"),
            c.u("fz"),
            c.xdot("heading"),
        ]
        return {"z": Pattern(rows, cols, (5, c.nz))}

    def residual(self, data, inputs, jac):
        c, z = self.ctx, data.z
        g = lambda i: z[:, i]  # noqa: E731
        f = np.stack(
            [
                g(c.x("vx")) - g(c.xdot("px")),
                g(c.x("vz")) - g(c.xdot("pz")),
                g(c.xdot("vx")) - g(c.u("fx")),
                g(c.xdot("vz")) - g(c.u("fz")),
                g(c.xdot("heading")),
            ],
            axis=1,
        )
        one = np.ones(data.n)
        return f, ({"z": np.stack([one, -one, one, -one, one, -one, one, -one, one], axis=1)} if jac else {})


def walker_problem(term, nodes: int = 4, T: float = 1.5, speeds=(1.2, 0.5), transcription=None):
    transcription = BackwardEuler() if transcription is None else transcription
    m = Model("walker", [Walker()])
    params = [
        Variable("speed_x", speeds[0], speeds[0], speeds[0]),
        Variable("speed_z", speeds[1], speeds[1], speeds[1]),
    ]
    prob = Problem(
        model=m,
        n_nodes=nodes,
        constraints=[term],
        parameters=params,
        duration=Variable("duration", T, T, T),
        name="walker",
    )
    return prob, transcription.assemble(prob)


def circle(**kw):
    opts = dict(
        rotate_pairs=[["px", "pz"], ["vx", "vz"]], heading=["heading"], radius=3.0, speed=["speed_x", "speed_z"]
    )
    opts.update(kw)
    return AffinePeriodicity(**opts)


# --- model checks --------------------------------------------------------------------------


def test_pendulum_passes():
    m = pendulum_model()
    rep = check_model(m, *sample_nodes(m, 10, 1))
    assert rep.ok, str(rep)
    assert rep.max_error < 1e-7 and not rep.missing and rep.n_checked == 10 * m.nf * m.nz
    assert check_output(m, "tip", *sample_nodes(m, 10, 2)).ok


@FAST
@given(node_batches(pendulum_model(), 3))
def test_pendulum_passes_hypothesis(nodes):
    assert check_model(pendulum_model(), *nodes).ok


@FAST
@given(node_batches(channel_model(), 4))
def test_channel_model_chain_rule_passes(nodes):
    m = channel_model()
    rep = check_model(m, *nodes)
    assert rep.ok, str(rep)


def test_channel_model_pattern_comes_from_chain_rule():
    m = channel_model()
    dyn = m.residual_names.index("dyn")
    cols = set(m.pattern.cols[m.pattern.rows == dyn])
    # direct v, v̇ plus q, a (actuator) and q, v (spring) through the channel
    assert cols == {m.ctx.x("v"), m.ctx.xdot("v"), m.ctx.x("q"), m.ctx.u("a")}


def test_wrong_jacobian_value_fails():
    m = Model("wrong", [WrongPendulum()])
    rep = check_model(m, *sample_nodes(m, 5, 0))
    assert not rep.ok
    assert rep.max_error > 1e-4
    w = rep.worst[0]
    assert (w.row, w.col) == ("dyn_omega", "x.theta") and w.in_pattern
    assert np.isclose(w.analytic, 1.01 * w.numeric, rtol=1e-6)
    assert not rep.missing
    text = str(rep)
    assert text.startswith("FAIL") and "dyn_omega" in text and "x.theta" in text


def test_missing_pattern_entry_fails():
    m = Model("missing", [MissingPendulum()])
    rep = check_model(m, *sample_nodes(m, 5, 0))
    assert not rep.ok
    assert {(e.row, e.col) for e in rep.missing} == {("dyn_omega", "x.theta")}
    assert all(not e.in_pattern and e.analytic == 0 for e in rep.missing)
    assert "pattern misses" in str(rep)


def test_wrong_channel_jacobian_fails():
    class BadSpring(Spring):
        def contribute(self, data, jac):
            out = super().contribute(data, jac)
            if jac:
                out["force"][1][:, 1] *= 0.5
            return out

    m = Model("bad", [Body(), Actuator(), BadSpring()])
    rep = check_model(m, *sample_nodes(m, 5, 3))
    assert not rep.ok and (rep.worst[0].row, rep.worst[0].col) == ("dyn", "x.v")


def test_wrong_output_jacobian_fails():
    class BadTip(Pendulum):
        def outputs(self):
            o = super().outputs()["tip"]

            def fn(data, jac):
                y, J = o.fn(data, jac)
                return y, (None if J is None else J * np.array([1.0, -1.0]))

            return {"tip": Output(o.labels, o.pattern, fn, o.unit)}

    m = Model("badtip", [BadTip()])
    rep = check_output(m, "tip", *sample_nodes(m, 4, 0))
    assert not rep.ok and rep.worst[0].row == "tip.y"


def test_one_batched_evaluate_call():
    m = pendulum_model()
    calls = []
    orig = m.evaluate

    def spy(x, xdot, u, jac=True):
        calls.append((x.shape[0], jac))
        return orig(x, xdot, u, jac)

    m.evaluate = spy
    check_model(m, *sample_nodes(m, 6, 0), step=1e-6)
    fd = [c for c in calls if not c[1] and c[0] > 6]
    assert fd == [(2 * 6 * m.nz, False)]


def test_strategies_respect_bounds():
    m = pendulum_model()

    @FAST
    @given(states(m), controls(m), states(m, lower=[-1, -2], upper=[1, 2]))
    def inner(x, u, xs):
        lo, hi = m.state_bounds()
        assert x.shape == (2,) and np.all(x >= lo) and np.all(x <= hi)
        assert u.shape == (1,) and -10 <= u[0] <= 10
        assert np.all(np.abs(xs) <= [1, 2])

    inner()

    w = Model("walker", [Walker()])  # infinite state bounds → ±10 box
    x, xd, u = sample_nodes(w, 50, 0)
    assert np.all(np.abs(x) <= 10) and np.all(np.abs(xd) <= 10) and np.all(np.abs(u) <= 5)
    w.meta["check_box"] = {"px": (2.0, 3.0), "heading": 0.5}
    x, _, _ = sample_nodes(w, 50, 0)
    assert np.all((x[:, 0] >= 2) & (x[:, 0] <= 3)) and np.all(np.abs(x[:, 4]) <= 0.5)


# --- terms ---------------------------------------------------------------------------------

TERMS = [
    ("objectives", Effort),
    ("objectives", Regularization),
    ("objectives", TrackStates),
    ("objectives", TrackOutputs),
    ("constraints", AffinePeriodicity),
    ("constraints", TranslationPeriodicity),
]


@pytest.mark.parametrize("kind,cls", TERMS, ids=[c.__name__ for _, c in TERMS])
def test_builtin_terms_pass(examples, kind, cls):
    term, problem, nlp = example_problem(kind, cls)
    check = check_objective if kind == "objectives" else check_constraint
    rng = np.random.default_rng(0)
    for _ in range(5):
        z = sample_point(nlp, rng)
        rep = check(term, problem, z)
        assert rep.ok, str(rep)
        nrep = check_nlp(nlp, z)
        assert nrep.ok, str(nrep)


@pytest.mark.parametrize(
    "opts",
    [
        {"exponent": 2.0},
        {"exponent": 1.5, "nodes": "intervals"},
        {"exponent": 4.0, "speed": ["speed_x", "speed_z"]},
    ],
)
def test_effort_variants(opts):
    problem = Problem(
        model=pendulum_model(),
        n_nodes=6,
        objectives=[(1.0, Effort(**opts))],
        parameters=[Variable("speed_x", 1.1, 1.1, 1.1), Variable("speed_z", -0.4, -0.4, -0.4)],
    )
    nlp = Midpoint().assemble(problem)
    z = sample_point(nlp, 5)
    assert check_objective(problem.objectives[0][1], problem, z).ok


@pytest.mark.parametrize("transcription", [BackwardEuler(), Midpoint(), Trapezoid()], ids=lambda t: t.name)
@pytest.mark.parametrize(
    "term",
    [
        circle(),
        circle(controls=False),
        circle(radius=None, angle=0.3, speed=[]),
        AffinePeriodicity(translate={"speed_x": ["px"], "speed_z": ["pz"]}),
        TranslationPeriodicity(translate={"speed_x": ["px"]}),
    ],
    ids=["circle", "circle-no-controls", "fixed-angle", "translate", "translation"],
)
def test_periodicity_on_walker_passes(term, transcription):
    problem, nlp = walker_problem(term, transcription=transcription)
    for seed in range(3):
        z = sample_point(nlp, seed)
        rep = check_constraint(term, problem, z)
        assert rep.ok, str(rep)
    assert check_nlp(nlp, z).ok


@FAST
@given(T=st.floats(0.3, 2.0), vx=st.floats(-1.5, 1.5), vz=st.floats(0.1, 1.5), data=st.data())
def test_circle_periodicity_hypothesis(T, vx, vz, data):
    term = circle()
    problem, nlp = walker_problem(term, T=T, speeds=(vx, vz))
    z = data.draw(nlp_points(nlp))
    rep = check_constraint(term, problem, z)
    assert rep.ok, str(rep)


def test_circle_periodicity_satisfied_by_rotated_straight_segment():
    r, T, v = 4.0, 1.2, np.array([1.5, 0.8])  # speeds (v_x, v_z), chord ‖v‖·T
    term = circle(radius=r)
    problem, nlp = walker_problem(term, nodes=7, T=T, speeds=tuple(v))
    lay = nlp.layout
    theta = 2 * np.arcsin(np.linalg.norm(v) * T / (2 * r))
    R = np.array([[np.cos(theta), np.sin(theta)], [-np.sin(theta), np.cos(theta)]])
    p0 = r * np.array([np.cos(0.7), np.sin(0.7)])  # start on the circle
    p1 = R @ p0  # end: start rotated about the origin
    assert np.isclose(np.linalg.norm(p1 - p0), np.linalg.norm(v) * T)  # the chord is the straight path
    v0 = (p1 - p0) / T  # straight segment at speed ‖v‖
    assert np.isclose(np.linalg.norm(v0), np.linalg.norm(v))
    N = lay.n_nodes - 1
    X = np.zeros((lay.n_nodes, 5))
    s = np.linspace(0, 1, lay.n_nodes)
    X[:, 0:2] = p0 + s[:, None] * (p1 - p0)
    X[:, 2:4] = v0
    X[:, 4] = 0.3 + s * 0.0
    X[N, 2:4] = R @ v0  # end state: rigidly rotated start state
    X[N, 4] = 0.3 + theta
    assert np.allclose(X[N, 0:2], R @ X[0, 0:2])
    U = np.tile([0.4, -0.2], (lay.n_nodes, 1))
    z = np.zeros(nlp.n)
    z[lay.x], z[lay.u] = X, U
    z[lay.param("duration")], z[lay.param("speed_x")], z[lay.param("speed_z")] = T, *v
    b = term.bind(problem)
    res, _ = term.evaluate(b, z[b.index], False)
    assert np.max(np.abs(res)) < 1e-12
    # the wrong turning direction, or a different radius, violates it
    X2 = X.copy()
    X2[N, 0:2] = R.T @ X[0, 0:2]
    z2 = z.copy()
    z2[lay.x] = X2
    assert np.max(np.abs(term.evaluate(b, z2[b.index], False)[0])) > 0.1
    t3 = circle(radius=2 * r)
    b3 = t3.bind(problem)
    assert np.max(np.abs(t3.evaluate(b3, z[b3.index], False)[0])) > 0.1


class BadEffort(Effort):
    def evaluate(self, binding, V, grad):
        v, G = super().evaluate(binding, V, grad)
        return v, (None if G is None else G * 1.001)


class LeakyPeriodicity(TranslationPeriodicity):
    """Declares no duration column (∂(x_N − x_0 − T·v)/∂T = −v is left out of pattern and values)."""

    @staticmethod
    def _keep(binding):
        return binding.data["full"].cols != binding.plan.cp("duration")

    def bind(self, problem):
        b = super().bind(problem)
        p = b.pattern
        keep = p.cols != b.plan.cp("duration")
        return Binding(
            self,
            b.index,
            pattern=Pattern(p.rows[keep], p.cols[keep], p.shape),
            full=p,
            **{k: v for k, v in b.data.items()},
        )

    def evaluate(self, binding, V, jac):
        r, J = super().evaluate(binding, V, jac)
        return r, (J[:, self._keep(binding)] if jac else None)


def test_wrong_objective_gradient_fails():
    problem = Problem(model=pendulum_model(), n_nodes=5, objectives=[(1.0, BadEffort())])
    nlp = BackwardEuler().assemble(problem)
    z = sample_point(nlp, 0)
    rep = check_objective(problem.objectives[0][1], problem, z)
    assert not rep.ok and rep.worst[0].col.startswith("u[") and rep.worst[0].row == "effort"
    assert not check_nlp(nlp, z).ok


def test_constraint_pattern_miss_is_found():
    term = LeakyPeriodicity(translate={"speed_x": ["px"]})
    problem, nlp = walker_problem(term)
    z = sample_point(nlp, 0)
    rep = check_constraint(term, problem, z)
    assert not rep.ok
    assert [(e.row, e.col.split(" ")[0]) for e in rep.missing] == [("periodicity.px", "duration")]
    nrep = check_nlp(nlp, z, spot_columns=nlp.n)
    assert not nrep.ok
    spot = [e for e in nrep.missing if e.where == "spot"]
    assert [(e.row, e.col) for e in spot] == [("periodicity[0].px", "duration")]


def test_wrong_dynamics_fail_nlp_check():
    problem = Problem(model=Model("wrong", [WrongPendulum()]), n_nodes=4)
    nlp = BackwardEuler().assemble(problem)
    rep = check_nlp(nlp, sample_point(nlp, 0))
    assert not rep.ok and "dyn_omega" in rep.worst[0].row and ".theta" in rep.worst[0].col


def test_check_requires_layout():
    problem = Problem(model=pendulum_model(), n_nodes=3)
    with pytest.raises(ValueError, match="layout"):
        check_objective(Effort(), problem, np.zeros(10))


def test_colouring_groups_share_no_row():
    problem = Problem(model=channel_model(), n_nodes=6)
    nlp = Trapezoid().assemble(problem)
    P = nlp.pattern
    colour = colour_columns(P)
    for k in range(colour.max() + 1):
        rows = P.rows[colour[P.cols] == k]
        assert np.unique(rows).size == rows.size
    assert colour.max() + 1 < nlp.n


def test_report_fields_and_table():
    m = Model("wrong", [WrongPendulum()])
    rep = check_model(m, *sample_nodes(m, 2, 0))
    assert isinstance(rep, CheckReport)
    assert rep.max_error == max(e.error for e in rep.worst)
    assert len(rep.worst) <= 5 and rep.worst == sorted(rep.worst, key=lambda e: -e.error)
    assert "worst entries" in str(rep) and "analytic" in str(rep)


# --- run_checks ----------------------------------------------------------------------------


def test_run_checks_builtin(examples):
    out = io.StringIO()
    names = [
        "pendulum",
        "effort",
        "regularization",
        "track-states",
        "track-outputs",
        "periodic",
        "periodic-translation",
        "backward-euler",
        "trapezoid",
    ]
    n = run_checks(names, samples=6, stream=out)
    text = out.getvalue()
    assert n == 0, text
    lines = text.splitlines()
    assert all(l.startswith("PASS") for l in lines), text
    for name in names:
        assert any(name in l for l in lines), name


def test_run_checks_reports_failure_and_skip(monkeypatch):
    class Bad:
        @ocpkit.hookimpl
        def ocpkit_models(self):
            return {"toy-wrong": lambda: Model("toy-wrong", [WrongPendulum()]), "toy-nodata": _raise}

        @ocpkit.hookimpl
        def ocpkit_objectives(self):
            return {"toy-needs-args": TrackStates}

    monkeypatch.delattr(TrackStates, "check_example", raising=False)
    ocpkit.register(Bad(), name="toy-bad")
    try:
        out = io.StringIO()
        n = run_checks(["toy-wrong", "toy-nodata", "toy-needs-args"], samples=4, stream=out)
    finally:
        ocpkit.unregister("toy-bad")
    text = out.getvalue()
    assert n == 3, text  # an item that cannot be built is not checked: a failure, not a skip
    assert "FAIL  model toy-wrong" in text and "dyn_omega" in text
    assert "FAIL  model toy-nodata" in text and "cannot be built" in text and "no data here" in text
    assert "FAIL  objective toy-needs-args" in text and "no example" in text


def _raise():
    raise ocpkit.OcpkitError("no data here")


def test_run_checks_unknown_name():
    with pytest.raises(ocpkit.PluginError, match="nothing registered"):
        run_checks(["no-such-thing"], stream=io.StringIO())
