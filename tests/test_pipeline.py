"""Pipeline files (docs/pipelines.md): the documented example runs with ``ocpkit run``, resume and
exit codes, and every malformed file is a one-line error naming the file and the field."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from ocpkit.pipeline import PipelineError, load_pipeline, parse_pipeline
from ocpkit.results import Result

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "docs" / "examples" / "pendulum-pipeline.toml"
_SCRIPT = Path(sys.executable).with_name("ocpkit")
OCPKIT = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "ocpkit.cli"]


def run(*args):
    return subprocess.run(OCPKIT + [str(a) for a in args], capture_output=True, text=True, timeout=600)


def test_the_docs_show_the_example_file_verbatim():
    doc = (ROOT / "docs" / "pipelines.md").read_text()
    blocks = re.findall(r"```toml\n(.*?)```", doc, re.S)
    assert EXAMPLE.read_text() in blocks


@pytest.fixture(scope="module")
def example_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("pipe") / "out"
    p = run("run", EXAMPLE, "--out", out, "--quiet")
    return out, p


def test_ocpkit_run_solves_the_documented_example(example_run):
    out, p = example_run
    assert p.returncode == 0, p.stderr
    ms = json.loads((out / "coarse" / "multistart.json").read_text())
    assert ms["starts"] == 3 and [r["seed"] for r in ms["runs"]] == [0, 1, 2]
    best = min((r for r in ms["runs"] if r["success"]), key=lambda r: r["objective"])
    coarse = Result.load(out / "coarse")
    assert coarse.n_nodes == 31 and coarse.objective == pytest.approx(best["objective"], rel=1e-12)
    assert coarse.task_spec["initial_guess"]["type"] == "random"  # the overrides were applied
    swing = Result.load(out / "swingup")
    assert swing.success and swing.n_nodes == 101 and swing.task_spec["nodes"] == 101
    slow, di = Result.load(out / "slow"), Result.load(out / "double-integrator")
    assert slow.success and slow.params["duration"] == 4.0 and slow.objective < swing.objective
    assert di.success and di.task_spec["name"] == "double-integrator"
    log = json.loads((out / "pipeline.json").read_text())
    assert list(log["tasks"]) == ["coarse", "swingup", "slow", "double-integrator"]
    assert log["tasks"]["swingup"]["iterations"] == swing.iterations
    text = (out / "report.md").read_text()
    assert text.startswith("# pendulum-demo report") and "| slow |" in text


def test_resume_skips_converged_tasks_and_a_full_folder_needs_it(example_run):
    out, _ = example_run
    before = (out / "swingup" / "result.json").read_text()
    p = run("run", EXAMPLE, "--out", out, "--quiet")
    assert p.returncode == 2 and "is not empty; use --resume" in p.stderr
    p = run("run", EXAMPLE, "--out", out, "--resume", "--tasks", "swingup", "slow")
    assert p.returncode == 0, p.stderr
    assert "swingup: already converged" in p.stderr and "slow: already converged" in p.stderr
    assert (out / "swingup" / "result.json").read_text() == before


def test_a_task_that_does_not_converge_exits_1_and_its_children_are_skipped(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text(
        'name = "short"\n[[tasks]]\nname = "a"\ntask = "pendulum-swingup"\n'
        "overrides = { solver = { max_iter = 3 } }\n"
        '[[tasks]]\nname = "b"\ntask = "pendulum-swingup"\nfrom = "a"\n'
        '[[tasks]]\nname = "c"\ntask = "double-integrator"\n'
    )
    p = run("run", f, "--out", tmp_path / "out", "--quiet")
    assert p.returncode == 1, p.stderr
    a = Result.load(tmp_path / "out" / "a")
    assert not a.success and a.iterations == 3
    assert not (tmp_path / "out" / "b").exists() and "b: skipped, a did not converge" in p.stderr
    assert Result.load(tmp_path / "out" / "c").success


BAD = [
    ({"tasks": [{"name": "a"}]}, "field name must be a non-empty string"),
    ({"name": "p", "tasks": []}, "field tasks must be one or more"),
    ({"name": "p", "task": []}, "unknown field 'task'"),
    ({"name": "p", "tasks": [{"name": "a", "star": 3}]}, "tasks[0]: unknown field 'star'"),
    ({"name": "p", "tasks": [{"name": "a"}, {"name": "a"}]}, "task 'a' is listed twice"),
    ({"name": "p", "tasks": [{"name": "a", "from": "b"}, {"name": "b"}]}, "from = 'b' names no earlier task"),
    ({"name": "p", "tasks": [{"name": "a", "starts": 0}]}, "field starts must be an integer ≥ 1; got 0"),
    ({"name": "p", "tasks": [{"name": "a", "starts": 2, "group": "g"}]}, "takes no from and no group"),
    (
        {"name": "p", "tasks": [{"name": "a"}, {"name": "b", "from": "a", "distinct": 2}]},
        "distinct needs from a multi-start task",
    ),
    (
        {"name": "p", "tasks": [{"name": "a", "group": "g"}, {"name": "b", "from": "a", "group": "g"}]},
        "starts from 'a' of the same group",
    ),
    ({"name": "p", "tasks": [{"name": "a", "restart_from": "z"}]}, "restart_from = 'z' names no other task"),
    ({"name": "p", "tasks": [{"name": "a", "early": {}}]}, "early needs from"),
    (
        {"name": "p", "tasks": [{"name": "a", "starts": 3}, {"name": "b", "from": "a", "early": {}}]},
        "early needs a from task solved alone",
    ),
    (
        {"name": "p", "tasks": [{"name": "a"}, {"name": "x"}, {"name": "b", "from": "a", "early": {"window": 5}}]},
        "must be in the stage right after",
    ),
    (
        {"name": "p", "tasks": [{"name": "a"}, {"name": "b", "from": "a", "early": {"wait": 5}}]},
        "field early must be a table of window, settle, feasible",
    ),
    ({"name": "p", "report": "yes", "tasks": [{"name": "a"}]}, "field report must be true or false"),
]


@pytest.mark.parametrize("spec, msg", BAD, ids=[m for _, m in BAD])
def test_malformed_pipelines_are_one_line_errors(spec, msg):
    with pytest.raises(PipelineError) as e:
        parse_pipeline(spec, "p.toml")
    text = str(e.value)
    assert text.startswith("p.toml: ") and msg in text and "\n" not in text


def test_malformed_file_and_task_files_relative_to_the_pipeline(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text("name = \n")
    p = run("run", f, "--out", tmp_path / "o")
    assert p.returncode == 2 and p.stderr.startswith(f"ocpkit: error: {f}: malformed TOML")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "t.toml").write_text("x = 1\n")
    g = tmp_path / "p.toml"
    g.write_text('name = "p"\n[[tasks]]\nname = "t"\ntask = "sub/t.toml"\n')
    assert load_pipeline(g).tasks[0].task == str(tmp_path / "sub" / "t.toml")
    p = run("run", g, "--out", tmp_path / "o2")
    assert p.returncode == 2 and "t.toml" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_a_multi_start_needs_random_guesses(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('name = "p"\n[[tasks]]\nname = "di"\ntask = "double-integrator"\nstarts = 2\n')
    p = run("run", f, "--out", tmp_path / "o")
    assert p.returncode == 2 and "starts needs initial_guess.type = \"random\" (the task has 'neutral'" in p.stderr
    assert not (tmp_path / "o").exists()
