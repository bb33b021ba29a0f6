"""The binding contract: terms keep no per-problem state; the NLP's variable and row order."""

from __future__ import annotations

import numpy as np
import pytest

from ocpkit import Binding, Problem, Variable
from ocpkit.testing.checks import term_state
from ocpkit_collocation import BackwardEuler, Trapezoid
from ocpkit_collocation.periodic import TranslationPeriodicity
from ocpkit_pendulum import pendulum_model
from ocpkit_terms.objectives import Effort, Regularization, TrackStates


def _problem(n_nodes, term=None, constraint=None, mass=1.0):
    return Problem(
        model=pendulum_model(mass=mass),
        n_nodes=n_nodes,
        objectives=[(1.0, term)] if term is not None else [],
        constraints=[constraint] if constraint is not None else [],
        parameters=[Variable("speed_x", 1.0, 1.0, 1.0)],
        duration=Variable("duration", 0.5, 3.0, 1.5),
    )


def test_one_term_bound_to_two_problems_gives_each_its_own_values():
    """Effort averages over the selected nodes, regularisation scales with N: both depend on the
    problem.  Binding the same object to a 4-node and a 9-node problem (in that order) and then
    evaluating the first binding must give the first problem's values."""
    effort, reg = Effort(exponent=2.0), Regularization()
    rng = np.random.default_rng(3)
    values = {}
    bindings = {}
    for n in (4, 9):
        prob = _problem(n, effort)
        prob.objectives.append((1.0, reg))
        nlp = BackwardEuler().assemble(prob)
        z = rng.uniform(-1, 1, nlp.n)
        z[nlp.layout.param("duration")] = 1.5
        bindings[n] = (nlp, z)
        U = z[nlp.layout.u]
        X = np.hstack([z[nlp.layout.x], U])
        # hand formulas: mean over nodes of u², and N/(k T²) Σ (Δz)²
        values[n] = (float(np.mean(U**2)), (n - 1) / (X.shape[1] * 1.5**2) * float(np.sum(np.diff(X, axis=0) ** 2)))
    for n in (4, 9):
        nlp, z = bindings[n]
        be, br = nlp.objectives
        assert be.term is effort and br.term is reg
        assert effort.evaluate(be, z[be.index], False)[0] == pytest.approx(values[n][0], rel=1e-12)
        assert reg.evaluate(br, z[br.index], False)[0] == pytest.approx(values[n][1], rel=1e-12)
        assert nlp.objective(z) == pytest.approx(sum(values[n]), rel=1e-12)
    # and the gradient of the first problem's binding has the first problem's shape
    nlp4, z4 = bindings[4]
    _, G = effort.evaluate(nlp4.objectives[0], z4[nlp4.objectives[0].index], True)
    np.testing.assert_allclose(G, 2 * z4[nlp4.objectives[0].index] / 4)


def test_one_constraint_bound_to_two_problems_and_transcriptions():
    """A periodicity object bound to a 3-node backward-Euler and a 6-node trapezoid problem:
    each binding's indices, rows and residuals are those of its own problem."""
    per = TranslationPeriodicity(translate={"speed_x": ["theta"]})
    nlps = []
    for n, tr in ((3, BackwardEuler()), (6, Trapezoid())):
        prob = _problem(n, constraint=per)
        nlps.append(tr.assemble(prob))
    for nlp in nlps:
        b = next(b for b in nlp.constraints if b.term is per)
        lay = nlp.layout
        z = np.arange(nlp.n, dtype=float) * 0.01
        r, _ = per.evaluate(b, z[b.index], False)
        x0, xN = z[lay.x[0]], z[lay.x[-1]]
        want = np.concatenate(
            [
                xN - x0 - np.array([1.0, 0.0]) * z[lay.param("duration")] * z[lay.param("speed_x")],
                z[lay.u[-1]] - z[lay.u[0]],
            ]
        )
        np.testing.assert_allclose(r[0], want, atol=1e-14)
        assert b.index[0, 0] == lay.x[0, 0] and b.index[0, 2 + 1] == lay.x[-1, 0]
    assert nlps[0].n != nlps[1].n


def test_tracking_data_lives_in_the_binding_not_the_term():
    mean = [[0.1, 0.2], [0.3, 0.4], [0.5, 0.6]]
    term = TrackStates(["theta", "omega"], mean, var=[[1.0, 4.0]] * 3)
    before = term_state(term)
    nlp = BackwardEuler().assemble(_problem(3, term))
    assert term_state(term) == before
    b = nlp.objectives[0]
    np.testing.assert_array_equal(b.mu, mean)
    with pytest.raises(AttributeError, match="immutable"):
        b.mu = 0
    with pytest.raises(ValueError):
        b.mu[0, 0] = 1.0  # read-only array
    t = term.tracked(b, np.zeros(nlp.n))
    assert t.names == ["theta", "omega"] and t.model.shape == (3, 2)
    np.testing.assert_allclose(t.sd, np.sqrt([[1.0, 4.0]] * 3))


def test_check_flags_a_term_that_stores_per_problem_state():
    """ocpkit check fails a term whose bind writes attributes onto the term object."""
    from ocpkit.testing import check_objective

    class Stateful(Effort):
        def bind(self, problem):
            b = super().bind(problem)
            self.n_nodes_seen = problem.n_nodes
            return b

    term = Stateful()
    prob = _problem(4, Effort())
    nlp = BackwardEuler().assemble(prob)
    rep = check_objective(term, prob, np.full(nlp.n, 0.3))
    assert not rep.ok and any("n_nodes_seen" in p for p in rep.problems)
    assert check_objective(Effort(), prob, np.full(nlp.n, 0.3)).ok


def test_layout_order_and_its_inverse():
    prob = _problem(4)
    nlp = Trapezoid().assemble(prob)
    lay = nlp.layout
    nx, nu, N = 2, 1, 4
    assert lay.x[2, 1] == 2 * nx + 1
    assert lay.u[3, 0] == N * nx + 3 * nu
    assert lay.xdot[1, 0] == N * (nx + nu) + nx
    assert lay.params["duration"] == N * (2 * nx + nu) and lay.params["speed_x"] == lay.n - 1
    for k in range(lay.n):
        block, node, col = lay.locate(k)
        if block == "param":
            assert lay.params[col] == k
        else:
            assert getattr(lay, block)[node, col] == k
    with pytest.raises(IndexError):
        lay.locate(lay.n)


def test_constraint_rows_are_binding_major_and_locate_row_inverts_them():
    per = TranslationPeriodicity(translate={"speed_x": ["theta"]})
    nlp = BackwardEuler().assemble(_problem(5, constraint=per))
    dyn, pb = nlp.constraints  # the dynamics first, then the task's constraints
    assert dyn.term.name == "dynamics" and pb.term is per
    assert nlp.row0.tolist() == [0, 4 * 2, 4 * 2 + 3] and nlp.m == 11
    seen = set()
    for r in range(nlp.m):
        b, k, local = nlp.locate_row(r)
        assert nlp.row0[nlp.constraints.index(b)] + k * b.n_rows + local == r
        seen.add((id(b), k, local))
    assert len(seen) == nlp.m


def test_binding_validates_its_shape():
    with pytest.raises(ValueError, match="2-D"):
        Binding(Effort(), np.arange(3))
