"""Initial guesses (ocpkit.guess) and one NLP assembly per solve."""

from __future__ import annotations

import numpy as np
import pytest

from ocpkit.guess import adjust_guess, as_trajectories, initial_guess, prepare_guess, resample_nodes
from ocpkit.run import run_task
from ocpkit.task import load_task
from ocpkit.transcription import NLP

GUESS = {"type": "random", "seed": 3, "offset": {"theta": 0.05}}


@pytest.mark.parametrize("coarse", [[], [11]])
def test_run_task_assembles_one_nlp_per_solve(tmp_path, coarse):
    """A random guess with an offset, the final solve and the tracking metrics share one NLP;
    each coarse stage of a continuation is one more solve with its own NLP."""
    over = {"nodes": 21, "initial_guess": GUESS, "solver": {"max_iter": 5}}
    if coarse:
        over["continuation"] = {"nodes": coarse}
    task = load_task("pendulum-swingup", overrides=over)
    n0 = NLP.assembled
    res = run_task(task, tmp_path / "out", quiet=True, handle_sigint=False)
    assert NLP.assembled - n0 == 1 + len(coarse)
    assert res.iterations > 0 and (tmp_path / "out" / "result.json").is_file()


def test_prepare_guess_uses_the_given_nlp_and_matches_a_fresh_one():
    task = load_task("pendulum-swingup", overrides={"nodes": 21, "initial_guess": GUESS})
    nlp = task.transcription.assemble(task.problem)
    n0 = NLP.assembled
    z = prepare_guess(task, nlp=nlp)
    assert NLP.assembled == n0
    z2 = prepare_guess(task)  # assembles its own NLP: the same vector
    np.testing.assert_array_equal(z, z2)
    # the offset applies on top of the seeded random start (then clipped to the bounds)
    raw = initial_guess(nlp, random=True, rng=np.random.default_rng(3))
    np.testing.assert_array_equal(z, adjust_guess(nlp, raw, offset={"theta": 0.05}))


def test_trajectories_round_trip_through_another_mesh():
    task = load_task("pendulum-swingup", overrides={"nodes": 21})
    nlp = task.transcription.assemble(task.problem)
    z = initial_guess(nlp, random=True, rng=np.random.default_rng(0))
    tr = as_trajectories(nlp.layout, z)
    assert tr["x"].shape == (21, 2) and tr["params"]["duration"] == z[nlp.layout.param("duration")]
    np.testing.assert_array_equal(initial_guess(nlp, tr), np.clip(z, nlp.lb, nlp.ub))
    a = np.column_stack([np.linspace(0, 1, 5), np.linspace(2, 0, 5)])
    np.testing.assert_allclose(resample_nodes(a, 9)[1], [0.125, 1.75])
