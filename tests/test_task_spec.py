"""``result.json`` holds the resolved task (``task_spec``); reports, metrics and animations read it,
never the task file; optional dependencies fail with a one-line error naming the extra."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from ocpkit.results import Result
from ocpkit.run import run_task
from ocpkit.task import load_task

_SCRIPT = Path(sys.executable).with_name("ocpkit")
OCPKIT = [str(_SCRIPT)] if _SCRIPT.exists() else [sys.executable, "-m", "ocpkit.cli"]

TASK = """
name = "long-pendulum"
model = "pendulum"
transcription = "backward-euler"
nodes = 31
[model_options]
length = 2.5
[duration]
value = 1.0
[[objectives]]
term = "effort"
options = { exponent = 2 }
[[bounds]]
variable = ["theta", "omega"]
nodes = [0]
value = 0.0
[[bounds]]
variable = "theta"
nodes = [-1]
value = 0.5
[solver]
tol = 1e-8
"""


@pytest.fixture(scope="module")
def solved(tmp_path_factory):
    base = tmp_path_factory.mktemp("spec")
    f = base / "long-pendulum.toml"
    f.write_text(TASK)
    res = run_task(load_task(f), base / "OUT" / "long", quiet=True)
    assert res.success
    f.unlink()  # the task file is gone
    copy = base / "COPY"
    shutil.copytree(base / "OUT", copy)  # and the folder moved
    return copy


def test_result_json_holds_the_resolved_task(solved):
    meta = json.loads((solved / "long" / "result.json").read_text())
    spec = meta["task_spec"]
    assert spec["model"] == "pendulum" and spec["model_options"] == {"length": 2.5}
    assert spec["transcription"] == "backward-euler" and spec["nodes"] == 31
    assert spec["objectives"] == [{"term": "effort", "options": {"exponent": 2}}]
    assert spec["bounds"][1] == {"variable": "theta", "nodes": [-1], "value": 0.5}
    assert spec["solver"]["tol"] == 1e-8 and spec["initial_guess"] == {"type": "neutral"}
    assert Result.load(solved / "long").task_spec == spec


def test_report_and_model_of_a_copied_folder_without_task_files(solved):
    from ocpkit.postprocess import model_for

    p = subprocess.run(OCPKIT + ["report", str(solved)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    text = (solved / "report.md").read_text()
    res = Result.load(solved / "long")
    assert f"- **long**: converged (status {res.status}" in text and "report problem" not in text
    assert model_for(res).component("pendulum").l == 2.5  # the options of the deleted file


def test_animation_of_a_copied_folder_uses_the_saved_model_options(solved, tmp_path):
    """A copied result folder without its task file animates (one frame per node); the model is
    built from task_spec (its options: the test above)."""
    from ocpkit.animate import animate

    gif = animate(solved / "long", tmp_path / "long.gif", fps=30)
    from PIL import Image

    im = Image.open(gif)
    assert im.n_frames == 31


def _cli_without(module: str, *args):
    code = f"import sys; sys.modules[{module!r}] = None\nfrom ocpkit.cli import main\nsys.exit(main({list(args)!r}))\n"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)


def test_missing_optional_module_is_a_one_line_error_naming_the_extra(solved, tmp_path):
    from ocpkit.optional import MissingDependency, require

    with pytest.raises(MissingDependency, match=r"needs the module 'no_such_mod' \(pip install 'ocpkit\[x\]'\)"):
        require("no_such_mod", "x", "the test")
    p = _cli_without("matplotlib", "animate", str(solved / "long"), "--out", str(tmp_path / "a.gif"))
    assert p.returncode == 2, p.stderr
    assert p.stderr.strip() == (
        "ocpkit: error: drawing figures needs the module 'matplotlib' (pip install 'ocpkit[plots]')"
    )
    study = tmp_path / "s.toml"
    study.write_text('name = "s"\nbase = "double-integrator"\n[sweep]\nmode = "list"\n"duration.value" = [1.0]\n')
    p = _cli_without("dask", "study", str(study), "--out", str(tmp_path / "so"), "--executor", "dask")
    assert p.returncode == 2, p.stderr
    (line,) = p.stderr.strip().splitlines()
    assert "pip install 'ocpkit[studies]'" in line


def test_a_result_continued_as_is_records_a_task_that_builds_again(solved, tmp_path):
    """``ocpkit solve --guess DIR --guess-as-is`` (and a pipeline's --resume) start from a
    result folder: the saved task names that folder, so the task can be built from the saved
    spec again (reports and metrics do that), not a result guess without a path."""
    from ocpkit.task import Task, build_task

    f = tmp_path / "long-pendulum.toml"
    f.write_text(TASK)
    out = tmp_path / "again"
    p = subprocess.run(
        OCPKIT + ["solve", str(f), "--guess", str(solved / "long"), "--guess-as-is", "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert p.returncode == 0, p.stderr
    spec = Result.load(out).task_spec
    assert spec["initial_guess"] == {"type": "result", "path": str(solved / "long")}
    build_task(Task(name="long-pendulum", spec=spec, source="saved spec"))
