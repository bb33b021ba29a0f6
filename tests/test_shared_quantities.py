"""Shared quantities between model components are declared (provides/requires), not passed
through string keys of a scratch dict."""

from __future__ import annotations

import numpy as np
import pytest

from ocpkit import Component, Model, ModelError, NodeData, Output, Pattern, Variable


class Kin(Component):
    """Provides ``toy.sin`` = sin(q), counting its evaluations."""

    name = "kin"

    def __init__(self):
        self.calls = 0

    def states(self):
        return [Variable("q", -3, 3, 0.1)]

    def setup(self, ctx):
        self.iq = ctx.x("q")

    def provides(self):
        def sin(data):
            self.calls += 1
            return np.sin(data.z[:, self.iq])

        return {"toy.sin": sin}


class User(Component):
    """One residual row v_dot − k·sin(q) per user, reading the shared sin(q)."""

    def __init__(self, name, k, declare=True):
        self.name, self.k, self.declare = name, float(k), declare

    def states(self):
        return [Variable(f"v_{self.name}", -5, 5, 0.0)]

    def residual_names(self):
        return [f"r_{self.name}"]

    def requires(self):
        return ("toy.sin",) if self.declare else ()

    def setup(self, ctx):
        self.iq, self.ivd, self.nz = ctx.x("q"), ctx.xdot(f"v_{self.name}"), ctx.nz

    def residual_patterns(self):
        return {"z": Pattern([0, 0], [self.ivd, self.iq], (1, self.nz))}

    def residual(self, data, inputs, jac):
        s = data.shared("toy.sin")
        r = data.z[:, [self.ivd]] - self.k * s[:, None]
        J = np.column_stack([np.ones(data.n), -self.k * np.cos(data.z[:, self.iq])]) if jac else None
        return r, ({"z": J} if jac else {})

    def outputs(self):
        return {
            f"y_{self.name}": Output(
                ["y"],
                Pattern([0], [self.iq], (1, self.nz)),
                lambda data, jac: (self.k * data.shared("toy.sin")[:, None], None),
                "",
            )
        }


def test_a_shared_quantity_is_computed_once_per_evaluation_for_all_its_users():
    kin = Kin()
    m = Model("toy", [kin, User("a", 2.0), User("b", -1.0)])
    assert m.providers_by == {"toy.sin": "kin"}
    x = np.array([[0.3, 0.0, 0.0], [1.1, 0.0, 0.0]])
    xd = np.array([[0.0, 1.0, 2.0], [0.0, 0.5, -0.5]])
    f, J = m.evaluate(x, xd, np.zeros((2, 0)))
    assert kin.calls == 1
    np.testing.assert_allclose(f, np.column_stack([xd[:, 1] - 2 * np.sin(x[:, 0]), xd[:, 2] + np.sin(x[:, 0])]))
    # an output called on node data made outside the model (as objectives do) finds the provider
    y, _ = m.outputs["y_a"].fn(NodeData(x, np.zeros_like(x), np.zeros((2, 0))), False)
    np.testing.assert_allclose(y[:, 0], 2 * np.sin(x[:, 0]))


def test_a_missing_or_doubled_provider_is_a_clear_error_at_composition():
    with pytest.raises(ModelError, match=r"model toy: component 'a' requires 'toy.sin', which no component provides"):
        Model("toy", [User("a", 1.0)])
    with pytest.raises(ModelError, match=r"'toy.sin' provided by both 'kin' and 'kin2'"):
        k2 = Kin()
        k2.name = "kin2"
        Model("toy", [Kin(), k2, User("a", 1.0)])
    # a read that the component has not declared fails at evaluation, naming both
    with pytest.raises(ModelError, match=r"component 'a' reads the shared quantity 'toy.sin' without declaring it"):
        Model("toy", [Kin(), User("a", 1.0, declare=False)]).evaluate(
            np.zeros((1, 2)), np.zeros((1, 2)), np.zeros((1, 0))
        )
    with pytest.raises(ModelError, match=r"component 'a' reads the shared quantity 'toy.sin' without declaring it"):
        Model("toy", [Kin(), User("a", 1.0, declare=False)]).output("y_a", np.zeros(2), np.zeros(2), np.zeros(0))


def test_moco2d_contact_declares_the_skeleton_kinematics_it_needs():
    """Moco 2-D's contact reads the skeleton's body kinematics: without the skeleton component
    the model is refused, naming both; with it the model equals the shipped one."""
    from ocpkit import load_model
    from ocpkit_osim.component import BODY_KINEMATICS

    m = load_model("moco2d")
    assert m.providers_by[BODY_KINEMATICS] == "skeleton"
    contact = m.component("contact")
    assert BODY_KINEMATICS in contact.requires()
    with pytest.raises(ModelError, match=r"component 'contact' requires 'skeleton.loaded_body_kinematics'"):
        Model("no-skeleton", [contact])
