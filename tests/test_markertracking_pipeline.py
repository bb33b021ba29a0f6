"""The pipeline ``markertracking`` (Nitschke et al. 2023; docs/markertracking.md): the file, the
motions' cp_offset from their standing result, the guess choice, the alias
``python -m ocpkit_markertracking`` and the plugin's report section."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ocpkit.data import data_dir
from ocpkit.errors import OcpkitError
from ocpkit.pipeline import PipelineError, find_pipeline, load_pipeline, task_values
from ocpkit.plugins import registry
from ocpkit.results import Result

try:
    DATA = data_dir()
except Exception:  # pragma: no cover - no data folder
    DATA = None
needs_data = pytest.mark.skipif(
    DATA is None or not (DATA / "markertracking" / "Participant_02").is_dir(),
    reason="marker-tracking data not available",
)


def standing_result(params: dict, task_spec: dict | None = None, z=None, x=None, u=None, names=None) -> Result:
    """A one-node result with these parameters (a stand-in for a solved standing problem)."""
    x = np.zeros((1, 2)) if x is None else x
    u = np.zeros((1, 1)) if u is None else u
    sn, cn = names or (["a", "b"], ["c"])
    z = np.zeros(3) if z is None else z
    return Result(
        0, "solved", 10, 1.0, {}, 0.0, 0.0, 0.0, 0.0, x, u, np.zeros_like(x), params, sn, cn, z,
        task="standing-marker", task_spec=task_spec or {},
    )  # fmt: skip


def test_the_pipeline_file_holds_the_eight_simulations(capsys):
    from ocpkit.cli import main
    from ocpkit_markertracking.pipeline import DATA_GUESS, SIMULATIONS, STANDING

    assert main(["run", "--list"]) == 0
    assert "markertracking" in capsys.readouterr().out
    pl = load_pipeline(find_pipeline("markertracking"))
    assert pl.report and sorted(pl.names()) == sorted(SIMULATIONS)
    # the six motions are one stage, longest first (a pool of one solve per CPU)
    assert [[t.name for t in st] for st in pl.stages()] == [
        ["standing-marker"],
        ["standing-angle"],
        [
            "straight-running-marker",
            "vcut-marker",
            "vcut-angle",
            "curved-running-marker",
            "straight-running-angle",
            "curved-running-angle",
        ],
    ]
    for t in pl.tasks:
        if t.name in STANDING:
            assert t.starts == 10 and t.parent is None and not t.from_params
            spec = t.load(build=False).spec
            assert spec["initial_guess"]["type"] == "random" and spec["parameters"][0]["name"] == "cp_offset"
        else:
            assert t.parent == "standing-" + t.name.rsplit("-", 1)[1]
            assert t.from_params == {"model_options.cp_offset": "cp_offset"}
            assert t.from_guess is None and t.task == t.name  # the reference's guess
    assert DATA_GUESS in registry().entries["guesses"]


def test_a_motion_takes_its_standing_results_cp_offset(tmp_path):
    pl = load_pipeline(find_pipeline("markertracking"))
    pt = pl.task("vcut-marker")
    standing_result({"cp_offset": np.float64(-0.0148)}).save(tmp_path / "standing-marker")
    values = task_values(pt, tmp_path)
    assert values == {"model_options.cp_offset": -0.0148} and type(values["model_options.cp_offset"]) is float
    spec = pt.load(values=values, build=False).spec
    mo = spec["model_options"]
    assert mo["cp_offset"] == -0.0148 and mo["osim"].endswith("Participant_02.osim") and mo["toes_izz"] > 0
    assert spec["nodes"] == 175  # the task file's, untouched
    with pytest.raises(OcpkitError, match="vcut-angle: needs the result of standing-angle"):
        task_values(pl.task("vcut-angle"), tmp_path)
    standing_result({"duration": 1.0}).save(tmp_path / "standing-angle")
    with pytest.raises(PipelineError) as e:
        task_values(pl.task("vcut-angle"), tmp_path)
    text = str(e.value)
    assert text.startswith(str(find_pipeline("markertracking")))
    assert "task 'vcut-angle': from_params 'model_options.cp_offset'" in text
    assert "has no parameter 'cp_offset' (parameters: duration)" in text


def test_the_guess_choice_is_the_pipelines_from_guess(monkeypatch):
    from ocpkit_markertracking import guess as G
    from ocpkit_markertracking.pipeline import DATA_GUESS, STANDING, load

    motions = [t for t in load("standing").tasks if t.name not in STANDING]
    assert len(motions) == 6 and all(t.from_guess is None for t in motions)
    assert all(t.from_guess == {"type": DATA_GUESS} for t in load("data").tasks if t.name not in STANDING)
    with pytest.raises(OcpkitError, match="guess must be one of data, standing; got 'zero'"):
        load("zero")
    # the registered builder is data_guess, given the task, the standing result and the NLP
    calls = []
    monkeypatch.setattr(G, "data_guess", lambda task, standing, nlp: calls.append((task, standing, nlp)) or "z")
    assert registry().get("guesses", DATA_GUESS)("task", "standing", "nlp") == "z"
    assert calls == [("task", "standing", "nlp")]


def test_the_alias_rejects_bad_input(tmp_path, capsys):
    from ocpkit_markertracking.__main__ import main

    assert main(["--out", str(tmp_path / "o"), "--tasks", "hopping"]) == 2
    assert "--tasks: no task 'hopping' in pipeline 'markertracking'" in capsys.readouterr().err
    assert main(["--out", str(tmp_path / "o"), "--starts", "0"]) == 2
    assert "starts must be ≥ 1; got 0" in capsys.readouterr().err
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    assert main(["--out", str(tmp_path / "full"), "--tasks", "standing-marker"]) == 2
    assert "is not empty; use --resume" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--out", str(tmp_path / "o"), "--guess", "zero"])
    assert not (tmp_path / "o").exists()


@needs_data
def test_the_report_section_of_a_standing_result(tmp_path):
    """The core's report with the plugin's hooks: metrics.json holds the RMSEs (computed from the
    result's own task_spec), report.md the plugin's section with them and the IK reference."""
    from ocpkit.guess import initial_guess
    from ocpkit.report import write_report
    from ocpkit.task import load_task, task_spec

    task = load_task("standing-marker")
    nlp = task.transcription.assemble(task.problem)
    z = initial_guess(nlp)
    lay, m = nlp.layout, task.problem.model
    res = standing_result(
        {"cp_offset": 0.0, "duration": 1.0},
        task_spec(task),
        z=z,
        x=z[lay.x].reshape(1, -1),
        u=z[lay.u].reshape(1, -1),
        names=(m.state_names, m.control_names),
    )
    res.status = 2  # not a solution: the neutral pose
    res.save(tmp_path / "standing-marker")
    text = write_report(tmp_path).read_text()
    metrics = json.loads((tmp_path / "standing-marker" / "metrics.json").read_text())["metrics"]
    assert metrics["rmse_marker_mm"] > 10 and metrics["marker_distance_mean_mm"] > 0
    assert "## Marker and GRF tracking (Nitschke et al. 2023)" in text
    row = next(r for r in text.splitlines() if r.startswith("| standing-marker (not converged) |"))
    assert f"| {metrics['rmse_marker_mm']:.2f} |" in row
    ik = next(r for r in text.splitlines() if r.startswith("| standing: inverse kinematics |"))
    assert float(ik.split("|")[2]) == pytest.approx(0.78, abs=0.01)  # docs/markertracking.md
    assert (tmp_path / "standing-marker" / "opensim" / "states.sto").exists()


@needs_data
def test_a_motion_made_by_the_pipeline_from_its_standing_result(tmp_path):
    """What the engine does before solving vcut-angle: its model takes the standing result's
    cp_offset (from_params), its start is the data guess built from that result (from_guess).
    The start then has the trial's IK kinematics and the measured vertical GRF: against the data
    (metrics from the result's own task_spec, as the report computes them) its angle and
    translation errors are zero, its GRF error small, and its marker error the
    inverse-kinematics one."""
    from ocpkit.guess import initial_guess, prepare_guess
    from ocpkit.pipeline import BuiltGuess, resolve_from_params
    from ocpkit.task import load_task, task_spec
    from ocpkit_markertracking.metrics import ik_marker_error, metrics_from_spec

    std_task = load_task("standing-marker")
    snlp = std_task.transcription.assemble(std_task.problem)
    z0 = initial_guess(snlp)
    sm = std_task.problem.model
    lay = snlp.layout
    standing = standing_result(
        {"cp_offset": -0.0148, "duration": 1.0},
        task_spec(std_task),
        z=z0,
        x=z0[lay.x].reshape(1, -1),
        u=z0[lay.u].reshape(1, -1),
        names=(sm.state_names, sm.control_names),
    )
    from ocpkit_markertracking.pipeline import load

    pt = load("data").task("vcut-angle")
    task = pt.load(values=resolve_from_params(pt, standing))
    assert task.spec["model_options"]["cp_offset"] == -0.0148
    nlp = task.transcription.assemble(task.problem)
    z = prepare_guess(task, BuiltGuess(pt.from_guess["type"], standing), nlp=nlp)
    assert z.shape == (nlp.n,) and np.all(z >= nlp.lb) and np.all(z <= nlp.ub)
    u = nlp.layout.unpack(z)
    m = task.problem.model
    res = Result(
        2, "start", 0, 0.0, {}, 0.0, 0.0, 0.0, 0.0, u["x"], u["u"], np.zeros_like(u["x"]), u["params"],
        m.state_names, m.control_names, z, task="vcut-angle", task_spec=task_spec(task),
    )  # fmt: skip
    got = metrics_from_spec(res, res.task_spec)
    assert got["rmse_angle_deg"] < 1e-9 and got["rmse_translation_mm"] < 1e-9
    # the contact forces are the contact model's at the guessed points: the vertical share of
    # the measured GRF exactly, the horizontal components only near the measured ones
    assert got["rmse_grf_bw_percent"] < 1.0
    ik = ik_marker_error("markertracking/Participant_02", "vcut", "cycle")
    assert got["rmse_marker_mm"] == pytest.approx(ik["marker_mm"], rel=1e-9)
