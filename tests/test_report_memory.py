"""A run's report is made from the results its graph holds in memory; ``ocpkit report OUT``
reads the same results from the disk and writes the same report."""

from __future__ import annotations

import io
from pathlib import Path

import pytest

import ocpkit.report as report
from ocpkit.pipeline import parse_pipeline, run_pipeline
from ocpkit.results import Result

PIPELINE = {
    "name": "mem",
    "report": True,
    "tasks": [
        {"name": "a", "task": "pendulum-swingup", "overrides": {"nodes": 31}},
        {"name": "b", "task": "pendulum-swingup", "from": "a", "overrides": {"nodes": 41}},
    ],
}


def test_the_report_of_a_run_takes_its_results_in_memory(tmp_path, monkeypatch):
    out = tmp_path / "o"
    write_report, load = report.write_report, Result.load
    given: dict[str, Result] = {}

    def spy(folder, **kw):
        given.update(kw.get("results") or {})
        return write_report(folder, **kw)

    monkeypatch.setattr(report, "write_report", spy)
    assert run_pipeline(parse_pipeline(PIPELINE, "mem.toml"), out, quiet=True, stream=io.StringIO()) == 0
    assert sorted(given) == ["a", "b"]  # what the run wrote into the task folders
    assert given["b"].objective == load(out / "b").objective and given["b"].n_nodes == 41
    text = (out / "report.md").read_text()

    def no_read(folder):
        pytest.fail(f"the report read {folder} although its result was in memory")

    monkeypatch.setattr(Result, "load", staticmethod(no_read))
    write_report(out, tasks=["a", "b"], results=given)
    assert (out / "report.md").read_text() == text
    # from the disk alone (ocpkit report OUT): the same report
    read: list[str] = []
    monkeypatch.setattr(Result, "load", staticmethod(lambda f: read.append(Path(f).name) or load(f)))
    write_report(out, tasks=["a", "b"])
    assert read == ["a", "b"] and (out / "report.md").read_text() == text
    # a result changed in memory after it was written is not its folder's: the folder is read
    read.clear()
    given["b"].objective += 1.0
    write_report(out, tasks=["a", "b"], results=given)
    assert read == ["b"] and (out / "report.md").read_text() == text


def test_the_report_parts_made_during_a_run_take_its_results_in_memory(tmp_path, monkeypatch):
    """The report's background parts (each task's metrics and plugin files, made in their own
    processes while the run goes on) get the task's result from the graph: no task folder is
    read during the run.  ``ocpkit report OUT`` then reads them and writes the same report."""
    out, log = tmp_path / "o", tmp_path / "loads.txt"
    load = Result.load

    def logged(folder):  # (forked report parts inherit it: each read is a line in the file)
        with open(log, "a") as f:
            f.write(f"{Path(folder).name}\n")
        return load(folder)

    monkeypatch.setattr(Result, "load", staticmethod(logged))
    assert run_pipeline(parse_pipeline(PIPELINE, "mem.toml"), out, quiet=True, stream=io.StringIO()) == 0
    read = log.read_text().split() if log.exists() else []
    assert not {"a", "b"} & set(read), read
    metrics = {n: (out / n / "metrics.json").read_text() for n in ("a", "b")}
    text = (out / "report.md").read_text()
    monkeypatch.setattr(Result, "load", staticmethod(load))
    for n in ("a", "b"):
        (out / n / "metrics.json").unlink()
    report.write_report(out, tasks=["a", "b"])  # from the disk alone
    assert {n: (out / n / "metrics.json").read_text() for n in ("a", "b")} == metrics
    assert (out / "report.md").read_text() == text
