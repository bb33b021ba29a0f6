"""The paper's built-in tasks: sizes (docs/runmad.md), a standing solve from a fixed seed, curved setup."""

from __future__ import annotations

import numpy as np
import pytest

from ocpkit.data import data_dir
from ocpkit.run import run_task
from ocpkit_nitschke2020.metrics import on_toes
from ocpkit.task import load_task

pytestmark = pytest.mark.skipif(not (data_dir(must_exist=False) / "runmad").is_dir(), reason="no runMaD data")


@pytest.mark.parametrize(
    "name,n,m",
    [
        ("standing", 448 + 1, 346),
        ("straight-running", 51 * 448 + 3, 50 * 346 + 448),
        ("curved-running", 51 * 448 + 2, 50 * 346 + 448),
        ("curved-running-clear", 51 * 448 + 2, 50 * 346 + 448 + 51 * 6),
    ],
)
def test_task_sizes(name, n, m):
    """Running: 22 851 variables (the reference's 22 953 less its 102 unused), 17 748 constraints."""
    t = load_task(name)
    nlp = t.transcription.assemble(t.problem)
    assert (nlp.n, nlp.m) == (n, m)


@pytest.mark.parametrize("name", ["standing", "straight-running", "curved-running", "curved-running-clear"])
def test_task_bounds_leave_speeds_at_model_defaults(name):
    """The paper's problems bound coordinates only: every generalised speed keeps the model's ±30 rad/s.

    (A pattern such as "arm_flex_*" would also match "arm_flex_r_speed" and hold the arm speeds to
    the coordinates' deg bounds, so that periodic elbows could not move at all.)"""
    t = load_task(name)
    nlp = t.transcription.assemble(t.problem)
    m = t.problem.model
    lo, hi = m.state_bounds()
    speeds = [i for i, n in enumerate(m.state_names) if n.endswith("_speed")]
    assert len(speeds) == 33
    lay = nlp.layout
    np.testing.assert_array_equal(nlp.lb[lay.x[:, speeds]], np.broadcast_to(lo[speeds], (lay.n_nodes, 33)))
    np.testing.assert_array_equal(nlp.ub[lay.x[:, speeds]], np.broadcast_to(hi[speeds], (lay.n_nodes, 33)))


def test_angle_bound_on_a_speed_is_an_error(tmp_path):
    """A deg bound whose pattern also matches speeds names the field and the variable."""
    from ocpkit.errors import TaskError
    from ocpkit.task import find_task, read_task

    src = find_task("straight-running")
    k = len(read_task(src)["bounds"])
    p = tmp_path / "bad.toml"
    p.write_text(src.read_text() + '\n[[bounds]]\nvariable = ["elbow_flex_*"]\nunit = "deg"\nlower = 0\nupper = 150\n')
    with pytest.raises(
        TaskError,
        match=rf"bad.toml: field bounds\[{k}\]: unit deg given, but variable "
        r"'elbow_flex_r_speed' is in rad/s",
    ):
        load_task(p)


def test_standing_from_fixed_seed_converges(tmp_path):
    t = load_task("standing")
    res = run_task(t, tmp_path / "standing", seed=1, quiet=True)
    assert res.success, res.message
    m = t.problem.model
    fy = sum(res.state(f"{p}_Fy")[0] for p in m.meta["contact_points"])
    assert fy == pytest.approx(1.0, abs=1e-4)  # static: ground carries the body weight
    fx = [res.state(f"{p}_Fx")[0] for p in m.meta["contact_points"]]
    assert np.max(np.abs(fx)) < 1e-6  # ẋ = 0 ⇒ no horizontal forces (Nitschke et al. 2020)
    assert np.allclose(res.x[0, 33:66], 0, atol=1e-6)  # q̇ = 0
    i = m.state_names.index
    a = res.x[0, i("a_glut_med1_r") : i("a_glut_med1_r") + 92]
    np.testing.assert_allclose(a, res.u[0, :92], atol=1e-6)  # a = u in equilibrium
    assert on_toes(res) in (True, False)
    assert res.constraint_violation < 1e-6
    assert 0 < res.objective < 0.1


def test_curved_guess_moves_straight_run_onto_circle():
    """The circle constraint is satisfied by a rigidly rotated straight cycle (hand-made)."""
    t = load_task("curved-running")
    prob = t.problem
    nlp = t.transcription.assemble(prob)
    lay, model = nlp.layout, prob.model
    circle = [c for c in prob.constraints if c.name == "circle"][0]
    cb = circle.bind(prob)
    idx = cb.index
    rng = np.random.default_rng(0)
    z = np.zeros(nlp.n)
    z[lay.x] = rng.normal(size=lay.x.shape)
    z[lay.u] = rng.normal(size=lay.u.shape)
    T, v, r = 0.7329, 2.7, 3.7
    z[lay.params["duration"]] = T
    z[lay.params["speed"]] = v
    th = 2 * np.arcsin(v * T / (2 * r))
    R = np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])
    s = model.state_names
    last = z[lay.x[0]].copy()
    pairs = [("pelvis_tx", "pelvis_tz"), ("pelvis_tx_speed", "pelvis_tz_speed")]
    pairs += [(f"{p}_x", f"{p}_z") for p in model.meta["contact_points"]]
    pairs += [(f"{p}_Fx", f"{p}_Fz") for p in model.meta["contact_points"]]
    for a, b in pairs:
        last[[s.index(a), s.index(b)]] = R @ last[[s.index(a), s.index(b)]]
    last[s.index("pelvis_rotation")] += th
    z[lay.x[-1]] = last
    z[lay.u[-1]] = z[lay.u[0]]
    res, _ = circle.evaluate(cb, z[idx], False)
    assert np.abs(res).max() < 1e-12
    z[lay.x[-1, s.index("pelvis_tz")]] += 1e-3
    res, _ = circle.evaluate(cb, z[idx], False)
    assert np.abs(res).max() == pytest.approx(1e-3)


def test_multistart_is_seeded_reproducible_and_resumable(tmp_path):
    """Three standing starts on two processes, twice: identical batches; start k is the solve
    with seed + k; a rerun reuses the finished starts."""
    from ocpkit.forking import ForkExecutor
    from ocpkit.run import _solve_start, multistart

    s1 = multistart("standing", 3, tmp_path / "ms", seed=5, quiet=True)
    s1b = multistart("standing", 3, tmp_path / "ms_again", seed=5, quiet=True)
    assert s1["starts"] == 3 and len(s1["runs"]) == 3
    key = lambda s: [(r["seed"], r["status"], r["iterations"], r["objective"]) for r in s["runs"]]  # noqa: E731
    assert key(s1) == key(s1b)
    with ForkExecutor(1) as ex:
        direct = ex.submit(_solve_start, "standing", None, 6, str(tmp_path / "direct"), True).result()
    run1 = [r for r in s1["runs"] if r["seed"] == 6][0]
    assert run1["objective"] == direct["objective"] and run1["iterations"] == direct["iterations"]
    if s1["converged"]:
        assert s1["best"]["objective"] == min(r["objective"] for r in s1["runs"] if r["success"])
        assert (tmp_path / "ms" / "result.json").exists()
    mtime = (tmp_path / "ms" / "starts" / "000" / "result.json").stat().st_mtime
    s2 = multistart("standing", 3, tmp_path / "ms", seed=5, quiet=True)
    assert (tmp_path / "ms" / "starts" / "000" / "result.json").stat().st_mtime == mtime
    assert [r["objective"] for r in s2["runs"]] == [r["objective"] for r in s1["runs"]]
