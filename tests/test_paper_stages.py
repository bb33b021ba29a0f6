"""``ocpkit.paper.solve_together``: independent pipeline tasks solved at once in forked processes."""
from __future__ import annotations

import pytest

from ocpkit.paper import PIPELINE, solve_together, stages
from ocpkit.results import Result
from ocpkit.run import run_task
from ocpkit.task import load_task


def test_solve_together_gives_each_task_the_result_of_a_solve_on_its_own(tmp_path):
    out = tmp_path
    # parents: one solution per task, each started from a perturbed copy of it below
    for name, parent in (("pendulum-swingup", "pend0"), ("double-integrator", "di0")):
        r = run_task(load_task(name), out / parent, quiet=True)
        assert r.success
        r.x = 0.8 * r.x
        r.u = 0.5 * r.u
        r.save(out / parent)
    rows = solve_together(out, [("pendulum-swingup", "pend0"), ("double-integrator", "di0")], quiet=True,
                          background=[("power", pow, 2, 10), ("fails", divmod, 1, 0)])
    assert rows.pop("background") == {"power": 1024}      # a failing background call is left out
    assert set(rows) == {"pendulum-swingup", "double-integrator"}
    for name, parent in (("pendulum-swingup", "pend0"), ("double-integrator", "di0")):
        assert rows[name]["success"], rows[name]
        got = Result.load(out / name)
        alone = run_task(load_task(name), out / "alone" / name, guess=Result.load(out / parent), quiet=True)
        assert got.iterations == alone.iterations == rows[name]["iterations"] > 3
        assert got.objective == pytest.approx(alone.objective, rel=1e-12)


def test_stages_put_the_two_curved_tasks_together():
    """Tasks with the same parent form one stage; a selection keeps the grouping of what is left."""
    assert stages([t for t, _ in PIPELINE]) == [
        [("standing", None)], [("straight-running", "standing")],
        [("curved-running", "straight-running"), ("curved-running-clear", "straight-running")]]
    assert stages(["standing", "curved-running-clear"]) == [
        [("standing", None)], [("curved-running-clear", "straight-running")]]


def test_solve_together_raises_a_failing_solve_error(tmp_path):
    from ocpkit.errors import OcpkitError
    assert run_task(load_task("double-integrator"), tmp_path / "di0", quiet=True).success
    with pytest.raises(OcpkitError, match="pendulum-swingup: needs the result of missing"):
        solve_together(tmp_path, [("pendulum-swingup", "missing"), ("double-integrator", "di0")], quiet=True)
